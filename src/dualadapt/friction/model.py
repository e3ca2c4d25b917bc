r"""What a friction model is: one object with its kernel and, where it has one, its own state.

A friction model gives the torque :math:`F` that joint friction exerts against the motion, for
the plant (where it is the true friction) or for a controller that compensates a known model
(:class:`~dualadapt.FrictionFeedforward`).  It holds its parameters as ``data``
**by name and shape** (``{"viscous": F_v, "coulomb": F_c}``) and has one compiled kernel with the
signature every friction model shares::

    kernel(q, dq, d, z, dz, F)

``q, dq`` the joint positions and velocities; ``d`` its data, ``z`` its internal state and ``dz``
its time derivative, named tuples of views (``d.viscous``, ``z.bristle``, ``dz.bristle``; every
entry of ``dz`` written; both empty for a static model); ``F`` the friction torque of every
joint, written.  The package lays the data out and packs it
(:class:`~dualadapt.layout.BlockLayout`), and runs a new kernel once as Python on buffers of
exactly the declared sizes when a plant is built (:mod:`dualadapt.kernel_check`).  A model with
a state (a bristle deflection, say) declares it as a :class:`~dualadapt.layout.StateSpec`; the
simulator integrates it with ``q, dq`` (:mod:`dualadapt.layout`).

A friction model registers under a ``kind`` for scenario files (:func:`register_friction`); the
``[friction]`` table then names it as ``model = "<kind>"`` with its coefficients (a scalar applies
to every joint).
"""

from __future__ import annotations

import dataclasses
from functools import lru_cache
from typing import Any, Callable, ClassVar

import numpy as np

from .._linalg import as_matrix  # noqa: F401  (the views of a generated friction_call)
from .._schema import field_schema
from ..layout import BlockLayout, StateSpec
from ..registry import Entry, Registry
from ..views import python_views, state_blocks

__all__ = ["FrictionModel", "register_friction", "friction_kinds", "friction_builder", "flat_kernel"]


class FrictionModel:
    """Base of friction models (module docstring).  Subclasses provide ``kernel``, ``data``,
    ``n_joints`` and, where they have a state, ``state``; they are immutable."""

    #: the compiled kernel (module docstring)
    kernel: ClassVar[Callable]
    kind: ClassVar[str] = ""

    @property
    def n_joints(self) -> int:  # pragma: no cover - abstract
        raise NotImplementedError

    @property
    def data(self) -> dict:  # pragma: no cover - abstract
        """The coefficients by block name, each an array (or a float) of its own shape."""
        raise NotImplementedError

    @property
    def data_layout(self) -> BlockLayout:
        """Where each block of :attr:`data` lies in :attr:`packed_data`."""
        data = self.data
        if not hasattr(data, "items"):
            raise TypeError(f"{type(self).__name__}.data must be a mapping of block names to values "
                            f"(e.g. {{'viscous': F_v}}), got {type(data).__name__}")
        return BlockLayout.of_values(data, f"{type(self).__name__} data block")

    @property
    def packed_data(self) -> np.ndarray:
        """:attr:`data` packed end to end in one float64 vector (what the plant's loop holds)."""
        return self.data_layout.pack(self.data, f"{type(self).__name__} data block")

    @property
    def state(self) -> StateSpec | None:
        """The model's own state (``None``: a static model)."""
        return None

    @property
    def state_size(self) -> int:
        return 0 if self.state is None else self.state.size

    def describe(self) -> str:
        """One line stating the model and its coefficients."""
        return type(self).__name__

    def evaluate(self, dq, q=None, z=None) -> tuple[np.ndarray, np.ndarray]:
        """``(F, dz)`` at velocities ``dq`` (positions ``q``, default 0; state ``z``, default its
        initial value)."""
        n = self.n_joints
        dq = np.ascontiguousarray(dq, dtype=np.float64)
        if dq.shape != (n,):
            raise ValueError(f"dq must have shape ({n},), got {dq.shape}")
        q = np.zeros(n) if q is None else np.ascontiguousarray(q, dtype=np.float64)
        st = self.state
        if z is None:
            z = np.zeros(0) if st is None else st.initial.reshape(-1).copy()
        z = np.ascontiguousarray(z, dtype=np.float64).reshape(-1)
        if z.shape != (self.state_size,):
            raise ValueError(f"z must have {self.state_size} entries, got {z.shape}")
        F, dz = np.empty(n), np.empty(self.state_size)
        layout = self.data_layout
        d = python_views(tuple((b.name, b.shape, b.start) for b in layout.blocks), self.packed_data, scalars=True)
        blocks = state_blocks(() if st is None else (st,))
        type(self).kernel(q, dq, d, python_views(blocks, z), python_views(blocks, dz), F)
        return F, dz

    def __call__(self, dq, q=None, z=None) -> np.ndarray:
        """Friction torque ``F``, shape ``(n,)`` (see :meth:`evaluate`)."""
        return self.evaluate(dq, q, z)[0]

    def steady_state(self, dq) -> np.ndarray:
        """The torque in steady sliding at constant velocities ``dq`` (the friction curve a plot
        shows).  A static model's is its torque; a model with a state overrides this with the
        torque at its state's equilibrium."""
        if self.state is not None:
            raise NotImplementedError(f"{type(self).__name__} has a state: it must give its steady-state torque")
        return self(dq)

    def compatible(self, other: "FrictionModel") -> bool:
        """Whether ``other`` can take this model's place during a run (a plant event): the same
        kernel, data layout and state."""
        return (type(other).kernel is type(self).kernel
                and other.data_layout.signature == self.data_layout.signature
                and other.state_size == self.state_size)

    @classmethod
    def from_spec(cls, spec: dict, n: int) -> "FrictionModel":
        """The model a validated ``[friction]`` table (without ``model``) describes, for ``n``
        joints."""
        names = {f.name for f in dataclasses.fields(cls)} if dataclasses.is_dataclass(cls) else set()
        return cls(**spec, n=n) if "n" in names else cls(**spec)


