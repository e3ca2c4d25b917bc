r"""Closed-loop simulation of a plant and a controller: :func:`simulate`.

The closed-loop state is :math:`x = [q, \dot q, \hat a, \operatorname{vec}\Theta]` and

.. math::

    \dot q = \dot q,\qquad
    \ddot q = D(q)^{-1}\bigl(\tau - C(q,\dot q)\dot q - G(q) - F(\dot q)\bigr),\qquad
    \dot{\hat a} = -\Gamma Y^T s,\qquad \dot\Theta_i = -\lambda_i^{-1} s_i\,\xi(\dot q_i),

with :math:`\tau` from the controller evaluated at every stage (a continuous-time loop, as in
the paper), integrated by fixed-step classical Runge-Kutta (RK4).  ``D, C, G, F`` are the
**plant's**; the controller sees only its own model.  The loop is compiled once (numba) for
every compiled model, controller and trajectory; models that are not compiled (e.g. a URDF
robot) run the very same loop source as Python.

The run stops at the first step whose state is not finite, exceeds ``divergence_bound`` in
absolute value, or whose plant inertia matrix is not positive definite; the result then keeps
the data up to the last good step and says why and when (see :class:`SimulationResult`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from ._jit import helper, higher_order, instantiate, jit_enabled, unbound
from ._linalg import cholesky_solve
from ._validate import as_positive, as_vector
from .controllers.controller import Controller, ControllerState
from .controllers.law import LawWork, control_law
from .friction import Friction, NoFriction, stribeck_friction
from .models.base import RobotModel
from .result import SimulationResult, Status
from .trajectories import Trajectory

__all__ = ["Plant", "simulate"]


@dataclass(frozen=True)
class Plant:
    """The true arm: a rigid-body model with its true parameters, and joint friction.

    ``friction=None`` means frictionless.
    """

    model: RobotModel
    friction: Friction | None = None

    def __post_init__(self):
        if not isinstance(self.model, RobotModel):
            raise TypeError(f"Plant.model must be a RobotModel, got {type(self.model).__name__}")
        if self.friction is not None and self.friction.n_joints != self.model.n_joints:
            raise ValueError(
                f"Plant friction has {self.friction.n_joints} joints, the model has {self.model.n_joints}"
            )

    @property
    def n_joints(self) -> int:
        return self.model.n_joints

    @property
    def friction_table(self) -> np.ndarray:
        return (self.friction or NoFriction(self.n_joints)).table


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

    @staticmethod
    def allocate(n: int) -> "PlantWork":
        v = lambda: np.zeros(n)  # noqa: E731
        return PlantWork(v(), v(), v(), v(), v(), v(), np.zeros((n, n)), np.zeros((n, n)), v(), v(), v(),
                         np.zeros((n, n)))


class Record(NamedTuple):
    """Time-major arrays the loop fills; rows = steps + 1."""

    x: np.ndarray
    q_d: np.ndarray
    dq_d: np.ndarray
    ddq_d: np.ndarray
    tau: np.ndarray
    s: np.ndarray
    fhat: np.ndarray
    f: np.ndarray

    @staticmethod
    def allocate(rows: int, n: int, nx: int) -> "Record":
        z = lambda: np.empty((rows, n))  # noqa: E731
        return Record(np.empty((rows, nx)), z(), z(), z(), z(), z(), z(), z())


# bound by instantiate(): the plant model's kernels and the reference trajectory's kernel
PLANT_MASS = unbound("PLANT_MASS")
PLANT_CORIOLIS = unbound("PLANT_CORIOLIS")
PLANT_GRAVITY = unbound("PLANT_GRAVITY")
REFERENCE = unbound("REFERENCE")


@higher_order
def closed_loop_rhs(t, new_t, x, dx, pa, pc, pf, r, L, W, P, n, p, m):
    """dx/dt of the closed loop; returns False if the plant's D(q) is not positive definite.

    ``new_t`` False means ``t`` is the time of the previous call (RK4's two midpoint stages),
    whose reference is still in ``P``."""
    q = x[0:n]
    dq = x[n:2 * n]
    a_hat = x[2 * n:2 * n + p]
    theta = x[2 * n + p:]
    q_d, dq_d, ddq_d, tau, D, C, G, F, b = P.q_d, P.dq_d, P.ddq_d, P.tau, P.D, P.C, P.G, P.F, P.b
    if new_t:
        REFERENCE(t, r, q_d, dq_d, ddq_d)
    control_law(q, dq, a_hat, theta, q_d, dq_d, ddq_d, L, W,
                tau, dx[2 * n:2 * n + p], dx[2 * n + p:], P.s, P.fhat)
    PLANT_MASS(q, pa, pc, D)
    PLANT_CORIOLIS(q, dq, pa, pc, C)
    PLANT_GRAVITY(q, pa, pc, G)
    stribeck_friction(dq, pf, F)
    for i in range(n):
        acc = tau[i] - G[i] - F[i]
        for j in range(n):
            acc -= C[i, j] * dq[j]
        b[i] = acc
        dx[i] = dq[i]
    return cholesky_solve(D, b, P.L, dx[n:2 * n])


@helper
def _record(k, x, P, R):
    Rx, Rqd, Rdqd, Rddqd, Rtau, Rs, Rfhat, Rf = R.x, R.q_d, R.dq_d, R.ddq_d, R.tau, R.s, R.fhat, R.f
    q_d, dq_d, ddq_d, tau, s, fhat, F = P.q_d, P.dq_d, P.ddq_d, P.tau, P.s, P.fhat, P.F
    for j in range(x.shape[0]):
        Rx[k, j] = x[j]
    for i in range(tau.shape[0]):
        Rqd[k, i] = q_d[i]
        Rdqd[k, i] = dq_d[i]
        Rddqd[k, i] = ddq_d[i]
        Rtau[k, i] = tau[i]
        Rs[k, i] = s[i]
        Rfhat[k, i] = fhat[i]
        Rf[k, i] = F[i]


@higher_order
def simulate_loop(x, t0, dt, nsteps, bound, pa, pc, pf, r, L, W, P, K, R, n, p, m):
    """RK4 over ``nsteps`` steps from ``x`` (overwritten).  Returns ``(status, rows)``: the
    number of rows of ``R`` that hold data.  ``K`` holds five state-sized work vectors."""
    nx = x.shape[0]
    xt, k1, k2, k3, k4 = K[0], K[1], K[2], K[3], K[4]
    h2 = 0.5 * dt
    for k in range(nsteps + 1):
        t = t0 + k * dt
        # the four stages share one call site, so the closed loop is inlined (and compiled) once
        for stage in range(4):
            if stage == 0:
                ts = t
                for j in range(nx):
                    xt[j] = x[j]
            else:
                c = dt if stage == 3 else h2
                prev = K[stage]
                ts = t + c
                for j in range(nx):
                    xt[j] = x[j] + c * prev[j]
            ok = closed_loop_rhs(ts, stage != 2, xt, K[stage + 1], pa, pc, pf, r, L, W, P, n, p, m)
            if stage == 0:
                _record(k, x, P, R)
                if k == nsteps:
                    return (0 if ok else 3), k + 1
            if not ok:
                return 3, k + 1
        worst = 0.0
        for j in range(nx):
            x[j] += dt / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
            v = abs(x[j])
            if not v <= worst:  # NaN-aware max
                worst = v
        if not math.isfinite(worst):
            return 1, k + 1
        if worst > bound:
            return 2, k + 1
    return 0, nsteps + 1


def loop_bindings(plant: Plant, controller: Controller, reference: Trajectory) -> tuple:
    """The kernels the closed-loop templates call, as ``instantiate`` bindings."""
    pk = plant.model.kernels
    return (
        ("PLANT_MASS", pk.mass), ("PLANT_CORIOLIS", pk.coriolis), ("PLANT_GRAVITY", pk.gravity),
        ("REFERENCE", reference.kernel), ("REGRESSOR", controller.model.kernels.regressor),
    )


def loop_function(plant: Plant, controller: Controller, reference: Trajectory):
    """The closed loop with these kernels bound: compiled when both models are, else Python."""
    compiled = plant.model.compiled and controller.model.compiled and jit_enabled()
    return instantiate(simulate_loop, loop_bindings(plant, controller, reference), compiled)


def simulate(
    plant: Plant,
    controller: Controller,
    reference: Trajectory,
    *,
    t_final: float = 20.0,
    dt: float = 1e-3,
    q0=None,
    dq0=None,
    state0: ControllerState | None = None,
    divergence_bound: float = 1e6,
) -> SimulationResult:
    """Simulate ``plant`` under ``controller`` tracking ``reference`` from ``t = 0`` to ``t_final``.

    Parameters
    ----------
    plant, controller, reference
        The true arm, the controller (with its own model) and the desired motion; all must have
        the same number of joints.
    t_final, dt : float
        Simulated time and RK4 step, both > 0; ``t_final / dt`` must be a whole number.
    q0, dq0 : array_like, optional
        Initial plant state (default: on the reference at ``t = 0``, at rest).
    state0 : ControllerState, optional
        Initial estimates (default :meth:`Controller.initial_state`).
    divergence_bound : float
        A run whose state exceeds this in absolute value is stopped and reported as diverged.

    Returns
    -------
    SimulationResult
        Time-major arrays and a status; never NaN presented as data.
    """
    n = plant.n_joints
    if controller.n_joints != n or reference.n_joints != n:
        raise ValueError(
            f"joint counts differ: plant {n}, controller {controller.n_joints}, reference {reference.n_joints}"
        )
    t_final = as_positive("t_final", t_final)
    dt = as_positive("dt", dt)
    divergence_bound = as_positive("divergence_bound", divergence_bound)
    nsteps = int(round(t_final / dt))
    if nsteps < 1 or abs(nsteps * dt - t_final) > 1e-9 * max(1.0, t_final):
        raise ValueError(f"t_final / dt must be a whole number of steps >= 1, got t_final={t_final}, dt={dt}")
    q_ref0, _, _ = reference(0.0)
    q0 = q_ref0 if q0 is None else as_vector("q0", q0, n)
    dq0 = np.zeros(n) if dq0 is None else as_vector("dq0", dq0, n)
    state = controller.initial_state() if state0 is None else state0
    p, m = controller.n_params, controller.n_sets
    a_hat0 = as_vector("state0.a_hat", state.a_hat, p)
    theta0 = np.asarray(state.theta, dtype=np.float64)
    if theta0.shape != (n, m) or not np.all(np.isfinite(theta0)):
        raise ValueError(f"state0.theta must be finite with shape {(n, m)}, got {theta0.shape}")
    x0 = np.ascontiguousarray(np.concatenate([q0, dq0, a_hat0, theta0.ravel()]))

    work = LawWork.allocate(n, p, m)
    pwork = PlantWork.allocate(n)
    rec = Record.allocate(nsteps + 1, n, x0.shape[0])
    args = (
        x0.copy(), 0.0, dt, nsteps, divergence_bound,
        np.ascontiguousarray(plant.model.params), np.ascontiguousarray(plant.model.constants),
        plant.friction_table, reference.data, controller.law, work, pwork, np.zeros((5, x0.shape[0])), rec,
        n, p, m,
    )
    loop = loop_function(plant, controller, reference)
    code, rows = loop(*args)
    return SimulationResult.from_record(
        rec, rows, Status.from_code(int(code)), dt=dt, n=n, p=p, m=m,
        plant=plant, controller=controller, divergence_bound=divergence_bound,
    )
