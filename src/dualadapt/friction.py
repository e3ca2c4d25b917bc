r"""Joint friction models of the plant (and of a controller's known-friction compensation).

Every model here is a member of the per-joint Stribeck family

.. math::

    F_i(\dot q_i) = \bigl(F_{c,i} + (F_{s,i} - F_{c,i})\, e^{-(\dot q_i / v_{s,i})^2}\bigr)\operatorname{sign}(\dot q_i)
                    + F_{v,i}\,\dot q_i ,

with ``sign(0) = 0``.  The paper's friction (section VI) is viscous + Coulomb,
``F = 0.5 dq + 0.2 sign(dq)``: ``F_s = F_c`` (no Stribeck dip).  One kernel evaluates the whole
family; each row of the parameter array is ``[F_c, F_s, v_s, F_v]`` for one joint.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ._jit import kernel
from ._validate import as_vector

__all__ = ["Friction", "ViscousCoulomb", "Stribeck", "NoFriction"]


@kernel
def stribeck_friction(dq, f, F, n=-1):
    """Friction torque of every joint; ``f`` rows are ``[F_c, F_s, v_s, F_v]`` (``n``: the
    joint count as a compile-time constant, else ``len(dq)``)."""
    for i in range(dq.shape[0] if n < 0 else n):
        v = dq[i]
        sgn = 1.0 if v > 0.0 else (-1.0 if v < 0.0 else 0.0)
        fc, fs, vs, fv = f[i, 0], f[i, 1], f[i, 2], f[i, 3]
        level = fc
        if fs != fc:
            r = v / vs
            level += (fs - fc) * math.exp(-r * r)
        F[i] = level * sgn + fv * v


@dataclass(frozen=True)
class Friction:
    """Per-joint Stribeck friction; use the named constructors below.

    Parameters
    ----------
    coulomb, static, stribeck_velocity, viscous : array_like, shape (n,)
        ``F_c >= 0``, ``F_s >= 0``, ``v_s > 0`` and ``F_v >= 0`` for each joint.
    """

    coulomb: np.ndarray
    static: np.ndarray
    stribeck_velocity: np.ndarray
    viscous: np.ndarray
    table: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        fc = as_vector("friction coulomb", self.coulomb)
        n = fc.shape[0]
        fs = as_vector("friction static", self.static, n)
        vs = as_vector("friction stribeck_velocity", self.stribeck_velocity, n)
        fv = as_vector("friction viscous", self.viscous, n)
        for name, arr in (("coulomb", fc), ("static", fs), ("viscous", fv)):
            if np.any(arr < 0):
                raise ValueError(f"friction {name} coefficients must be >= 0, got {arr.tolist()}")
        if np.any(vs <= 0):
            raise ValueError(f"friction stribeck_velocity must be > 0, got {vs.tolist()}")
        for name, arr in (("coulomb", fc), ("static", fs), ("stribeck_velocity", vs), ("viscous", fv)):
            object.__setattr__(self, name, arr)
        object.__setattr__(self, "table", np.ascontiguousarray(np.column_stack([fc, fs, vs, fv])))

    @property
    def n_joints(self) -> int:
        return int(self.coulomb.shape[0])

    kernel = staticmethod(stribeck_friction)

    def __call__(self, dq) -> np.ndarray:
        """Friction torque ``F(dq)``, shape ``(n,)``."""
        out = np.empty(self.n_joints)
        stribeck_friction(as_vector("dq", dq, self.n_joints), self.table, out)
        return out

    def __eq__(self, other):
        return isinstance(other, Friction) and np.array_equal(self.table, other.table)

    def __hash__(self):
        return hash(self.table.tobytes())


def ViscousCoulomb(viscous, coulomb, n: int | None = None) -> Friction:
    """Viscous + Coulomb friction ``F = F_v dq + F_c sign(dq)`` (the paper's model).

    Scalars are broadcast to ``n`` joints (``n`` is then required).
    """
    fv = np.atleast_1d(np.asarray(viscous, dtype=float))
    fc = np.atleast_1d(np.asarray(coulomb, dtype=float))
    m = n if n is not None else max(fv.size, fc.size)
    fv = np.broadcast_to(fv, (m,)).copy() if fv.size == 1 else fv
    fc = np.broadcast_to(fc, (m,)).copy() if fc.size == 1 else fc
    return Friction(coulomb=fc, static=fc, stribeck_velocity=np.ones_like(fc), viscous=fv)


def Stribeck(coulomb, static, stribeck_velocity, viscous, n: int | None = None) -> Friction:
    """Coulomb + static (Stribeck) + viscous friction, per joint (scalars broadcast to ``n``)."""
    vals = [np.atleast_1d(np.asarray(x, dtype=float)) for x in (coulomb, static, stribeck_velocity, viscous)]
    m = n if n is not None else max(v.size for v in vals)
    vals = [np.broadcast_to(v, (m,)).copy() if v.size == 1 else v for v in vals]
    return Friction(*vals)


def NoFriction(n: int) -> Friction:
    """A frictionless joint set."""
    return ViscousCoulomb(0.0, 0.0, n=n)