@lru_cache(maxsize=None)
def _flat_kernel(kernel, data: tuple, state: tuple, kind: str):
    from .._jit import generated_template
    from ..views import view_class, view_source

    blocks, start = [], 0
    for name, shape in data:
        blocks.append((name, shape, start))
        start += int(np.prod(shape, dtype=np.int64))
    source = ("def friction_call(q, dq, d, z, dz, F):\n"
              f'    """The {kind} kernel on the flat data row ``d`` and state ``z`` (views made here)."""\n'
              f"    {kind}(q, dq, {view_source(kind + '_data', 'd', tuple(blocks), scalars=True)}, "
              f"{view_source(kind + '_state', 'z', state)}, {view_source(kind + '_state', 'dz', state)}, F)\n")
    return generated_template(source, "friction_call", globals(), label=f"friction:{kind}",
                              **{kind: kernel, kind + "_data": view_class(tuple(b[0] for b in blocks)),
                                 kind + "_state": view_class(tuple(b[0] for b in state))})


def flat_kernel(model: FrictionModel):
    """The template ``friction_call(q, dq, d, z, dz, F)`` that runs ``model``'s kernel on its packed
    data row ``d`` and its flat state ``z``, handing the kernel its views: what the plant's loop
    binds."""
    st = model.state
    kind = (model.kind if (model.kind or "").isidentifier() else "model") + "_friction"
    return _flat_kernel(type(model).kernel, model.data_layout.signature, state_blocks(() if st is None else (st,)),
                        kind)


_REGISTRY: Registry[Entry] = Registry("friction model")


def register_friction(cls=None, *, kind: str | None = None, schema: type | None = None,
                      build: Callable[[dict, int], FrictionModel] | None = None):
    """Register a friction model for scenario files: as a class decorator on a
    :class:`FrictionModel` dataclass (``kind`` its class attribute, the schema from its fields,
    built by its ``from_spec``), or with an explicit ``kind``, pydantic ``schema`` and ``build(spec,
    n)`` for a model that several constructors share."""
    if cls is None and build is None:
        return lambda c: register_friction(c, kind=kind, schema=schema)
    name = kind or getattr(cls, "kind", "")
    if cls is not None:
        if schema is None:
            schema = field_schema(cls, exclude=("n",))
        build = cls.from_spec
    _REGISTRY.add(name, Entry(name, schema, build), identity=cls if cls is not None else build)
    return cls


def friction_kinds() -> tuple[str, ...]:
    """The registered friction model kinds."""
    return _REGISTRY.kinds()


def friction_builder(kind: str) -> tuple[Any, Callable[[dict, int], FrictionModel]]:
    """``(schema, build)`` of a registered kind."""
    e = _REGISTRY[kind]
    return e.schema, e.build
