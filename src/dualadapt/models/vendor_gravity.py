r"""An arm behind a torque interface that compensates its own gravity: :class:`VendorGravity`.

A torque-controlled robot's interface often adds the vendor's gravity model to what the user
commands (a Franka's does: the torque sent through libfranka excludes gravity).  With the
vendor's parameters :math:`a_v` and :math:`g_v(q) = G(q, a_v)`, the arm the user's controller
drives is

.. math::

    D(q)\ddot q + C(q,\dot q)\dot q + G(q) - g_v(q) = \tau_{\text{cmd}},

a rigid body whose gravity is what the vendor's model leaves (zero where it is exact, the
payload's where the arm carries one the vendor was not told of).  Its linear parametrisation is
the arm's, :math:`Y a + y_0 - g_v(q)`: the same regressor and parameters, with the vendor's
gravity in the known part.  So a controller on this model sends :math:`\tau - g_v(q)` (its
computed torque minus the vendor's gravity), the adaptive law learns the arm's parameters from
the residual dynamics alone, and its torque limits and rate limits apply to the command, the
way the interface applies them.  As a plant, the same model is the robot adding :math:`g_v(q)`
back to the command.

The vendor's parameters are fixed when the robot is built: a later change of the arm (a
:class:`~dualadapt.plant_parts.PlantEvent`, :meth:`VendorGravity.with_params`) keeps them, as a
real robot's gravity compensation keeps the load it was configured with.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from .._jit import CALLS_PYTHON, bound_template, calls_python, kernel, unbound
from .._linalg import stack_array
from .._validate import as_vector
from .base import ModelKernels, RobotModel

__all__ = ["VendorGravity"]

#: bound per base model (bound_template): its kernels, and its joint and parameter counts
BASE_MASS = unbound("BASE_MASS")
BASE_CORIOLIS = unbound("BASE_CORIOLIS")
BASE_GRAVITY = unbound("BASE_GRAVITY")
BASE_REGRESSOR = unbound("BASE_REGRESSOR")
BASE_FORWARD = unbound("BASE_FORWARD")
BASE_INVERSE = unbound("BASE_INVERSE")
N_J = unbound("N_J")
N_P = unbound("N_P")


# the constants are [a_v, the base model's constants]
def _mass(q, a, c, D):
    BASE_MASS(q, a, c[N_P:], D)


def _coriolis(q, dq, a, c, C):
    BASE_CORIOLIS(q, dq, a, c[N_P:], C)


def _gravity(q, a, c, G):
    BASE_GRAVITY(q, a, c[N_P:], G)
    gv = stack_array(N_J)
    BASE_GRAVITY(q, c[:N_P], c[N_P:], gv)
    for i in range(N_J):
        G[i] -= gv[i]


def _regressor(q, dq, dq_r, ddq_r, c, Y, y0):
    BASE_REGRESSOR(q, dq, dq_r, ddq_r, c[N_P:], Y, y0)
    gv = stack_array(N_J)
    BASE_GRAVITY(q, c[:N_P], c[N_P:], gv)
    for i in range(N_J):
        y0[i] -= gv[i]


def _forward(q, dq, f, a, c, ddq):
    fv = stack_array(N_J)  # the command plus what the vendor adds
    BASE_GRAVITY(q, c[:N_P], c[N_P:], fv)
    for i in range(N_J):
        fv[i] += f[i]
    return BASE_FORWARD(q, dq, fv, a, c[N_P:], ddq)


def _inverse(q, dq, ddq, a, c, tau):
    BASE_INVERSE(q, dq, ddq, a, c[N_P:], tau)
    gv = stack_array(N_J)
    BASE_GRAVITY(q, c[:N_P], c[N_P:], gv)
    for i in range(N_J):
        tau[i] -= gv[i]


@lru_cache(maxsize=None)
def _kernels(base: ModelKernels, n: int, p: int, compiled: bool) -> ModelKernels:
    """The wrapped kernels of a base model's (one set per base kernels and sizes)."""
    bound = dict(BASE_MASS=base.mass, BASE_CORIOLIS=base.coriolis, BASE_GRAVITY=base.gravity,
                 BASE_REGRESSOR=base.regressor, N_J=n, N_P=p)
    if base.forward is not None:
        bound["BASE_FORWARD"] = base.forward
    if base.inverse is not None:
        bound["BASE_INVERSE"] = base.inverse
    python = calls_python(base)

    def make(fn):
        f = bound_template(fn, **bound)
        if compiled:
            f = kernel(f)
        if python:
            setattr(f, CALLS_PYTHON, True)
        return f

    return ModelKernels(make(_mass), make(_coriolis), make(_gravity), make(_regressor),
                        None if base.forward is None else make(_forward),
                        None if base.inverse is None else make(_inverse))


@dataclass(frozen=True, eq=False)
class VendorGravity(RobotModel):
    """``base`` behind an interface that adds the vendor's gravity ``G(q, vendor_params)`` (module
    docstring); ``vendor_params`` defaults to the base model's own parameters (an exact vendor
    model).  Parameters, their names and the known constants of ``base`` are its own."""

    base: RobotModel
    vendor_params: object = None

    def __post_init__(self):
        if not isinstance(self.base, RobotModel):
            raise TypeError(f"VendorGravity.base must be a RobotModel, got {type(self.base).__name__}")
        if isinstance(self.base, VendorGravity):
            raise TypeError("VendorGravity.base is already behind a vendor's gravity compensation")
        p = self.base.n_params
        a_v = self.base.params if self.vendor_params is None else self.vendor_params
        a_v = as_vector("VendorGravity.vendor_params", a_v, p)
        self.base.with_params(a_v)  # the base model validates them
        a_v.flags.writeable = False
        object.__setattr__(self, "vendor_params", a_v)

    @property
    def n_joints(self) -> int:
        return self.base.n_joints

    @property
    def params(self) -> np.ndarray:
        return self.base.params

    @property
    def param_names(self) -> tuple[str, ...]:
        return self.base.param_names

    @property
    def param_defaults(self) -> dict[str, float]:
        return self.base.param_defaults

    @property
    def constants(self) -> np.ndarray:
        return np.ascontiguousarray(np.concatenate([self.vendor_params, np.asarray(self.base.constants,
                                                                                   dtype=np.float64)]))

    @property
    def compiled(self) -> bool:  # type: ignore[override]
        return self.base.compiled

    @property
    def kernels(self) -> ModelKernels:
        return _kernels(self.base.kernels, self.n_joints, self.n_params, bool(self.base.compiled))

    def with_params(self, a) -> "VendorGravity":
        return VendorGravity(self.base.with_params(a), self.vendor_params)

    def vendor_gravity(self, q) -> np.ndarray:
        """:math:`g_v(q)`, what the interface adds to the command."""
        return self.base.with_params(self.vendor_params).gravity(q)

    def potential_energy(self, q) -> float:
        """The arm's potential less the vendor model's (whose gradient is ``g_v``)."""
        return self.base.potential_energy(q) - self.base.with_params(self.vendor_params).potential_energy(q)

    def raise_kernel_error(self) -> None:
        self.base.raise_kernel_error()

    def describe(self) -> str:
        return self.base.describe() + "\n(behind the vendor's gravity compensation)"

    def __getattr__(self, name):
        # what only the base model has (a URDF robot's name, its Pinocchio model, its dynamics path)
        if name.startswith("__") or name in ("base", "vendor_params"):
            raise AttributeError(name)
        return getattr(self.base, name)

    def __reduce__(self):
        return (VendorGravity, (self.base, np.array(self.vendor_params)))
