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
from ._linalg import all_finite, cholesky_solve
from ._validate import as_positive, as_vector
from .controllers.controller import Controller, ControllerState
from .controllers.law import (F_ANTI_WINDUP, N_JOINTS, N_PARAMS, LawWork, control_law, controller_step, project,
                              saturate, size_bindings)
from .friction import Friction, NoFriction, stribeck_friction
from .models.base import RobotModel
from .plant_parts import Actuator, PlantEvent
from .sensors import Sensor
from .result import SimulationResult, Status
from .trajectories import Trajectory

__all__ = ["Plant", "simulate"]


@dataclass(frozen=True)
class Plant:
    """The true arm: a rigid-body model with its true parameters, joint friction, actuators and
    events.

    ``friction=None`` means frictionless; ``actuator=None`` means no torque limits; ``events``
    change the parameters or the friction at given times (a payload picked up, say).
    """

    model: RobotModel
    friction: Friction | None = None
    actuator: Actuator | None = None
    events: tuple[PlantEvent, ...] = ()

    def __post_init__(self):
        if not isinstance(self.model, RobotModel):
            raise TypeError(f"Plant.model must be a RobotModel, got {type(self.model).__name__}")
        n = self.model.n_joints
        if self.friction is not None and self.friction.n_joints != n:
            raise ValueError(f"Plant friction has {self.friction.n_joints} joints, the model has {n}")
        events = tuple(sorted(self.events, key=lambda e: e.t))
        for ev in events:
            if not isinstance(ev, PlantEvent):
                raise TypeError(f"Plant.events must be PlantEvent objects, got {type(ev).__name__}")
            if ev.params is not None:
                self.model.with_params(ev.params)  # validates length and physical consistency
            if ev.friction is not None and ev.friction.n_joints != n:
                raise ValueError(f"PlantEvent at t = {ev.t:g}: friction has {ev.friction.n_joints} joints, the model {n}")
        object.__setattr__(self, "events", events)

    @property
    def n_joints(self) -> int:
        return self.model.n_joints

    @property
    def friction_table(self) -> np.ndarray:
        return (self.friction or NoFriction(self.n_joints)).table

    def data(self) -> "PlantData":
        """The arrays the compiled loop reads (one row per event interval)."""
        params = [np.asarray(self.model.params, dtype=np.float64)]
        frictions = [self.friction_table]
        for ev in self.events:
            params.append(params[-1] if ev.params is None else ev.params)
            frictions.append(frictions[-1] if ev.friction is None else ev.friction.table)
        limits = (self.actuator or Actuator()).limits(self.n_joints)
        return PlantData(
            np.ascontiguousarray(np.array(params)), np.ascontiguousarray(np.array(frictions)),
            np.array([ev.t for ev in self.events], dtype=np.float64),
            np.require(self.model.constants, np.float64, "C"), limits,
        )


class PlantData(NamedTuple):
    params: np.ndarray  # (E + 1, p): the parameters in force before the first event, after each
    friction: np.ndarray  # (E + 1, n, 4)
    event_times: np.ndarray  # (E,), increasing
    constants: np.ndarray
    torque_limit: np.ndarray  # (n,)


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
    f: np.ndarray  # tau - F(dq), the torque left for the rigid body

    @staticmethod
    def allocate(n: int) -> "PlantWork":
        v = lambda: np.zeros(n)  # noqa: E731
        return PlantWork(v(), v(), v(), v(), v(), v(), np.zeros((n, n)), np.zeros((n, n)), v(), v(), v(),
                         np.zeros((n, n)), v())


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
PLANT_FORWARD = unbound("PLANT_FORWARD")
MODEL_FORWARD = unbound("MODEL_FORWARD")


@helper
def state_status(x, bound):
    """0 if the state is finite and within ``bound``; 1 if not finite; 2 if beyond the bound."""
    worst = 0.0
    for j in range(x.shape[0]):
        v = abs(x[j])
        if not v <= worst:  # NaN-aware max
            worst = v
    if not math.isfinite(worst):
        return 1
    if worst > bound:
        return 2
    return 0


@helper
def event_row(t, times):
    """Index of the parameter row in force at time ``t``."""
    k = 0
    for j in range(times.shape[0]):
        if t >= times[j]:
            k = j + 1
    return k


