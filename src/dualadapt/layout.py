r"""The closed-loop state and its named slices, written down once.

The simulator integrates one vector

.. math::

    x = \bigl[\; q \;\big|\; \dot q \;\big|\; z_{\text{plant}} \;\big|\; z_{\text{controller}} \;\bigr],

``q`` and ``dq`` (``n`` each), then the states of the plant's parts (a friction model's internal
state, e.g. LuGre's bristle deflection; nothing for static friction), then the states of the
controller's terms in the order of the controller's terms (``a_hat`` of an adaptive model
compensation, ``theta`` of an adaptive fuzzy compensator, any new term's own state).  Every
slice has a name, a shape and a label per entry; :class:`StateLayout` holds them and is the only
place offsets are computed.  Results (:class:`~dualadapt.SimulationResult`), the step API, CSV
columns and figures find a state by its name.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

__all__ = ["StateSpec", "StateSlice", "StateLayout", "Block", "BlockLayout", "stacked", "closed_loop_layout",
           "RESERVED_NAMES"]

#: names a state may not take: they are the result's own fields and columns
RESERVED_NAMES = frozenset({"t", "q", "dq", "q_d", "dq_d", "ddq_d", "e", "de", "tau", "s", "friction",
                            "friction_estimate", "status", "states"})
_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_]{0,39}$")


@dataclass(frozen=True, eq=False)
class StateSpec:
    """The state a term or a plant part owns: what it declares, before it is placed.

    Parameters
    ----------
    name : str
        The slice's name (an identifier; unique within a closed loop).
    initial : array_like
        Its initial value; its shape is the state's shape.
    labels : tuple of str, optional
        One label per entry (C order), used in column names ``<name>_<label>``; default
        ``1, 2, ...`` (``1_1, 1_2, ...`` for a matrix).
    lower, upper : array_like, optional
        A box the state is kept in (projection after every integrator step; default unbounded).
    freeze_when_saturated : bool
        Anti-windup: the state stops changing while the actuator clips any joint's torque.
    sparse : bool
        A large internal state (a least-squares gain): a run records it at every
        ``sparse_every``-th recorded row and the last (:func:`~dualadapt.simulate`, default
        :data:`SPARSE_EVERY`), not at every row, and a result holds it in ``sparse_states``.
    """

    name: str
    initial: np.ndarray
    labels: tuple[str, ...] = ()
    lower: np.ndarray | None = None
    upper: np.ndarray | None = None
    freeze_when_saturated: bool = False
    sparse: bool = False

    def __post_init__(self):
        if not isinstance(self.name, str) or not _NAME.match(self.name) or self.name in RESERVED_NAMES:
            raise ValueError(f"state name {self.name!r} must be an identifier of at most 40 characters and not one "
                             f"of {sorted(RESERVED_NAMES)}")
        init = np.array(self.initial, dtype=np.float64)
        if not np.all(np.isfinite(init)):
            raise ValueError(f"state {self.name!r}: the initial value must be finite")
        size = init.size
        labels = tuple(self.labels) if self.labels else _default_labels(init.shape)
        if len(labels) != size:
            raise ValueError(f"state {self.name!r}: {len(labels)} labels for {size} entries")
        lo = np.full(size, -np.inf) if self.lower is None else np.broadcast_to(
            np.asarray(self.lower, dtype=np.float64).reshape(-1), (size,)).copy()
        hi = np.full(size, np.inf) if self.upper is None else np.broadcast_to(
            np.asarray(self.upper, dtype=np.float64).reshape(-1), (size,)).copy()
        if np.any(np.isnan(lo)) or np.any(np.isnan(hi)) or np.any(lo > hi):
            raise ValueError(f"state {self.name!r}: bounds need lower <= upper in every entry")
        outside = [labels[j] for j in np.nonzero((init.reshape(-1) < lo) | (init.reshape(-1) > hi))[0]]
        if outside:
            raise ValueError(f"state {self.name!r}: the initial value lies outside its bounds in {outside}; "
                             f"start inside the box")
        for name, value in (("initial", init), ("labels", labels), ("lower", lo), ("upper", hi)):
            object.__setattr__(self, name, value)
        object.__setattr__(self, "freeze_when_saturated", bool(self.freeze_when_saturated))
        object.__setattr__(self, "sparse", bool(self.sparse))

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(self.initial.shape)

    @property
    def size(self) -> int:
        return int(self.initial.size)


def stacked(specs, what: str) -> np.ndarray:
    """The ``initial`` values, or the ``lower`` or ``upper`` bounds, of ``specs`` (a sequence of
    :class:`StateSpec`) flattened and laid end to end as their layout places them."""
    parts = [np.asarray(getattr(s, what), dtype=np.float64).reshape(-1) for s in specs]
    return np.ascontiguousarray(np.concatenate(parts)) if parts else np.zeros(0)


def _default_labels(shape: tuple[int, ...]) -> tuple[str, ...]:
    return tuple("_".join(str(i + 1) for i in idx) for idx in np.ndindex(*shape)) if shape else ("1",)


@dataclass(frozen=True)
class StateSlice:
    """One named slice ``x[start:start + size]`` of a state vector, of shape ``shape``."""

    name: str
    start: int
    shape: tuple[int, ...]
    labels: tuple[str, ...]

    @property
    def size(self) -> int:
        return int(np.prod(self.shape, dtype=np.int64))

    @property
    def stop(self) -> int:
        return self.start + self.size


@dataclass(frozen=True)
class StateLayout:
    """Named slices laid end to end; ``size`` entries in all."""

    slices: tuple[StateSlice, ...] = ()
    _index: dict = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        index, start = {}, None
        for sl in self.slices:
            if sl.name in index:
                raise ValueError(f"two states are named {sl.name!r}; give each term's state its own name")
            if start is not None and sl.start != start:
                raise ValueError("state slices must be laid end to end")
            index[sl.name] = sl
            start = sl.stop
        object.__setattr__(self, "_index", index)

    @classmethod
    def of(cls, entries, start: int = 0) -> "StateLayout":
        """The layout of ``(name, shape, labels)`` entries (or :class:`StateSpec`), from ``start``."""
        slices = []
        for e in entries:
            name, shape, labels = (e.name, e.shape, e.labels) if isinstance(e, StateSpec) else e
            shape = tuple(int(k) for k in shape)
            sl = StateSlice(name, start, shape, tuple(labels) if labels else _default_labels(shape))
            if len(sl.labels) != sl.size:
                raise ValueError(f"state {name!r}: {len(sl.labels)} labels for {sl.size} entries")
            slices.append(sl)
            start = sl.stop
        return cls(tuple(slices))

    @property
    def size(self) -> int:
        return self.slices[-1].stop - self.slices[0].start if self.slices else 0

    @property
    def start(self) -> int:
        return self.slices[0].start if self.slices else 0

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(sl.name for sl in self.slices)

    def __contains__(self, name) -> bool:
        return name in self._index

    def __getitem__(self, name: str) -> StateSlice:
        try:
            return self._index[name]
        except KeyError:
            raise KeyError(f"no state {name!r}; the states are {list(self.names)}") from None

    def shifted(self, offset: int) -> "StateLayout":
        """The same slices moved by ``offset`` entries."""
        return StateLayout(tuple(StateSlice(s.name, s.start + offset, s.shape, s.labels) for s in self.slices))

    def view(self, x: np.ndarray, name: str) -> np.ndarray:
        """Slice ``name`` of ``x`` (a state vector, or time-major rows ``(N, size)``), in its shape."""
        sl = self[name]
        part = x[..., sl.start:sl.stop]
        return part.reshape(x.shape[:-1] + sl.shape)

    def split(self, x: np.ndarray) -> dict[str, np.ndarray]:
        """Every slice of ``x`` by name (views)."""
        return {name: self.view(x, name) for name in self.names}


@dataclass(frozen=True)
class Block:
    """One named block of a flat buffer: ``buffer[start:start + size]`` seen in ``shape``."""

    name: str
    start: int
    shape: tuple[int, ...]

    @property
    def size(self) -> int:
        return math.prod(self.shape)

    @property
    def stop(self) -> int:
        return self.start + math.prod(self.shape)


@dataclass(frozen=True)
class BlockLayout:
    """Named blocks of a term's or a friction model's data or scratch, laid end to end.

    A term declares them by name and shape (:meth:`of`), e.g. ``{"gamma": (p, p), "lower": (p,),
    "kappa": ()}``; this computes every offset, :meth:`pack` writes values into one float64
    vector in that order, and the kernel is handed each block as a view of its declared shape
    (:mod:`dualadapt.views`).  Shapes have at most two axes; ``()`` is a scalar."""

    blocks: tuple[Block, ...] = ()

    def __post_init__(self):
        seen = set()
        for b in self.blocks:
            if not _block_name_ok(b.name):
                raise ValueError(f"block name {b.name!r} must be an identifier of at most 40 characters without '__'")
            if b.name in seen:
                raise ValueError(f"two blocks are named {b.name!r}")
            seen.add(b.name)

    @classmethod
    def of(cls, shapes, what: str = "block") -> "BlockLayout":
        """The layout of ``shapes``, a mapping (or ``(name, shape)`` pairs) in declaration order."""
        items = shapes.items() if hasattr(shapes, "items") else shapes
        blocks, start = [], 0
        for name, shape in items:
            try:
                shape = (int(shape),) if isinstance(shape, (int, np.integer)) else tuple(int(k) for k in shape)
            except (TypeError, ValueError):
                raise ValueError(f"{what} {name!r}: a shape is a tuple of at most two counts, got {shape!r}") from None
            if len(shape) > 2 or any(k < 0 for k in shape):
                raise ValueError(f"{what} {name!r}: a shape is a tuple of at most two counts >= 0, got {shape!r}")
            blocks.append(Block(name, start, shape))
            start = blocks[-1].stop
        return cls(tuple(blocks))

    @classmethod
    def of_values(cls, values, what: str = "data") -> "BlockLayout":
        """The layout of the arrays of ``values`` (a mapping), each block its value's shape."""
        return cls.of(((k, np.shape(v)) for k, v in values.items()), what)

    @property
    def size(self) -> int:
        return self.blocks[-1].stop if self.blocks else 0

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(b.name for b in self.blocks)

    @property
    def signature(self) -> tuple:
        """``((name, shape), ...)``: what the layout is, hashable (two layouts with the same
        signature place every block alike)."""
        return tuple((b.name, b.shape) for b in self.blocks)

    def __getitem__(self, name: str) -> Block:
        for b in self.blocks:
            if b.name == name:
                return b
        raise KeyError(f"no block {name!r}; the blocks are {list(self.names)}")

    def pack(self, values, what: str = "data") -> np.ndarray:
        """``values`` (a mapping with every block's name) as one float64 vector in this layout."""
        out = np.empty(self.size)
        for b in self.blocks:
            v = np.asarray(values[b.name], dtype=np.float64)
            if v.shape != b.shape:
                raise ValueError(f"{what} {b.name!r} is declared with shape {b.shape}, got {v.shape}")
            out[b.start:b.stop] = v.reshape(-1)
        return out


