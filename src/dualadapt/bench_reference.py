r"""The calibration loop of the benchmark: issue 2's reference measurement, reconstructed and rerun here.

Issue 2 set its speed targets (the dual controller's 20 s run in 20 ms once warm, a cold first
call under 3 s) on a machine where a numba-compiled loop of computed torque on the paper's arm,
20 s at 1 ms, RK4, ran in 3.4 ms once compiled and took 2.8 s to compile
(``shared/ECOSYSTEM-NOTES.md``, which records the figures, not the code).  This module is a
*reconstruction* of that loop, written the way one writes it by hand for speed: every piece of
algebra written out, the arm's sines shared between the plant and the controller, nothing
generic.  Timing it in the same run as the package says roughly what those figures mean on the
machine at hand: a target scaled by the ratio of the two loops' times.  (The original's exact
code is not known; a slower reconstruction would flatter the package, so this one is the lean
kind.)

It is a throw-away baseline for :mod:`dualadapt.bench`, not a fast path: nothing in the package
calls it, and its tracking error is checked against :func:`dualadapt.simulate`'s computed-torque
run (the same closed loop, so the same answer).  It is compiled without an on-disk cache, so
that every fresh process measures its compilation.

The equations are the module docstring's of :mod:`dualadapt.models.two_link` (Christoffel
form), the plant's friction :math:`F = f_v\dot q + f_c\operatorname{sign}\dot q`, and
:math:`\tau = \hat D(\ddot q_d - K_v\dot e - K_p e) + \hat C\dot q + \hat G` with
:math:`q_d = \sin t` on both joints.
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = ["ISSUE_MACHINE", "reference_ctc_loop", "reference_arguments", "cold_snippet"]

#: Issue 2's measurements of this loop on the machine its targets were set on (the targets
#: themselves are in the benchmark's ``targets``).
ISSUE_MACHINE = {"warm_s": 3.4e-3, "compile_s": 2.8}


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


def reference_arguments(scenario, name: str = "ctc") -> tuple:
    """The loop's arguments for ``scenario``: its plant, its computed-torque controller's model
    and gains, its initial state, dt and horizon.

    Raises ValueError where the scenario is not one this hand-written loop covers (the paper's:
    two-link arm in the Christoffel form, the same viscous + Coulomb friction and scalar gains on
    both joints, plain computed torque, ``q_d = sin t``, no plant events or torque limits)."""
    from .controllers import ComputedTorque
    from .friction import Friction
    from .models.two_link import TwoLinkArm
    from .trajectories import SumOfSines

    c = scenario.controller(name)
    plant, ref, f = scenario.plant, scenario.reference, scenario.plant.friction
    plain_ct = len(c.terms) == 1 and isinstance(c.terms[0], ComputedTorque)
    kp, kv = (np.asarray(c.lowered[0].values[k]) for k in ("kp", "kv")) if plain_ct else (np.zeros((2, 2)),) * 2
    ok = (plain_ct and isinstance(plant.model, TwoLinkArm) and isinstance(c.model, TwoLinkArm)
          and plant.model.coriolis_form == c.model.coriolis_form == "christoffel"
          and not plant.events and plant.actuator is None
          and isinstance(f, Friction) and np.array_equal(f.static, f.coulomb)
          and np.ptp(f.coulomb) == 0 and np.ptp(f.viscous) == 0
          and np.array_equal(kp, kp[0, 0] * np.eye(2)) and np.array_equal(kv, kv[0, 0] * np.eye(2))
          and isinstance(ref, SumOfSines) and ref.amplitudes.shape == (2, 1)
          and np.all(ref.amplitudes == 1) and np.all(ref.frequencies == 1)
          and np.all(ref.phases == 0) and np.all(ref.offset == 0)
          and np.array_equal(plant.model.constants, c.model.constants))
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


#: A fresh process: import, compile + first run, then one warm run (compilation = difference).
cold_snippet = """
import time
t0 = time.perf_counter()
from dualadapt import bench_reference as r, paper_scenario
args = r.reference_arguments(paper_scenario(controllers=("ctc",)))
t1 = time.perf_counter()
r.reference_ctc_loop(*args)
t2 = time.perf_counter()
r.reference_ctc_loop(*args)
t3 = time.perf_counter()
print(t1 - t0, t2 - t0, (t2 - t1) - (t3 - t2))
"""
