r"""Hand-written loops the benchmark times beside the package: what its speed is measured against.

* :func:`reference_ctc_loop`, the calibration loop: computed torque on the paper's arm, 20 s at
  1 ms, RK4, written the way one writes it by hand for speed (every piece of algebra written
  out, the arm's sines shared between the plant and the controller, nothing generic).  The
  benchmark's targets were set on a machine where such a loop ran in 3.4 ms once compiled and
  took 2.8 s to compile (:data:`TARGET_MACHINE`; ``shared/ECOSYSTEM-NOTES.md`` records the
  figures, not the code), so its time here scales those targets to the machine at hand.  (A
  slower loop would flatter the package, so this one is the lean kind.)
* :func:`reference_dual_loop`, the fused dual law: the paper's dual controller (regressor
  model compensation adapted by Slotine-Li, adaptive fuzzy friction, ``-K_D s``, the ``tanh``
  robust term) and its plant written out as one loop for the two-link arm, doing the work the
  package's loop does: the same one-exponential fuzzy basis
  (:func:`dualadapt.fuzzy.fuzzy_weights_grid`) and ``tanh`` (:func:`dualadapt._linalg.tanh`),
  the plant's sines and the controller's computed apart (they are different arms in general),
  and the same 32 numbers recorded at every step (the state, the reference, the torque, ``s``,
  the friction estimate and the true friction).  The package's loop is generic over models and
  terms; this is how much that costs.

They are baselines for :mod:`dualadapt.bench`, not fast paths: nothing in the package calls them,
and each one's answer is checked against :func:`dualadapt.simulate`'s run of the same controller
(the same closed loop, so the same answer to round-off).  They are compiled without an on-disk
cache, so that every fresh process measures their compilation.

The equations are the module docstring's of :mod:`dualadapt.models.two_link` (Christoffel
form), the plant's friction :math:`F = f_v\dot q + f_c\operatorname{sign}\dot q`, computed
torque :math:`\tau = \hat D(\ddot q_d - K_v\dot e - K_p e) + \hat C\dot q + \hat G`, the
dual law of :mod:`dualadapt.controllers.law`, and :math:`q_d = \sin t` on both joints.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from .._linalg import tanh
from ..fuzzy import fuzzy_weights_grid

__all__ = ["TARGET_MACHINE", "reference_ctc_loop", "reference_arguments", "reference_dual_loop",
           "reference_dual_arguments", "cold_snippet"]

#: The calibration loop's figures on the machine the benchmark's targets were set on (the
#: targets themselves are in the benchmark's ``targets``).
TARGET_MACHINE = {"warm_s": 3.4e-3, "compile_s": 2.8}


@numba.njit(cache=False)
def _arm(c1, s1, c2, s2, dq1, dq2, a, e1, e2):
    """D, C dq and G of the two-link arm with parameters ``a = [alpha, beta, eps, eta]``."""
    alpha, beta, eps, eta = a[0], a[1], a[2], a[3]
    c12 = c1 * c2 - s1 * s2
    s12 = s1 * c2 + c1 * s2
    u = eps * c2 + eta * s2
    h = eps * s2 - eta * c2
    d11, d12, d22 = alpha + 2.0 * u, beta + u, beta
    cdq1 = -h * dq2 * dq1 - h * (dq1 + dq2) * dq2
    cdq2 = h * dq1 * dq1
    g2 = eps * e2 * c12 + eta * e2 * s12
    g1 = g2 + (alpha - beta + e1) * e2 * c1
    return d11, d12, d22, cdq1, cdq2, g1, g2


@numba.njit(cache=False)
def _rhs(t, q1, q2, dq1, dq2, a, a_hat, e1, e2, kp, kv, fv, fc):
    c1, s1, c2, s2 = math.cos(q1), math.sin(q1), math.cos(q2), math.sin(q2)
    st, ct = math.sin(t), math.cos(t)
    # computed torque with the nominal model
    v1 = -st - kv * (dq1 - ct) - kp * (q1 - st)
    v2 = -st - kv * (dq2 - ct) - kp * (q2 - st)
    d11, d12, d22, cdq1, cdq2, g1, g2 = _arm(c1, s1, c2, s2, dq1, dq2, a_hat, e1, e2)
    tau1 = d11 * v1 + d12 * v2 + cdq1 + g1
    tau2 = d12 * v1 + d22 * v2 + cdq2 + g2
    # the plant
    d11, d12, d22, cdq1, cdq2, g1, g2 = _arm(c1, s1, c2, s2, dq1, dq2, a, e1, e2)
    sg1 = 1.0 if dq1 > 0.0 else (-1.0 if dq1 < 0.0 else 0.0)
    sg2 = 1.0 if dq2 > 0.0 else (-1.0 if dq2 < 0.0 else 0.0)
    b1 = tau1 - cdq1 - g1 - fv * dq1 - fc * sg1
    b2 = tau2 - cdq2 - g2 - fv * dq2 - fc * sg2
    inv = 1.0 / (d11 * d22 - d12 * d12)
    return dq1, dq2, (d22 * b1 - d12 * b2) * inv, (d11 * b2 - d12 * b1) * inv


@numba.njit(cache=False)
def reference_ctc_loop(x0, a, a_hat, e1, e2, kp, kv, fv, fc, dt, steps):
    """RK4 of the closed loop from ``x0 = [q1, q2, dq1, dq2]``; returns q at every step."""
    out = np.empty((steps + 1, 2))
    q1, q2, dq1, dq2 = x0[0], x0[1], x0[2], x0[3]
    h = 0.5 * dt
    for k in range(steps + 1):
        out[k, 0] = q1
        out[k, 1] = q2
        if k == steps:
            break
        t = k * dt
        a1, a2, a3, a4 = _rhs(t, q1, q2, dq1, dq2, a, a_hat, e1, e2, kp, kv, fv, fc)
        b1, b2, b3, b4 = _rhs(t + h, q1 + h * a1, q2 + h * a2, dq1 + h * a3, dq2 + h * a4,
                              a, a_hat, e1, e2, kp, kv, fv, fc)
        c1, c2, c3, c4 = _rhs(t + h, q1 + h * b1, q2 + h * b2, dq1 + h * b3, dq2 + h * b4,
                              a, a_hat, e1, e2, kp, kv, fv, fc)
        d1, d2, d3, d4 = _rhs(t + dt, q1 + dt * c1, q2 + dt * c2, dq1 + dt * c3, dq2 + dt * c4,
                              a, a_hat, e1, e2, kp, kv, fv, fc)
        w = dt / 6.0
        q1 += w * (a1 + 2.0 * b1 + 2.0 * c1 + d1)
        q2 += w * (a2 + 2.0 * b2 + 2.0 * c2 + d2)
        dq1 += w * (a3 + 2.0 * b3 + 2.0 * c3 + d3)
        dq2 += w * (a4 + 2.0 * b4 + 2.0 * c4 + d4)
    return out


def _paper_plant(scenario, c) -> bool:
    """Whether the scenario's plant and reference, and ``c``'s model, are the paper's kind: the
    two-link arm in the Christoffel form with one viscous + Coulomb friction on both joints,
    ``q_d = sin t``, no plant events or torque limits, the plant's known constants."""
    from ..friction import Friction
    from ..models.two_link import TwoLinkArm
    from ..trajectories import SumOfSines

    plant, ref, f = scenario.plant, scenario.reference, scenario.plant.friction
    return bool(isinstance(plant.model, TwoLinkArm) and isinstance(c.model, TwoLinkArm)
                and plant.model.coriolis_form == c.model.coriolis_form == "christoffel"
                and not plant.events and plant.actuator is None and scenario.control_period is None
                and isinstance(f, Friction) and np.array_equal(f.static, f.coulomb)
                and np.ptp(f.coulomb) == 0 and np.ptp(f.viscous) == 0
                and isinstance(ref, SumOfSines) and ref.amplitudes.shape == (2, 1)
                and np.all(ref.amplitudes == 1) and np.all(ref.frequencies == 1)
                and np.all(ref.phases == 0) and np.all(ref.offset == 0)
                and np.array_equal(plant.model.constants, c.model.constants))