_BLOCK_NAME = re.compile(r"^(?!.*__)[A-Za-z][A-Za-z0-9_]{0,39}$")


@lru_cache(maxsize=None)
def _block_name_ok(name) -> bool:
    return isinstance(name, str) and _BLOCK_NAME.match(name) is not None


#: a sparse state is recorded at every this many recorded rows (and the last) by default
SPARSE_EVERY = 100


@dataclass(frozen=True)
class ClosedLoopLayout:
    """``x = [q, dq, plant parts' states, controller terms' states]`` (module docstring);
    ``sparse``: the names of the controller's states a run may record sparsely."""

    n: int
    plant: StateLayout
    controller: StateLayout
    sparse: tuple[str, ...] = ()

    def recorded(self, sparse: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """``(dense, sparse)``: the indices of ``x`` recorded at every row and those of the sparse
        states (empty where ``sparse`` is false: every entry then at every row)."""
        if not (sparse and self.sparse):
            return np.arange(self.size, dtype=np.int64), np.zeros(0, dtype=np.int64)
        keep = np.ones(self.size, dtype=bool)
        for name in self.sparse:
            sl = self.controller[name]
            keep[sl.start:sl.stop] = False
        idx = np.arange(self.size, dtype=np.int64)
        return idx[keep], np.concatenate([idx[self.controller[name].start:self.controller[name].stop]
                                          for name in self.controller.names if name in self.sparse])

    def recorded_states(self, sparse: bool = True) -> tuple[StateLayout, StateLayout]:
        """The named slices of a dense recorded row (beyond ``q, dq``) and of a sparse one."""
        if not (sparse and self.sparse):
            return self.states, StateLayout()
        dense = [sl for sl in self.states.slices if sl.name not in self.sparse]
        thin = [sl for sl in self.controller.slices if sl.name in self.sparse]
        return (StateLayout.of([(sl.name, sl.shape, sl.labels) for sl in dense], 2 * self.n),
                StateLayout.of([(sl.name, sl.shape, sl.labels) for sl in thin]))

    @property
    def size(self) -> int:
        return 2 * self.n + self.plant.size + self.controller.size

    @property
    def plant_stop(self) -> int:
        """End of the plant's part ``[q, dq, plant states]``."""
        return 2 * self.n + self.plant.size

    @property
    def states(self) -> StateLayout:
        """Every named state slice beyond ``q, dq`` (plant's, then controller's), at their offsets."""
        return StateLayout(self.plant.slices + self.controller.slices)


def closed_loop_layout(n: int, plant_states, controller_states) -> ClosedLoopLayout:
    """The layout of the closed loop of an ``n``-joint plant whose parts declare ``plant_states``
    and whose controller's terms declare ``controller_states`` (sequences of :class:`StateSpec`)."""
    plant = StateLayout.of(plant_states, 2 * n)
    controller = StateLayout.of(controller_states, 2 * n + plant.size)
    clash = set(plant.names) & set(controller.names)
    if clash:
        raise ValueError(f"the plant and the controller both have a state named {sorted(clash)}")
    return ClosedLoopLayout(n, plant, controller, tuple(s.name for s in controller_states if s.sparse))
