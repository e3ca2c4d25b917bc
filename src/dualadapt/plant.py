r"""The true arm: a rigid-body model with its true parameters, a joint friction model, actuators
and events, and its compiled dynamics.

.. math::

    \ddot q = D(q)^{-1}\bigl(\tau - C(q,\dot q)\dot q - G(q) - F(q, \dot q, z)\bigr),\qquad
    \dot z = f_F(q, \dot q, z)

(paper, eq. 1), with ``D, C, G`` the **plant's** (the controller sees only its own model) and
``F`` the plant's friction model, whose internal state ``z`` (if it has one) the simulator
integrates with ``q, dq`` (:mod:`dualadapt.layout`).  Events change the parameters or the
friction coefficients from given times on; each interval between events is one row of the
arrays the loop reads.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from ._jit import helper, higher_order, unbound
from ._linalg import cholesky_solve
from .friction import FrictionModel, NoFriction
from .friction.model import flat_kernel
from .kernel_check import check_friction
from .layout import stacked
from .models.base import RobotModel
from .plant_parts import Actuator, PlantEvent

__all__ = ["Plant", "PlantData", "PlantWork", "plant_acceleration", "plant_bindings"]


@dataclass(frozen=True)
class Plant:
    """The true arm: a rigid-body model with its true parameters, joint friction, actuators and
    events.

    ``friction=None`` means frictionless; ``actuator=None`` means no torque limits; ``events``
    change the parameters or the friction at given times (a payload picked up, say).  An event's
    friction must be of the plant's friction model (the same kernel and state), with other
    coefficients.  ``engine``: ``None`` (the package's own compiled dynamics of ``model``) or a
    :class:`~dualadapt.mujoco.model.MujocoEngine` (MuJoCo computes the arm that ``model``
    describes; see :mod:`dualadapt.mujoco.model`).
    """

    model: RobotModel
    friction: FrictionModel | None = None
    actuator: Actuator | None = None
    events: tuple[PlantEvent, ...] = ()
    engine: object = None

    def __post_init__(self):
        if not isinstance(self.model, RobotModel):
            raise TypeError(f"Plant.model must be a RobotModel, got {type(self.model).__name__}")
        n = self.model.n_joints
        if self.friction is not None:
            if not isinstance(self.friction, FrictionModel):
                raise TypeError(f"Plant.friction must be a FrictionModel, got {type(self.friction).__name__}")
            if self.friction.n_joints != n:
                raise ValueError(f"Plant friction has {self.friction.n_joints} joints, the model has {n}")
        events = tuple(sorted(self.events, key=lambda e: e.t))
        base = self.friction_model
        for ev in events:
            if not isinstance(ev, PlantEvent):
                raise TypeError(f"Plant.events must be PlantEvent objects, got {type(ev).__name__}")
            if ev.params is not None:
                self.model.with_params(ev.params)  # validates length and physical consistency
            if ev.friction is not None:
                if ev.friction.n_joints != n:
                    raise ValueError(f"PlantEvent at t = {ev.t:g}: friction has {ev.friction.n_joints} joints, "
                                     f"the model {n}")
                if not base.compatible(ev.friction):
                    raise ValueError(f"PlantEvent at t = {ev.t:g}: its friction ({type(ev.friction).__name__}) is "
                                     f"not of the plant's friction model ({type(base).__name__}); an event changes "
                                     f"the coefficients, not the model")
        object.__setattr__(self, "events", events)
        check_friction(base)
        if self.engine is not None:
            from .mujoco.model import MujocoEngine

            if not isinstance(self.engine, MujocoEngine):
                raise TypeError(f"Plant.engine must be None or a MujocoEngine, got {type(self.engine).__name__}")
            from .models.vendor_gravity import VendorGravity

            if isinstance(self.model, VendorGravity):
                raise ValueError("a VendorGravity arm runs on the package's own plant (engine=None): MuJoCo computes "
                                 "the arm from its own model, with no vendor's gravity compensation")

    @property
    def n_joints(self) -> int:
        return self.model.n_joints

    @property
    def friction_model(self) -> FrictionModel:
        """The friction model the loop runs (a frictionless one when there is none)."""
        return self.friction if self.friction is not None else NoFriction(self.n_joints)

    @property
    def state_specs(self) -> tuple:
        """The states of the plant's parts (the friction model's, if it has one)."""
        st = self.friction_model.state
        return () if st is None else (st,)

    def data(self) -> "PlantData":
        """The arrays the compiled loop reads (one row per event interval)."""
        params = [np.asarray(self.model.params, dtype=np.float64)]
        fr = self.friction_model
        frictions = [fr.packed_data]
        for ev in self.events:
            params.append(params[-1] if ev.params is None else ev.params)
            frictions.append(frictions[-1] if ev.friction is None else ev.friction.packed_data)
        limits = (self.actuator or Actuator()).packed(self.n_joints)
        specs = self.state_specs
        return PlantData(
            np.ascontiguousarray(np.array(params)), np.ascontiguousarray(np.array(frictions)),
            np.array([ev.t for ev in self.events], dtype=np.float64),
            np.require(self.model.constants, np.float64, "C"), limits, stacked(specs, "lower"),
            stacked(specs, "upper"),
        )


class PlantData(NamedTuple):
    params: np.ndarray  # (E + 1, p): the parameters in force before the first event, after each
    friction: np.ndarray  # (E + 1, nd): the friction model's data, likewise
    event_times: np.ndarray  # (E,), increasing
    constants: np.ndarray
    torque_limit: np.ndarray  # (n,) the torque limits, or (2 n,): then the rate limits (Actuator.packed)
    z_lo: np.ndarray  # the plant states' box
    z_hi: np.ndarray


class PlantWork(NamedTuple):
    q_d: np.ndarray
    dq_d: np.ndarray
    ddq_d: np.ndarray
    tau: np.ndarray
    s: np.ndarray
    fhat: np.ndarray
    D: np.ndarray
    C: np.ndarray
    G: np.ndarray
    F: np.ndarray
    b: np.ndarray
    L: np.ndarray
    f: np.ndarray  # tau - F, the torque left for the rigid body
    dzp: np.ndarray  # the plant states' derivative, where only the friction is wanted

    @staticmethod
    def allocate(n: int, nzp: int = 0) -> "PlantWork":
        v = lambda: np.zeros(n)  # noqa: E731
        return PlantWork(v(), v(), v(), v(), v(), v(), np.zeros((n, n)), np.zeros((n, n)), v(), v(), v(),
                         np.zeros((n, n)), v(), np.zeros(nzp))


# bound by instantiate(): the plant model's kernels and its friction model's kernel
N_JOINTS = unbound("N_JOINTS")
PLANT_MASS = unbound("PLANT_MASS")
PLANT_CORIOLIS = unbound("PLANT_CORIOLIS")
PLANT_GRAVITY = unbound("PLANT_GRAVITY")
PLANT_FORWARD = unbound("PLANT_FORWARD")
PLANT_FRICTION = unbound("PLANT_FRICTION")
MODEL_FORWARD = unbound("MODEL_FORWARD")


@helper
def event_row(t, times):
    """Index of the parameter row in force at time ``t``."""
    k = 0
    for j in range(times.shape[0]):
        if t >= times[j]:
            k = j + 1
    return k


@higher_order
def plant_friction(t, q, dq, zp, PD, F, dzp):
    """The plant's friction torque ``F`` (and its state's derivative ``dzp``) at time ``t``."""
    PLANT_FRICTION(q, dq, PD.friction[event_row(t, PD.event_times)], zp, dzp, F)


@higher_order
def plant_acceleration(t, q, dq, zp, tau, PD, P, ddq, dzp):
    """``ddq = D^-1 (tau - C dq - G - F)`` of the plant at time ``t`` (its event row), and the
    derivative ``dzp`` of its friction state ``zp``; False if ``D(q)`` is not positive definite.
    Leaves the friction torque in ``P.F``."""
    n = N_JOINTS
    k = event_row(t, PD.event_times)
    F, f = P.F, P.f
    PLANT_FRICTION(q, dq, PD.friction[k], zp, dzp, F)
    for i in range(n):
        f[i] = tau[i] - F[i]
    return PLANT_FORWARD(q, dq, f, PD.params[k], PD.constants, P, ddq)


@higher_order
def rigid_forward(q, dq, f, pa, pc, P, ddq):
    """``ddq = D^-1 (f - C dq - G)`` from the plant's mass, Coriolis and gravity kernels."""
    n = N_JOINTS
    D, C, G, b = P.D, P.C, P.G, P.b
    PLANT_MASS(q, pa, pc, D)
    PLANT_CORIOLIS(q, dq, pa, pc, C)
    PLANT_GRAVITY(q, pa, pc, G)
    for i in range(n):
        acc = f[i] - G[i]
        for j in range(n):
            acc -= C[i, j] * dq[j]
        b[i] = acc
    return cholesky_solve(D, b, P.L, ddq)


@higher_order
def model_forward(q, dq, f, pa, pc, P, ddq):
    """The plant model's own forward-dynamics kernel."""
    return MODEL_FORWARD(q, dq, f, pa, pc, ddq)


def plant_bindings(plant: Plant) -> tuple:
    """The kernels the plant's templates call, as ``instantiate`` bindings."""
    pk = plant.model.kernels
    forward = (("PLANT_FORWARD", rigid_forward),) if pk.forward is None else \
        (("PLANT_FORWARD", model_forward), ("MODEL_FORWARD", pk.forward))
    return (("PLANT_MASS", pk.mass), ("PLANT_CORIOLIS", pk.coriolis), ("PLANT_GRAVITY", pk.gravity),
            ("PLANT_FRICTION", flat_kernel(plant.friction_model))) + forward