def reference_arguments(scenario, name: str = "ctc") -> tuple:
    """The loop's arguments for ``scenario``: its plant, its computed-torque controller's model
    and gains, its initial state, dt and horizon.

    Raises ValueError where the scenario is not one this hand-written loop covers (the paper's:
    two-link arm in the Christoffel form, the same viscous + Coulomb friction and scalar gains on
    both joints, plain computed torque, ``q_d = sin t``, no plant events or torque limits)."""
    from ..controllers import ComputedTorque

    c = scenario.controller(name)
    plant, f = scenario.plant, scenario.plant.friction
    plain_ct = len(c.terms) == 1 and isinstance(c.terms[0], ComputedTorque)
    kp, kv = (np.asarray(c.lowered[0].values[k]) for k in ("kp", "kv")) if plain_ct else (np.zeros((2, 2)),) * 2
    ok = (plain_ct and _paper_plant(scenario, c)
          and np.array_equal(kp, kp[0, 0] * np.eye(2)) and np.array_equal(kv, kv[0, 0] * np.eye(2)))
    if not ok:
        raise ValueError("the reference loop covers the paper's scenario only (two-link arm, Christoffel "
                         "form, one viscous + Coulomb friction, plain computed torque with scalar gains, "
                         "q_d = sin t, no plant events or torque limits)")
    x0 = np.concatenate([scenario.q0, scenario.dq0]).astype(float)
    e1, e2 = (float(v) for v in plant.model.constants[:2])
    steps = int(round(scenario.t_final / scenario.dt))
    return (x0, np.asarray(plant.model.params, dtype=float), np.asarray(c.model.params, dtype=float),
            e1, e2, float(kp[0, 0]), float(kv[0, 0]), float(f.viscous[0]), float(f.coulomb[0]),
            scenario.dt, steps)


