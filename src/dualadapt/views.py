r"""What a kernel is handed: its declared blocks as named views.

A term declares its data and scratch by name and shape, and its states by
:class:`~dualadapt.layout.StateSpec`; a friction model its data and its state.  The package lays
them out (:class:`~dualadapt.layout.BlockLayout`, :class:`~dualadapt.layout.StateLayout`) and
hands the kernel one named tuple per buffer, each field a view of its declared shape::

    d.gamma        # (p, p) view of the term's data
    d.kappa        # a declared scalar: a float
    z.a_hat        # (p,) view of its state, dz.a_hat the same slice of the derivative
    w.Y            # (n, p) view of its scratch

The views are built where the kernels are bound (:func:`view_source` writes them into the
generated code with constant offsets), so a kernel holds no offset of its own and a size slip
in one is caught by the check of :mod:`dualadapt.kernel_check`, not by memory.

The named-tuple classes live in this module by their field names (``View(a_hat,gain)``), so
that compiled code taking them as arguments caches and loads across processes.
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import NamedTuple

import numpy as np

__all__ = ["view_class", "view_source", "python_views", "block_views", "state_blocks"]


@lru_cache(maxsize=None)
def view_class(names: tuple[str, ...]) -> type:
    """The named-tuple class of views with fields ``names`` (one class per field list)."""
    qual = "View(" + ",".join(names) + ")"
    cls = NamedTuple("View", [(name, object) for name in names])
    cls.__qualname__ = qual
    cls.__module__ = __name__
    cls.__doc__ = f"Views of the blocks {', '.join(names) or '(none)'}."
    return cls


def __getattr__(name: str):
    # (pickle finds a view class by its qualified name: "View(a,b)")
    if name.startswith("View(") and name.endswith(")"):
        inner = name[5:-1]
        return view_class(tuple(inner.split(",")) if inner else ())
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def state_blocks(specs, start: int = 0) -> tuple:
    """``((name, shape, start), ...)`` of state specs laid end to end from ``start``; a scalar
    state is seen as one entry (shape ``(1,)``), since a kernel writes its derivative."""
    out = []
    for st in specs:
        shape = st.shape if st.shape else (1,)
        out.append((st.name, shape, start))
        start += st.size
    return tuple(out)


def block_views(layout, start: int = 0) -> tuple:
    """``((name, shape, start), ...)`` of a :class:`~dualadapt.layout.BlockLayout` from ``start``."""
    return tuple((b.name, b.shape, start + b.start) for b in layout.blocks)


def _field(buf: str, shape: tuple, start: int, scalar_ok: bool) -> str:
    size = math.prod(shape)
    if shape == () and scalar_ok:
        return f"{buf}[{start}]"
    if len(shape) == 2:
        return f"as_matrix({buf}[{start}:{start + size}], {shape[0]}, {shape[1]})"
    return f"{buf}[{start}:{start + size}]"


def view_source(cls_name: str, buf: str, blocks: tuple, scalars: bool = False) -> str:
    """Source of the expression ``cls_name(<view of each block of buf>)``; ``blocks`` as
    :func:`block_views` gives them.  With ``scalars`` a block of shape ``()`` is a float (data),
    else a one-entry view.  The generated code's globals must hold ``as_matrix``."""
    return f"{cls_name}(" + ", ".join(_field(buf, shape, start, scalars) for _, shape, start in blocks) + ")"


def python_views(blocks: tuple, buf: np.ndarray, scalars: bool = False):
    """The views of :func:`view_source` built by Python from the array ``buf``."""
    cls = view_class(tuple(name for name, _, _ in blocks))
    fields = []
    for _, shape, start in blocks:
        size = math.prod(shape)
        if shape == () and scalars:
            fields.append(float(buf[start]))
        else:
            fields.append(buf[start:start + size].reshape(shape if shape else (1,)))
    return cls(*fields)
