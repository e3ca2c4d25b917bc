r"""The Stribeck family of static joint friction: the paper's viscous + Coulomb model and its
relatives.

.. math::

    F_i(\dot q_i) = \bigl(F_{c,i} + (F_{s,i} - F_{c,i})\, e^{-(\dot q_i / v_{s,i})^2}\bigr)\operatorname{sign}(\dot q_i)
                    + F_{v,i}\,\dot q_i ,

with ``sign(0) = 0``.  The paper's friction (section VI) is viscous + Coulomb,
``F = 0.5 dq + 0.2 sign(dq)``: ``F_s = F_c`` (no Stribeck dip).  One kernel evaluates the whole
family; its data are the blocks ``coulomb``, ``static``, ``stribeck_velocity`` and ``viscous``
(one entry a joint).  It has no state.

Scenario files: ``model = "viscous_coulomb"`` (``viscous``, ``coulomb``), ``"stribeck"`` (also
``static``, ``stribeck_velocity``) or ``"none"``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Union

import numpy as np
from pydantic import BaseModel, ConfigDict

from .._jit import kernel
from .._validate import as_vector
from .model import FrictionModel, register_friction

__all__ = ["Friction", "ViscousCoulomb", "Stribeck", "NoFriction", "stribeck_friction"]


@kernel
def stribeck_friction(q, dq, d, z, dz, F):
    """Friction torque of every joint from ``d.coulomb``, ``d.static``, ``d.stribeck_velocity``
    and ``d.viscous``."""
    for i in range(dq.shape[0]):
        v = dq[i]
        sgn = 1.0 if v > 0.0 else (-1.0 if v < 0.0 else 0.0)
        fc, fs, vs, fv = d.coulomb[i], d.static[i], d.stribeck_velocity[i], d.viscous[i]
        level = fc
        if fs != fc:
            r = v / vs
            level += (fs - fc) * math.exp(-r * r)
        F[i] = level * sgn + fv * v


@dataclass(frozen=True)
class Friction(FrictionModel):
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

    kernel = staticmethod(stribeck_friction)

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
        #: one row ``[F_c, F_s, v_s, F_v]`` per joint
        object.__setattr__(self, "table", np.ascontiguousarray(np.column_stack([fc, fs, vs, fv])))

    @property
    def n_joints(self) -> int:
        return int(self.coulomb.shape[0])

    @property
    def data(self) -> dict:
        return {"coulomb": self.coulomb, "static": self.static, "stribeck_velocity": self.stribeck_velocity,
                "viscous": self.viscous}

    def describe(self) -> str:
        if not np.any(self.table[:, [0, 1, 3]]):
            return "no friction"
        rows = [f"Fv={fv:g} Fc={fc:g}" + ("" if fs == fc else f" Fs={fs:g} vs={vs:g}") for fc, fs, vs, fv in self.table]
        if len(set(rows)) == 1:
            return f"{rows[0]} on every joint"
        return "; ".join(f"joint {i + 1}: {r}" for i, r in enumerate(rows))

    def __eq__(self, other):
        return isinstance(other, Friction) and np.array_equal(self.table, other.table)

    def __hash__(self):
        return hash(self.table.tobytes())


def _broadcast(values, n):
    vals = [np.atleast_1d(np.asarray(x, dtype=float)) for x in values]
    m = n if n is not None else max(v.size for v in vals)
    return [np.broadcast_to(v, (m,)).copy() if v.size == 1 else v for v in vals]


def ViscousCoulomb(viscous, coulomb, n: int | None = None) -> Friction:
    """Viscous + Coulomb friction ``F = F_v dq + F_c sign(dq)`` (the paper's model).

    Scalars are broadcast to ``n`` joints (``n`` is then required)."""
    fv, fc = _broadcast((viscous, coulomb), n)
    return Friction(coulomb=fc, static=fc, stribeck_velocity=np.ones_like(fc), viscous=fv)


def Stribeck(coulomb, static, stribeck_velocity, viscous, n: int | None = None) -> Friction:
    """Coulomb + static (Stribeck) + viscous friction, per joint (scalars broadcast to ``n``)."""
    return Friction(*_broadcast((coulomb, static, stribeck_velocity, viscous), n))


def NoFriction(n: int) -> Friction:
    """A frictionless joint set."""
    return ViscousCoulomb(0.0, 0.0, n=n)


# -- scenario files ------------------------------------------------------------------------------
PerJoint = Union[float, list[float]]


class _Spec(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, frozen=True)


class ViscousCoulombSpec(_Spec):
    viscous: PerJoint = 0.0
    coulomb: PerJoint = 0.0


class StribeckSpec(_Spec):
    viscous: PerJoint = 0.0
    coulomb: PerJoint = 0.0
    static: PerJoint
    stribeck_velocity: PerJoint


class NoFrictionSpec(_Spec):
    pass


def _per_joint(name, v, n):
    arr = np.asarray(v, dtype=float)
    arr = np.full(n, float(arr)) if arr.ndim == 0 else arr
    if arr.shape != (n,):
        raise ValueError(f"{name}: needs one value or {n} (one per joint), got {arr.tolist()}")
    return arr


register_friction(kind="viscous_coulomb", schema=ViscousCoulombSpec,
                  build=lambda s, n: ViscousCoulomb(_per_joint("viscous", s["viscous"], n),
                                                    _per_joint("coulomb", s["coulomb"], n), n=n))
register_friction(kind="stribeck", schema=StribeckSpec,
                  build=lambda s, n: Stribeck(*(_per_joint(k, s[k], n) for k in
                                                ("coulomb", "static", "stribeck_velocity", "viscous")), n=n))
register_friction(kind="none", schema=NoFrictionSpec, build=lambda s, n: NoFriction(n))