@numba.njit(cache=False)
def _dual_rhs(x, st, ct, a, e1, e2, lam, kd, gam, rate, w, phi, grid, step, fv, fc, xi, dx, sig):
    """dx/dt of the dual closed loop at the reference ``sin t = st``, ``cos t = ct``; the 14
    recorded signals into ``sig``; False where the plant's D is not positive definite."""
    m = xi.shape[0]
    q1, q2, dq1, dq2 = x[0], x[1], x[2], x[3]
    # the law: e, de, dq_r, ddq_r, s
    e1_, e2_ = q1 - st, q2 - st
    de1, de2 = dq1 - ct, dq2 - ct
    v1, v2 = ct - lam * e1_, ct - lam * e2_
    w1, w2 = -st - lam * de1, -st - lam * de2
    s1_, s2_ = dq1 - v1, dq2 - v2
    # Y(q, dq, dq_r, ddq_r) a^ + y0 (the controller's own sines) and da^ = -Gamma Y^T s
    c1, sn1 = math.cos(q1), math.sin(q1)
    c2, sn2 = math.cos(q2), math.sin(q2)
    c12, s12 = c1 * c2 - sn1 * sn2, sn1 * c2 + c1 * sn2
    k1 = -dq2 * v1 - (dq1 + dq2) * v2
    k2 = dq1 * v1
    y00, y01 = w1 + e2 * c1, w2 - e2 * c1
    y02 = c2 * (2.0 * w1 + w2) + sn2 * k1 + e2 * c12
    y03 = sn2 * (2.0 * w1 + w2) - c2 * k1 + e2 * s12
    y11 = w1 + w2
    y12 = c2 * w1 + sn2 * k2 + e2 * c12
    y13 = sn2 * w1 - c2 * k2 + e2 * s12
    tau1 = e1 * e2 * c1 + y00 * x[4] + y01 * x[5] + y02 * x[6] + y03 * x[7]
    tau2 = y11 * x[5] + y12 * x[6] + y13 * x[7]
    dx[4] = -gam[0] * (y00 * s1_)
    dx[5] = -gam[1] * (y01 * s1_ + y11 * s2_)
    dx[6] = -gam[2] * (y02 * s1_ + y12 * s2_)
    dx[7] = -gam[3] * (y03 * s1_ + y13 * s2_)
    # the fuzzy friction compensation and its weights' law, joint by joint
    fh1 = 0.0
    fh2 = 0.0
    for i in range(2):
        v = dq1 if i == 0 else dq2
        si = s1_ if i == 0 else s2_
        inv = 1.0 / fuzzy_weights_grid(v, grid[0], grid[1], grid[2], grid[3], step, xi)
        acc = 0.0
        for k in range(m):
            acc += x[8 + i * m + k] * xi[k]
        g = -rate[i] * si * inv
        for k in range(m):
            dx[8 + i * m + k] = g * xi[k]
        if i == 0:
            fh1 = acc * inv
        else:
            fh2 = acc * inv
    tau1 += fh1 - kd[0] * s1_ - w[0] * tanh(s1_ / phi[0])
    tau2 += fh2 - kd[1] * s2_ - w[1] * tanh(s2_ / phi[1])
    # the plant (its own sines: another arm in general) and its friction
    alpha, beta, eps, eta = a[0], a[1], a[2], a[3]
    pc1, ps1 = math.cos(q1), math.sin(q1)
    pc2, ps2 = math.cos(q2), math.sin(q2)
    pc12, ps12 = pc1 * pc2 - ps1 * ps2, ps1 * pc2 + pc1 * ps2
    u = eps * pc2 + eta * ps2
    h = eps * ps2 - eta * pc2
    d11, d12, d22 = alpha + 2.0 * u, beta + u, beta
    g2 = eps * e2 * pc12 + eta * e2 * ps12
    g1 = g2 + (alpha - beta + e1) * e2 * pc1
    f1 = fc * (1.0 if dq1 > 0.0 else (-1.0 if dq1 < 0.0 else 0.0)) + fv * dq1
    f2 = fc * (1.0 if dq2 > 0.0 else (-1.0 if dq2 < 0.0 else 0.0)) + fv * dq2
    b1 = tau1 - f1 - (-h * dq2 * dq1 - h * (dq1 + dq2) * dq2) - g1
    b2 = tau2 - f2 - h * dq1 * dq1 - g2
    det = d11 * d22 - d12 * d12
    dx[0], dx[1] = dq1, dq2
    dx[2] = (d22 * b1 - d12 * b2) / det
    dx[3] = (d11 * b2 - d12 * b1) / det
    sig[0], sig[1], sig[2], sig[3], sig[4], sig[5] = st, st, ct, ct, -st, -st
    sig[6], sig[7], sig[8], sig[9], sig[10], sig[11], sig[12], sig[13] = tau1, tau2, s1_, s2_, fh1, fh2, f1, f2
    return d11 > 0.0 and det > 0.0