@higher_order
def plant_acceleration(t, q, dq, tau, PD, P, ddq):
    """``ddq = D^-1 (tau - C dq - G - F)`` of the plant at time ``t`` (its event row); False if
    ``D(q)`` is not positive definite.  Leaves the friction torque in ``P.F``."""
    n = N_JOINTS
    k = event_row(t, PD.event_times)
    pa = PD.params[k]
    pc = PD.constants
    F, f = P.F, P.f
    stribeck_friction(dq, PD.friction[k], F, n)
    for i in range(n):
        f[i] = tau[i] - F[i]
    return PLANT_FORWARD(q, dq, f, pa, pc, P, ddq)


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


@higher_order
def closed_loop_rhs(t, new_t, x, dx, PD, r, L, W, P):
    """dx/dt of the continuous closed loop; returns False if the plant's D(q) is not positive
    definite.

    ``new_t`` False means ``t`` is the time of the previous call (RK4's second midpoint stage,
    and a step's first stage, which is the previous step's last), whose reference is still in
    ``P``."""
    n, p = N_JOINTS, N_PARAMS
    q = x[0:n]
    dq = x[n:2 * n]
    a_hat = x[2 * n:2 * n + p]
    theta = x[2 * n + p:]
    q_d, dq_d, ddq_d, tau = P.q_d, P.dq_d, P.ddq_d, P.tau
    if new_t:
        REFERENCE(t, r, q_d, dq_d, ddq_d)
    control_law(q, dq, a_hat, theta, q_d, dq_d, ddq_d, L, W,
                tau, dx[2 * n:2 * n + p], dx[2 * n + p:], P.s, P.fhat)
    if saturate(tau, PD.torque_limit, n) and L.flags[F_ANTI_WINDUP] != 0:
        for j in range(2 * n, x.shape[0]):
            dx[j] = 0.0
    for i in range(n):
        dx[i] = dq[i]
    return plant_acceleration(t, q, dq, tau, PD, P, dx[n:2 * n])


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
def simulate_loop(x, t0, dt, nsteps, bound, PD, r, L, W, P, K, R):
    """RK4 over ``nsteps`` steps from ``x`` (overwritten).  Returns ``(status, rows)``: the
    number of rows of ``R`` that hold data.  ``K`` holds five state-sized work vectors."""
    n, p = N_JOINTS, N_PARAMS
    nx = x.shape[0]
    xt, k1, k2, k3, k4 = K[0], K[1], K[2], K[3], K[4]
    h2 = 0.5 * dt
    for k in range(nsteps + 1):
        t = t0 + k * dt
        # the four stages share one call site, so the closed loop is inlined (and compiled) once;
        # the reference is evaluated twice a step: at t + dt/2 and at t + dt (the next step's t,
        # computed the same way, so the value carried over is exactly the one recorded)
        for stage in range(4):
            if stage == 0:
                ts = t
                for j in range(nx):
                    xt[j] = x[j]
            else:
                c = dt if stage == 3 else h2
                prev = K[stage]
                ts = t0 + (k + 1) * dt if stage == 3 else t + h2
                for j in range(nx):
                    xt[j] = x[j] + c * prev[j]
            new_t = stage == 1 or stage == 3 or k == 0
            ok = closed_loop_rhs(ts, new_t, xt, K[stage + 1], PD, r, L, W, P)
            if stage == 0:
                _record(k, x, P, R)
                if k == nsteps:
                    return (0 if ok else 3), k + 1
            if not ok:
                # a stage state that blew up within the step is a divergence, not a singular D
                return (3 if all_finite(xt) else 1), k + 1
        for j in range(nx):
            x[j] += dt / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
        project(x[2 * n:2 * n + p], L.a_lo, L.a_hi, p)
        code = state_status(x, bound)
        if code != 0:
            return code, k + 1
    return 0, nsteps + 1


