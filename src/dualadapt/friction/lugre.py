r"""LuGre dynamic friction: a bristle deflection per joint (Canudas de Wit, Olsson, Astrom and
Lischinsky 1995).

.. math::

    \dot z_i = v_i - \frac{\sigma_{0,i}\,\lvert v_i\rvert}{g_i(v_i)}\, z_i,\qquad
    g_i(v) = F_{c,i} + (F_{s,i} - F_{c,i})\, e^{-(v / v_{s,i})^2},\qquad
    F_i = \sigma_{0,i} z_i + \sigma_{1,i}\dot z_i + \sigma_{2,i} v_i ,

with :math:`v_i = \dot q_i` (eqs. 1-3 of the paper, per joint).  In steady sliding
(:math:`\dot z = 0`) the torque is the Stribeck curve
:math:`F = g(v)\operatorname{sign} v + \sigma_2 v` (:meth:`LuGre.steady_state`); at rest, below the
breakaway torque, the bristles act as a stiff spring :math:`\sigma_0` with damping
:math:`\sigma_1`: small motions are pre-sliding, with hysteresis, not the instant stick of a sign
function.  Its state is ``bristle`` (:math:`z`, rad), starting at 0.

The bristle dynamics are fast: the deflection's own rate is up to :math:`\sigma_0 |v| / F_c`, and
the spring :math:`\sigma_0` on the joint's inertia rings at :math:`\sqrt{\sigma_0 / D}`.
:meth:`LuGre.largest_step` gives the integrator step that resolves both for a given arm and speed;
a scenario whose step is larger is refused with the step it needs.

References
----------
Canudas de Wit, C., Olsson, H., Astrom, K. J. and Lischinsky, P., "A new model for control of
systems with friction", IEEE Transactions on Automatic Control 40(3), 1995.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from pydantic import BaseModel, ConfigDict

from .._jit import kernel
from .._validate import as_vector
from ..layout import StateSpec
from .model import FrictionModel, register_friction
from .stribeck import PerJoint, _per_joint

__all__ = ["LuGre", "lugre_friction"]

#: RK4 is stable to about 2.8 / rate; the step resolves the fastest rate with this margin
_RK4_RESOLUTION = 1.0


@kernel
def lugre_friction(q, dq, d, z, dz, F):
    """``d``: ``sigma0, sigma1, sigma2, coulomb, static, stribeck_velocity`` (one entry a joint);
    its state ``z.bristle``."""
    zb, dzb = z.bristle, dz.bristle
    for i in range(dq.shape[0]):
        s0, s1, s2 = d.sigma0[i], d.sigma1[i], d.sigma2[i]
        fc, fs, vs = d.coulomb[i], d.static[i], d.stribeck_velocity[i]
        v = dq[i]
        r = v / vs
        g = fc + (fs - fc) * math.exp(-r * r)
        zdot = v - s0 * abs(v) * zb[i] / g
        dzb[i] = zdot
        F[i] = s0 * zb[i] + s1 * zdot + s2 * v


@dataclass(frozen=True)
class LuGre(FrictionModel):
    """LuGre friction per joint (module docstring).

    Parameters
    ----------
    sigma0, sigma1, sigma2 : array_like, shape (n,)
        Bristle stiffness (N m/rad, > 0), bristle damping (N m s/rad, >= 0) and viscous
        coefficient (N m s/rad, >= 0).
    coulomb, static, stribeck_velocity : array_like, shape (n,)
        :math:`F_c > 0`, :math:`F_s \\ge F_c` (N m) and :math:`v_s > 0` (rad/s).
    """

    sigma0: np.ndarray
    sigma1: np.ndarray
    sigma2: np.ndarray
    coulomb: np.ndarray
    static: np.ndarray
    stribeck_velocity: np.ndarray
    table: np.ndarray = field(init=False, repr=False, compare=False)

    kernel = staticmethod(lugre_friction)
    kind = "lugre"

    def __post_init__(self):
        s0 = as_vector("LuGre sigma0", self.sigma0)
        n = s0.shape[0]
        vals = {"sigma0": s0}
        for name in ("sigma1", "sigma2", "coulomb", "static", "stribeck_velocity"):
            vals[name] = as_vector(f"LuGre {name}", getattr(self, name), n)
        for name in ("sigma0", "coulomb", "stribeck_velocity"):
            if np.any(vals[name] <= 0):
                raise ValueError(f"LuGre {name} must be > 0 on every joint, got {vals[name].tolist()}")
        for name in ("sigma1", "sigma2"):
            if np.any(vals[name] < 0):
                raise ValueError(f"LuGre {name} must be >= 0 on every joint, got {vals[name].tolist()}")
        if np.any(vals["static"] < vals["coulomb"]):
            raise ValueError(f"LuGre static must be >= coulomb on every joint (the breakaway torque is the larger), "
                             f"got static {vals['static'].tolist()}, coulomb {vals['coulomb'].tolist()}")
        for name, arr in vals.items():
            object.__setattr__(self, name, arr)
        object.__setattr__(self, "table", np.ascontiguousarray(np.column_stack(
            [vals[k] for k in ("sigma0", "sigma1", "sigma2", "coulomb", "static", "stribeck_velocity")])))

    @property
    def n_joints(self) -> int:
        return int(self.sigma0.shape[0])

    @property
    def data(self) -> dict:
        return {k: getattr(self, k) for k in ("sigma0", "sigma1", "sigma2", "coulomb", "static", "stribeck_velocity")}

    @property
    def state(self) -> StateSpec:
        return StateSpec("bristle", np.zeros(self.n_joints), tuple(str(i + 1) for i in range(self.n_joints)))

    def steady_state(self, dq) -> np.ndarray:
        """:math:`g(v)\\operatorname{sign} v + \\sigma_2 v`: the torque in steady sliding."""
        v = np.asarray(dq, dtype=np.float64)
        g = self.coulomb + (self.static - self.coulomb) * np.exp(-(v / self.stribeck_velocity) ** 2)
        return g * np.sign(v) + self.sigma2 * v

    def largest_step(self, inertia: float, speed: float) -> float:
        """The largest RK4 step that resolves the bristles on a joint of smallest ``inertia``
        (kg m^2, the smallest eigenvalue of ``D(q)``) moving at up to ``speed`` (rad/s): the
        inverse of the fastest of the deflection's rate :math:`\\sigma_0 |v| / F_c`, the
        pre-sliding spring :math:`\\sqrt{\\sigma_0 / D}` and its damping
        :math:`(\\sigma_1 + \\sigma_2) / D`."""
        rate = max(float(np.max(self.sigma0 * speed / self.coulomb)),
                   float(np.max(np.sqrt(self.sigma0 / inertia))),
                   float(np.max((self.sigma1 + self.sigma2) / inertia)))
        return _RK4_RESOLUTION / rate

    def describe(self) -> str:
        rows = [f"sigma0={a:g} sigma1={b:g} sigma2={c:g} Fc={d:g} Fs={e:g} vs={f:g}" for a, b, c, d, e, f in self.table]
        return "LuGre " + (f"{rows[0]} on every joint" if len(set(rows)) == 1 else
                           "; ".join(f"joint {i + 1}: {r}" for i, r in enumerate(rows)))

    def __eq__(self, other):
        return isinstance(other, LuGre) and np.array_equal(self.table, other.table)

    def __hash__(self):
        return hash(self.table.tobytes())


class LuGreSpec(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, frozen=True)
    sigma0: PerJoint
    sigma1: PerJoint = 0.0
    sigma2: PerJoint = 0.0
    coulomb: PerJoint
    static: PerJoint
    stribeck_velocity: PerJoint


register_friction(kind="lugre", schema=LuGreSpec,
                  build=lambda s, n: LuGre(*(_per_joint(k, s[k], n) for k in
                                             ("sigma0", "sigma1", "sigma2", "coulomb", "static",
                                              "stribeck_velocity"))))
