r"""Reference trajectories with consistent :math:`q_d, \dot q_d, \ddot q_d`.

Each trajectory is an immutable object with a compiled kernel
``reference(t, r, q_d, dq_d, ddq_d)`` (signature in :mod:`dualadapt._jit`) and its data ``r``;
calling the object evaluates it from Python.

* :class:`SumOfSines`: :math:`q_{d,i}(t) = o_i + \sum_k A_{ik}\sin(\omega_{ik} t + \varphi_{ik})`.
  :func:`Sinusoid` is the one-term case; the paper's reference is ``Sinusoid(n_joints=2)``,
  :math:`q_{d1} = q_{d2} = \sin t`.
* :class:`Quintic`: a rest-to-rest fifth-order polynomial from ``q0`` at ``t0`` to ``q1`` at
  ``t1`` (zero velocity and acceleration at both ends), held constant outside ``[t0, t1]``.

Scenario files name them by kind (``sinusoid``, ``sum_of_sines``, ``quintic``); a trajectory of
the user's registers under its own (:func:`register_reference`, in a plugin).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
from pydantic import BaseModel, ConfigDict

from ._jit import kernel
from ._schema import PerJoint
from ._validate import as_vector
from .registry import Entry, Registry

__all__ = ["Trajectory", "SumOfSines", "Sinusoid", "Quintic", "register_reference", "reference_kinds",
           "reference_builder"]


@kernel
def _sum_of_sines(t, r, q_d, dq_d, ddq_d):
    n = q_d.shape[0]
    K = int(r[0])
    base = 1 + n
    for i in range(n):
        q_d[i] = r[1 + i]
        dq_d[i] = 0.0
        ddq_d[i] = 0.0
    # term by term, every joint's k-th term after the other (each joint's sum in the order k = 0,
    # 1, ...): joints with the same term (the paper's sin t on both, the Panda's two sines on all
    # seven) share its sine and cosine
    last, sa, ca = math.nan, 0.0, 0.0
    for k in range(K):
        for i in range(n):
            j = i * K + k
            A = r[base + j]
            w = r[base + n * K + j]
            ph = r[base + 2 * n * K + j]
            arg = w * t + ph
            if arg != last:
                sa, ca, last = math.sin(arg), math.cos(arg), arg
            q_d[i] += A * sa
            dq_d[i] += A * w * ca
            ddq_d[i] -= A * w * w * sa


@kernel
def _quintic(t, r, q_d, dq_d, ddq_d):
    n = q_d.shape[0]
    t0, t1 = r[0], r[1]
    T = t1 - t0
    s = (t - t0) / T
    moving = 1.0
    if s <= 0.0:
        s = 0.0
        moving = 0.0
    elif s >= 1.0:
        s = 1.0
        moving = 0.0
    p = s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)
    dp = moving * 30.0 * s * s * (1.0 - s) * (1.0 - s) / T
    ddp = moving * 60.0 * s * (1.0 - s) * (1.0 - 2.0 * s) / (T * T)
    for i in range(n):
        d = r[2 + n + i] - r[2 + i]
        q_d[i] = r[2 + i] + d * p
        dq_d[i] = d * dp
        ddq_d[i] = d * ddp


class Trajectory:
    """Base of reference trajectories: ``kernel``, ``data`` and ``n_joints``."""

    kernel = None
    data: np.ndarray
    n_joints: int

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(q_d, dq_d, ddq_d)`` at time ``t``."""
        n = self.n_joints
        q, dq, ddq = np.empty(n), np.empty(n), np.empty(n)
        self.kernel(float(t), self.data, q, dq, ddq)
        return q, dq, ddq

    def describe(self) -> str:
        """One line stating the trajectory."""
        return type(self).__name__

    def sample(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Evaluate at every time of ``t``; arrays of shape ``(len(t), n)``."""
        t = np.asarray(t, dtype=np.float64).reshape(-1)
        out = np.empty((3, t.shape[0], self.n_joints))
        for k, tk in enumerate(t):
            self.kernel(float(tk), self.data, out[0, k], out[1, k], out[2, k])
        return out[0], out[1], out[2]


@dataclass(frozen=True, eq=False)
class SumOfSines(Trajectory):
    """:math:`q_{d,i}(t) = o_i + \\sum_k A_{ik}\\sin(\\omega_{ik} t + \\varphi_{ik})`.

    Parameters
    ----------
    amplitudes, frequencies, phases : array_like, shape (n, K)
        Amplitude (rad), angular frequency (rad/s) and phase (rad) of each term.
    offset : array_like, shape (n,)
        Constant offset (rad), default 0.
    """

    amplitudes: np.ndarray
    frequencies: np.ndarray
    phases: np.ndarray | None = None
    offset: np.ndarray | None = None
    data: np.ndarray = field(init=False, repr=False)

    def __post_init__(self):
        try:
            A = np.atleast_2d(np.array(self.amplitudes, dtype=np.float64))
            np.array(self.frequencies, dtype=np.float64)
            if self.phases is not None:
                np.array(self.phases, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError("SumOfSines.amplitudes, frequencies and phases must be numbers, one list of the "
                             "same length per joint (a rectangular table)") from None
        n, K = A.shape
        w = (np.array(self.frequencies, dtype=np.float64).reshape(A.shape) if np.size(self.frequencies) == A.size
             else None)
        if w is None:
            raise ValueError(f"SumOfSines.frequencies must have the shape of amplitudes {A.shape}")
        ph = np.zeros_like(A) if self.phases is None else np.array(self.phases, dtype=np.float64)
        if ph.shape != A.shape:
            raise ValueError(f"SumOfSines.phases must have the shape of amplitudes {A.shape}, got {ph.shape}")
        off = np.zeros(n) if self.offset is None else as_vector("SumOfSines.offset", self.offset, n)
        for name, arr in (("amplitudes", A), ("frequencies", w), ("phases", ph)):
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"SumOfSines.{name} must be finite")
        for name, arr in (("amplitudes", A), ("frequencies", w), ("phases", ph), ("offset", off)):
            object.__setattr__(self, name, arr)
        data = np.concatenate([[float(K)], off, A.ravel(), w.ravel(), ph.ravel()])
        object.__setattr__(self, "data", np.ascontiguousarray(data))

    kernel = staticmethod(_sum_of_sines)

    @property
    def n_joints(self) -> int:
        return int(self.amplitudes.shape[0])

    def describe(self) -> str:
        joints = []
        for i in range(self.n_joints):
            terms = [f"{a:g} sin({w:g} t{'' if p == 0 else f' + {p:g}'})"
                     for a, w, p in zip(self.amplitudes[i], self.frequencies[i], self.phases[i]) if a != 0]
            off = self.offset[i]
            joints.append(" + ".join(([f"{off:g}"] if off != 0 else []) + terms) or "0")
        if len(set(joints)) == 1:
            return f"q_d = {joints[0]} on every joint"
        return "; ".join(f"q_d{i + 1} = {j}" for i, j in enumerate(joints))


def Sinusoid(n_joints: int = 2, amplitude=1.0, frequency=1.0, phase=0.0, offset=0.0) -> SumOfSines:
    """One sine per joint, :math:`q_{d,i} = o_i + A_i \\sin(\\omega_i t + \\varphi_i)`.

    The defaults are the paper's reference, :math:`q_{d} = \\sin t` on every joint.
    """
    col = lambda name, x: as_vector(name, x, n_joints).reshape(n_joints, 1)  # noqa: E731
    return SumOfSines(
        amplitudes=col("amplitude", amplitude),
        frequencies=col("frequency", frequency),
        phases=col("phase", phase),
        offset=as_vector("offset", offset, n_joints),
    )


@dataclass(frozen=True, eq=False)
class Quintic(Trajectory):
    """Rest-to-rest quintic from ``q0`` (held before ``t0``) to ``q1`` (held after ``t1``).

    :math:`q_d = q_0 + (q_1 - q_0)(10 s^3 - 15 s^4 + 6 s^5)`, :math:`s = (t - t_0)/(t_1 - t_0)`.
    """

    q0: np.ndarray
    q1: np.ndarray
    t1: float
    t0: float = 0.0
    data: np.ndarray = field(init=False, repr=False)

    def __post_init__(self):
        q0 = as_vector("Quintic.q0", self.q0)
        q1 = as_vector("Quintic.q1", self.q1, q0.shape[0])
        if not (math.isfinite(self.t0) and math.isfinite(self.t1) and self.t1 > self.t0):
            raise ValueError(f"Quintic needs finite t1 > t0, got t0={self.t0}, t1={self.t1}")
        object.__setattr__(self, "q0", q0)
        object.__setattr__(self, "q1", q1)
        object.__setattr__(self, "data", np.concatenate([[float(self.t0), float(self.t1)], q0, q1]))

    kernel = staticmethod(_quintic)

    def describe(self) -> str:
        return (f"quintic rest-to-rest from q0={self.q0.tolist()} at t={self.t0:g} s "
                f"to q1={self.q1.tolist()} at t={self.t1:g} s")

    @property
    def n_joints(self) -> int:
        return int(self.q0.shape[0])


# -- scenario files ------------------------------------------------------------------------------
_REGISTRY: Registry[Entry] = Registry("reference")


def register_reference(cls=None, *, kind: str | None = None, schema: type | None = None,
                       build: Callable[[dict, int], Trajectory] | None = None):
    """Register a reference trajectory for scenario files (``[reference] kind = "<kind>"``): as a
    class decorator on a :class:`Trajectory` dataclass (``kind`` its class attribute, the schema
    from its fields but ``n``, built by ``cls(**keys, n=n)`` where it has a field ``n`` and
    ``cls(**keys)`` otherwise), or with an explicit ``kind``, pydantic ``schema`` and ``build(keys,
    n)`` (``n`` the robot's joint count)."""
    if cls is None and build is None:
        return lambda c: register_reference(c, kind=kind, schema=schema)
    name = kind or getattr(cls, "kind", "")
    if cls is not None:
        from ._schema import field_schema

        if schema is None:
            schema = field_schema(cls, exclude=("n",))
        names = {f.name for f in dataclasses.fields(cls)} if dataclasses.is_dataclass(cls) else set()
        build = (lambda keys, n: cls(**keys, n=n)) if "n" in names else (lambda keys, n: cls(**keys))
    _REGISTRY.add(name, Entry(name, schema, build), identity=cls if cls is not None else build)
    return cls


def reference_kinds() -> tuple[str, ...]:
    """The registered reference kinds."""
    return _REGISTRY.kinds()


def reference_builder(kind: str):
    """``(schema, build)`` of a registered reference kind."""
    e = _REGISTRY[kind]
    return e.schema, e.build


class _Keys(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, frozen=True)


class SinusoidKeys(_Keys):
    amplitude: PerJoint = 1.0
    frequency: PerJoint = 1.0
    phase: PerJoint = 0.0
    offset: PerJoint = 0.0


class SumOfSinesKeys(_Keys):
    amplitudes: list[list[float]]
    frequencies: list[list[float]]
    phases: list[list[float]] | None = None
    offset: PerJoint | None = None


class QuinticKeys(_Keys):
    q0: list[float]
    q1: list[float]
    t1: float
    t0: float = 0.0


register_reference(kind="sinusoid", schema=SinusoidKeys,
                   build=lambda k, n: Sinusoid(n, *(as_vector(f"reference.{key}", k[key], n)
                                                    for key in ("amplitude", "frequency", "phase", "offset"))))
register_reference(kind="sum_of_sines", schema=SumOfSinesKeys,
                   build=lambda k, n: SumOfSines(k["amplitudes"], k["frequencies"], k["phases"],
                                                 None if k["offset"] is None else
                                                 as_vector("reference.offset", k["offset"], n)))
register_reference(kind="quintic", schema=QuinticKeys,
                   build=lambda k, n: Quintic(k["q0"], k["q1"], k["t1"], k["t0"]))