@higher_order
def sampled_loop(x, t0, dt, nsub, nsamples, bound, PD, r, L, W, P, K, R, S):
    """Sampled-data run: a digital controller every ``nsub * dt`` with a zero-order hold, the
    plant integrated by RK4 at ``dt`` in between.  Returns ``(status, rows)``; one row of ``R``
    per control sample.

    ``S`` (SensorData) holds the measurement noise of every sample, the velocity mode (0:
    measured ``dq``; 1: first-order filtered finite difference of the measured ``q``) and the
    one-sample delay flag.  ``K[0]`` holds the next controller state, ``K[1..4]`` RK4 stages.
    """
    n = N_JOINTS
    nx = x.shape[0]
    period = nsub * dt
    z_next, k1, k2, k3, k4 = K[0], K[1], K[2], K[3], K[4]
    xt = K[5]
    qm, dqm, qprev, held, dz = S.qm, S.dqm, S.qprev, S.held, S.dz
    delayed = S.flags[1] != 0
    for k in range(nsamples + 1):
        t = t0 + k * period
        # measure
        for i in range(n):
            qm[i] = x[i] + S.noise[k, 0, i]
        if S.flags[0] == 0:
            for i in range(n):
                dqm[i] = x[n + i] + S.noise[k, 1, i]
        else:
            for i in range(n):
                if k == 0:
                    dqm[i] = x[n + i]
                else:
                    dqm[i] += S.alpha[0] * ((qm[i] - qprev[i]) / period - dqm[i])
        for i in range(n):
            qprev[i] = qm[i]
        REFERENCE(t, r, P.q_d, P.dq_d, P.ddq_d)
        controller_step(qm, dqm, x[2 * n:], P.q_d, P.dq_d, P.ddq_d, L, W, period, PD.torque_limit,
                        P.tau, z_next, P.s, P.fhat, dz)
        if delayed:
            for i in range(n):
                v = held[i]
                held[i] = P.tau[i]
                P.tau[i] = v if k > 0 else 0.0
        stribeck_friction(x[n:2 * n], PD.friction[event_row(t, PD.event_times)], P.F)
        _record(k, x, P, R)
        if k == nsamples:
            return 0, k + 1
        for j in range(2 * n, nx):
            x[j] = z_next[j - 2 * n]
        # plant between samples, torque held
        for sub in range(nsub):
            ts = t + sub * dt
            for stage in range(4):
                if stage == 0:
                    c = 0.0
                    for j in range(2 * n):
                        xt[j] = x[j]
                else:
                    c = dt if stage == 3 else 0.5 * dt
                    prev = K[stage]
                    for j in range(2 * n):
                        xt[j] = x[j] + c * prev[j]
                kk = K[stage + 1]
                for i in range(n):
                    kk[i] = xt[n + i]
                if not plant_acceleration(ts + c, xt[:n], xt[n:2 * n], P.tau, PD, P, kk[n:2 * n]):
                    return (3 if all_finite(xt[:2 * n]) else 1), k + 1
            for j in range(2 * n):
                x[j] += dt / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
        code = state_status(x, bound)
        if code != 0:
            return code, k + 1
    return 0, nsamples + 1


class SensorData(NamedTuple):
    noise: np.ndarray  # (samples + 1, 2, n): added to q and to dq
    flags: np.ndarray  # int64 [velocity mode, delay]
    alpha: np.ndarray  # (1,) filter coefficient of the finite-difference velocity
    qm: np.ndarray
    dqm: np.ndarray
    qprev: np.ndarray
    held: np.ndarray
    dz: np.ndarray


def loop_bindings(plant: Plant, controller: Controller, reference: Trajectory) -> tuple:
    """The kernels the closed-loop templates call, as ``instantiate`` bindings."""
    pk = plant.model.kernels
    forward = (("PLANT_FORWARD", rigid_forward),) if pk.forward is None else \
        (("PLANT_FORWARD", model_forward), ("MODEL_FORWARD", pk.forward))
    return (
        ("PLANT_MASS", pk.mass), ("PLANT_CORIOLIS", pk.coriolis), ("PLANT_GRAVITY", pk.gravity),
        ("REFERENCE", reference.kernel), ("REGRESSOR", controller.model.kernels.regressor),
    ) + forward + size_bindings(controller.model)