@numba.njit(cache=False)
def reference_dual_loop(x0, a, e1, e2, lam, kd, gam, rate, w, phi, grid, step, fv, fc, dt, steps, bound):
    """RK4 of the dual closed loop from ``x0 = [q, dq, a^, Theta]``; returns the recorded rows
    ``[x (18), q_d, dq_d, ddq_d, tau, s, friction estimate, friction]`` (32 numbers a step) up
    to where the run stopped."""
    nx = x0.shape[0]
    rec = np.empty((steps + 1, nx + 14))
    x = x0.copy()
    xt, k1, k2, k3, k4 = np.empty(nx), np.empty(nx), np.empty(nx), np.empty(nx), np.empty(nx)
    sig, xi = np.empty(14), np.empty(step.shape[0])
    hdt = 0.5 * dt
    st, ct = 0.0, 1.0  # sin, cos of t = 0
    for k in range(steps + 1):
        ok = _dual_rhs(x, st, ct, a, e1, e2, lam, kd, gam, rate, w, phi, grid, step, fv, fc, xi, k1, sig)
        for j in range(nx):
            rec[k, j] = x[j]
        for j in range(14):
            rec[k, nx + j] = sig[j]
        if k == steps or not ok:
            return rec[:k + 1]
        t = k * dt
        sh, ch = math.sin(t + hdt), math.cos(t + hdt)
        for j in range(nx):
            xt[j] = x[j] + hdt * k1[j]
        ok = _dual_rhs(xt, sh, ch, a, e1, e2, lam, kd, gam, rate, w, phi, grid, step, fv, fc, xi, k2, sig)
        for j in range(nx):
            xt[j] = x[j] + hdt * k2[j]
        ok &= _dual_rhs(xt, sh, ch, a, e1, e2, lam, kd, gam, rate, w, phi, grid, step, fv, fc, xi, k3, sig)
        tn = (k + 1) * dt
        st, ct = math.sin(tn), math.cos(tn)
        for j in range(nx):
            xt[j] = x[j] + dt * k3[j]
        ok &= _dual_rhs(xt, st, ct, a, e1, e2, lam, kd, gam, rate, w, phi, grid, step, fv, fc, xi, k4, sig)
        big = False
        for j in range(nx):
            x[j] += dt / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
            if not abs(x[j]) <= bound:
                big = True
        if big or not ok:
            return rec[:k + 1]
    return rec


