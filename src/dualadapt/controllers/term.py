r"""What a term of a control law is: one object that owns its piece of the law.

A controller is the sum of its terms, :math:`\tau = \sum_k \tau_k` (the way diffrax's ``MultiTerm``
sums its terms).  Each term is a frozen dataclass holding its gains and options; bound to the
controller's model (:meth:`Term.lower`) it gives a :class:`LoweredTerm`:

* ``data``: its validated gains and constants packed in one float64 vector, laid out by the term;
* ``state``: the :class:`~dualadapt.layout.StateSpec` of its own adaptive state (name, shape,
  initial value, labels, bounds, anti-windup), a tuple of them for a term with several named
  states (laid end to end in its slice ``z``), or ``None`` for a static term;
* ``scratch``: how many float64 work entries its kernel needs;
* ``kernel``: one compiled function with the signature every term shares::

      kernel(S, d, z, dz, w, tau, fhat)

  ``S`` the signals the law computes once (:class:`~dualadapt.controllers.law.Signals`: ``q, dq,
  q_d, dq_d, ddq_d, e, de, s, dq_r, ddq_r`` and the controller model's ``constants``), ``d`` its
  data, ``z`` its state and ``dz`` its state derivative (every entry written), ``w`` its
  scratch; it **adds** its torque into ``tau`` (and, for a friction compensator, into the
  friction estimate ``fhat``).  A kernel that calls the controller model's regressor is a
  template (:func:`dualadapt._jit.higher_order`) calling ``REGRESSOR``; the joint and parameter
  counts are the compile-time constants ``N_JOINTS`` and ``N_PARAMS``;
* ``finish`` (optional): a second kernel with the same signature, called once the torque is
  final (every term summed, clipped by the actuator, anti-windup applied), for a term whose state
  follows the applied torque (the filtered torque of composite adaptation).  ``tau`` is then the
  applied torque, to be read only; it writes the entries of ``dz`` the first kernel left.

The law binds the kernels of a controller's terms at compile time, in order, and inlines them
(:mod:`dualadapt.controllers.law`); nothing is dispatched at run time.

A term declares its scenario-file schema and registers under a ``kind`` name
(:func:`register_term`); a controller in a scenario file can then list it with its gains.  The
schema is built from the dataclass's fields (their annotations and defaults) unless the class
states its own ``schema``; :meth:`Term.from_spec` builds the term from a validated entry.  See
``docs/architecture.md`` for a term written from scratch.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, Callable, ClassVar, NamedTuple

import numpy as np

from ..layout import StateSpec

__all__ = ["Term", "LoweredTerm", "BuildContext", "register_term", "term_kinds", "term_class", "format_gain"]


def format_gain(x: np.ndarray) -> str:
    """Short form of a gain for reports: ``5 I``, ``diag(1, 2)`` or the full matrix."""
    x = np.asarray(x)
    if x.ndim == 2 and np.allclose(x, np.diag(np.diag(x))):
        d = np.diag(x)
        return f"{d[0]:g} I" if np.allclose(d, d[0]) else "diag(" + ", ".join(f"{v:g}" for v in d) + ")"
    if x.ndim == 1:
        return f"{x[0]:g}" if np.allclose(x, x[0]) else "[" + ", ".join(f"{v:g}" for v in x) + "]"
    return np.array2string(x, precision=4)


@dataclass(frozen=True, eq=False)
class LoweredTerm:
    """A term bound to a controller model (see the module docstring)."""

    kernel: Callable
    data: np.ndarray
    state: StateSpec | tuple[StateSpec, ...] | None = None
    scratch: int = 0
    #: the validated gains by name (what :meth:`Term.describe` and tests read)
    values: dict = field(default_factory=dict)
    finish: Callable | None = None

    def __post_init__(self):
        d = np.ascontiguousarray(np.asarray(self.data, dtype=np.float64).reshape(-1))
        if np.any(np.isnan(d)):
            raise ValueError("a term's data must not hold NaN")
        object.__setattr__(self, "data", d)
        states = (self.state,) if isinstance(self.state, StateSpec) else tuple(self.state or ())
        if not all(isinstance(st, StateSpec) for st in states):
            raise TypeError("LoweredTerm.state must be a StateSpec, a tuple of them or None, got "
                            f"{self.state!r}")
        object.__setattr__(self, "state", states[0] if len(states) == 1 else (states or None))
        if not (isinstance(self.scratch, (int, np.integer)) and self.scratch >= 0):
            raise ValueError(f"LoweredTerm.scratch must be an integer >= 0, got {self.scratch!r}")

    @property
    def states(self) -> tuple[StateSpec, ...]:
        """The term's states in the order they lie in its slice (empty for a static term)."""
        return (self.state,) if isinstance(self.state, StateSpec) else tuple(self.state or ())

    @property
    def state_size(self) -> int:
        return sum(st.size for st in self.states)


class BuildContext(NamedTuple):
    """What a term may need from the scenario when built from a file: the controller's model, the
    plant's friction model (a known-friction term may name it), the reference and the horizon."""

    model: Any
    plant_friction: Any = None
    reference: Any = None
    t_final: float | None = None


class Term:
    """Base of controller terms; subclasses are frozen dataclasses (module docstring).

    ``kind`` names the term in scenario files; ``schema`` (optional) is its pydantic model there.
    """

    kind: ClassVar[str] = ""
    schema: ClassVar[type | None] = None
    #: the keys of its gains (positive numbers, or vectors / matrices of them) that a tuner may search
    tunable: ClassVar[tuple[str, ...]] = ()

    def lower(self, model) -> LoweredTerm:  # pragma: no cover - abstract
        """The term bound to the controller's ``model``: validated data, state and kernel."""
        raise NotImplementedError

    def describe(self, lowered: LoweredTerm) -> str:
        """One line stating the term and its gains."""
        return f"{self.kind or type(self).__name__}"

    @classmethod
    def from_spec(cls, spec: dict, context: BuildContext) -> "Term":
        """The term a validated scenario-file entry (without ``kind``) describes."""
        return cls(**spec)


_REGISTRY: dict[str, type[Term]] = {}


def register_term(cls: type[Term]) -> type[Term]:
    """Register a term class under its ``kind`` for scenario files (a class decorator).

    Registering another class under a taken name is an error; registering the same class again
    (a module imported twice) is not."""
    kind = getattr(cls, "kind", "")
    if not isinstance(kind, str) or not kind.isidentifier():
        raise ValueError(f"{cls.__name__}.kind must be an identifier naming the term in scenario files, got {kind!r}")
    old = _REGISTRY.get(kind)
    if old is not None and old.__qualname__ != cls.__qualname__:
        raise ValueError(f"term kind {kind!r} is taken by {old.__qualname__}")
    if not dataclasses.is_dataclass(cls) and cls.schema is None:
        raise TypeError(f"{cls.__name__}: a registered term is a dataclass or states its own schema")
    _REGISTRY[kind] = cls
    return cls


def term_kinds() -> tuple[str, ...]:
    """The registered term kinds."""
    return tuple(_REGISTRY)


def term_class(kind: str) -> type[Term]:
    try:
        return _REGISTRY[kind]
    except KeyError:
        raise KeyError(f"unknown term kind {kind!r}; registered: {', '.join(_REGISTRY)}") from None