def loop_function(plant: Plant, controller: Controller, reference: Trajectory):
    """The continuous closed loop with these kernels bound: compiled when both models are, else
    Python."""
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
    control_period: float | None = None,
    delay: bool = False,
    sensor: Sensor | None = None,
) -> SimulationResult:
    """Simulate ``plant`` under ``controller`` tracking ``reference`` from ``t = 0`` to ``t_final``.

    Parameters
    ----------
    plant, controller, reference
        The true arm (with its friction, actuator limits and events), the controller (with its
        own model) and the desired motion; all must have the same number of joints.
    t_final, dt : float
        Simulated time and RK4 step, both > 0; ``t_final / dt`` must be a whole number.
    q0, dq0 : array_like, optional
        Initial plant state (default: on the reference at ``t = 0``, at rest).
    state0 : ControllerState, optional
        Initial estimates (default :meth:`Controller.initial_state`).
    divergence_bound : float
        A run whose state exceeds this in absolute value is stopped and reported as diverged.
    control_period : float, optional
        ``None`` (default): the continuous-time loop of the paper, the law evaluated at every RK4
        stage.  Otherwise a digital controller: sampled every ``control_period`` (a whole number
        of ``dt``, and dividing ``t_final``), torque held between samples (zero-order hold),
        estimates updated by forward Euler (see :func:`~dualadapt.controllers.law.controller_step`);
        the result has one row per sample.
    delay : bool
        Sampled-data only: the torque computed at a sample is applied at the next one.
    sensor : Sensor, optional
        Sampled-data only: measurement noise and velocity estimation.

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
    sampled = control_period is not None
    if not sampled and (delay or sensor is not None):
        raise ValueError("delay and sensor need a sampled-data loop: give control_period")
    if sampled:
        control_period = as_positive("control_period", control_period)
        nsub = int(round(control_period / dt))
        if nsub < 1 or abs(nsub * dt - control_period) > 1e-9 * control_period:
            raise ValueError(f"control_period must be a whole number of dt steps, got {control_period} with dt={dt}")
        nsamples = int(round(nsteps / nsub))
        if nsamples * nsub != nsteps:
            raise ValueError(f"t_final must be a whole number of control periods, got t_final={t_final}, "
                             f"control_period={control_period}")
    q_ref0, _, _ = reference(0.0)
    q0 = q_ref0 if q0 is None else as_vector("q0", q0, n)
    dq0 = np.zeros(n) if dq0 is None else as_vector("dq0", dq0, n)
    state = controller.initial_state() if state0 is None else state0
    p, m = controller.n_params, controller.n_sets
    a_hat0 = as_vector("state0.a_hat", state.a_hat, p)
    if np.any(a_hat0 < controller.law.a_lo) or np.any(a_hat0 > controller.law.a_hi):
        raise ValueError("state0.a_hat lies outside the controller's projection bounds")
    theta0 = np.asarray(state.theta, dtype=np.float64)
    if theta0.shape != (n, m) or not np.all(np.isfinite(theta0)):
        raise ValueError(f"state0.theta must be finite with shape {(n, m)}, got {theta0.shape}")
    x0 = np.ascontiguousarray(np.concatenate([q0, dq0, a_hat0, theta0.ravel()]))

    work = LawWork.allocate(n, p, m)
    pwork = PlantWork.allocate(n)
    pdata = plant.data()
    bindings = loop_bindings(plant, controller, reference)
    compiled = plant.model.compiled and controller.model.compiled and jit_enabled()
    if not sampled:
        rec = Record.allocate(nsteps + 1, n, x0.shape[0])
        loop = instantiate(simulate_loop, bindings, compiled)
        code, rows = loop(x0.copy(), 0.0, dt, nsteps, divergence_bound, pdata, reference.data, controller.law,
                          work, pwork, np.zeros((5, x0.shape[0])), rec)
        step = dt
    else:
        sensor = sensor or Sensor()
        z = np.zeros(x0.shape[0] - 2 * n)
        sdata = SensorData(
            sensor.noise(nsamples + 1, n),
            np.array([int(sensor.velocity == "filtered_difference"), int(bool(delay))], dtype=np.int64),
            np.array([sensor.alpha(control_period)]), np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n), z.copy(),
        )
        rec = Record.allocate(nsamples + 1, n, x0.shape[0])
        loop = instantiate(sampled_loop, bindings, compiled)
        code, rows = loop(x0.copy(), 0.0, dt, nsub, nsamples, divergence_bound, pdata, reference.data,
                          controller.law, work, pwork, np.zeros((6, x0.shape[0])), rec, sdata)
        step = control_period
    try:
        plant.model.raise_kernel_error()
    finally:  # both models' errors are taken (if both raise, the plant's is the __context__)
        controller.model.raise_kernel_error()
    return SimulationResult.from_record(
        rec, rows, Status.from_code(int(code)), dt=step, n=n, p=p, m=m,
        plant=plant, controller=controller, divergence_bound=divergence_bound,
    )