def reference_dual_arguments(scenario, name: str = "dual") -> tuple:
    """The dual loop's arguments for ``scenario``: ValueError where it is not one this loop
    covers (the paper's plant and reference as :func:`reference_arguments`, and the paper's dual
    law: diagonal Gamma, Lambda, K_D; no safeguards; one evenly spaced fuzzy basis on both joints)."""
    from ..controllers import FuzzyFriction, ModelCompensation, RobustTanh, SlidingFeedback

    c = scenario.controller(name)
    kinds = [type(t) for t in c.terms]
    ok = kinds == [ModelCompensation, FuzzyFriction, SlidingFeedback, RobustTanh] and _paper_plant(scenario, c)
    if ok:
        mv, fz, fb, rb = (lt.values for lt in c.lowered)
        gamma, lam, kd = mv.get("gamma"), c.law.lam, fb["kd"]
        basis = fz["basis"]
        ok = (gamma is not None and np.array_equal(gamma, np.diag(np.diag(gamma))) and mv["sigma"] == 0
              and mv["dead_zone"] == 0 and np.all(np.isinf(mv["lower"])) and np.all(np.isinf(mv["upper"]))
              and "rate" in fz and fz["sigma"] == 0 and fz["dead_zone"] == 0
              and np.all(basis.grid[:, 0] != 0) and np.array_equal(basis.grid[0], basis.grid[1])
              and np.array_equal(basis.grid_step[0], basis.grid_step[1])
              and np.array_equal(lam, lam[0, 0] * np.eye(2)) and np.array_equal(kd, np.diag(np.diag(kd)))
              and not c.anti_windup)
    if not ok:
        raise ValueError("the fused dual loop covers the paper's dual controller on the paper's scenario only")
    f, plant = scenario.plant.friction, scenario.plant
    x0 = np.concatenate([scenario.q0, scenario.dq0, c.initial_state().vector]).astype(float)
    e1, e2 = (float(v) for v in plant.model.constants[:2])
    g = basis.grid[0]
    return (x0, np.asarray(plant.model.params, dtype=float), e1, e2, float(lam[0, 0]), np.diag(kd).copy(),
            np.diag(gamma).copy(), np.asarray(fz["rate"], dtype=float), np.asarray(rb["w"], dtype=float),
            np.asarray(rb["phi"], dtype=float), np.array([g[1], g[2], g[4], g[5]]), basis.grid_step[0].copy(),
            float(f.viscous[0]), float(f.coulomb[0]), scenario.dt, int(round(scenario.t_final / scenario.dt)),
            float(scenario.divergence_bound))


#: A fresh process: import, compile + first run, then one warm run (compilation = difference).
cold_snippet = """
import time
t0 = time.perf_counter()
from dualadapt import paper_scenario
from dualadapt.bench import reference as r
args = r.reference_arguments(paper_scenario(controllers=("ctc",)))
t1 = time.perf_counter()
r.reference_ctc_loop(*args)
t2 = time.perf_counter()
r.reference_ctc_loop(*args)
t3 = time.perf_counter()
print(t1 - t0, t2 - t0, (t2 - t1) - (t3 - t2))
"""
