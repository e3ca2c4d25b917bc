"""Metrics against closed forms on synthetic results."""

from __future__ import annotations

import math

import numpy as np
import pytest

import dualadapt as da
from dualadapt.metrics import METRIC_NAMES, SETTLING_TOLERANCE, compute_metrics
from dualadapt.result import SimulationResult, Status


def synthetic(t, e, tau, *, de=None, status=Status.OK, diverged_at=None):
    n = e.shape[1]
    q_d = np.sin(t)[:, None] * np.ones(n)
    zeros = np.zeros_like(e)
    dq_d = np.cos(t)[:, None] * np.ones(n)
    de = np.gradient(e, t, axis=0) if de is None else de
    return SimulationResult(
        t=t, q=q_d + e, dq=dq_d + de, q_d=q_d, dq_d=dq_d, ddq_d=-q_d, tau=tau, s=zeros.copy(),
        friction_estimate=zeros.copy(), friction=zeros.copy(),
        states={"a_hat": np.ones((len(t), 1)), "theta": np.zeros((len(t), n, 1))},
        state_labels={"a_hat": ("a",), "theta": tuple(f"{i + 1}_1" for i in range(n))},
        status=status, dt=float(t[1] - t[0]), t_final=float(t[-1]), controller_name="synthetic",
        param_names=("a",), model_params=np.array([1.0]), a_true=np.array([2.0]), diverged_at=diverged_at,
    )


T, DT = 20.0, 1e-3
TIME = np.linspace(0.0, T, int(T / DT) + 1)


def test_closed_forms():
    e = np.column_stack([0.3 * np.exp(-TIME), np.full_like(TIME, 0.02)])
    tau = np.column_stack([2.0 * np.sin(math.pi * TIME), np.full_like(TIME, -3.0)])
    m = compute_metrics(synthetic(TIME, e, tau))
    j1, j2 = m.joints
    # sqrt(1/T int 0.09 e^{-2t}) = sqrt(0.045 (1 - e^{-40}) / 20)
    assert j1.rms_error == pytest.approx(math.sqrt(0.045 / T), rel=1e-6)
    assert j1.rms_error_second_half == pytest.approx(math.sqrt(0.045 * (math.exp(-20) - math.exp(-40)) / 10), rel=1e-3)
    assert j1.max_error_after_5s == pytest.approx(0.3 * math.exp(-5), rel=1e-12)
    # 0.3 e^{-t} = 0.01 at t = ln 30; the first sample below
    assert j1.settling_time == pytest.approx(math.log(0.3 / SETTLING_TOLERANCE), abs=DT)
    assert j1.rms_velocity_error == pytest.approx(j1.rms_error, rel=1e-3)  # de = -e
    assert j1.rms_torque == pytest.approx(math.sqrt(2.0), rel=1e-6)
    assert j1.peak_torque == pytest.approx(2.0, rel=1e-6)
    # 10 periods of 2 sin(pi t), each with total variation 8, over 20 s
    assert j1.torque_variation_per_s == pytest.approx(80.0 / T, rel=1e-5)
    assert j2.rms_error == pytest.approx(0.02) and j2.rms_error_second_half == pytest.approx(0.02)
    assert j2.settling_time is None  # above the tolerance to the end
    assert j2.rms_torque == pytest.approx(3.0) and j2.torque_variation_per_s == 0.0
    assert m.final_params == {"a": 1.0} and m.true_params == {"a": 2.0}


def test_settling_is_for_good():
    """An error that dips below the tolerance and comes back has not settled at the dip."""
    e = np.where((TIME > 2.0) & (TIME < 3.0), 0.0, 0.5)
    e = np.where(TIME >= 8.0, 0.001, e)[:, None]
    m = compute_metrics(synthetic(TIME, e, np.zeros_like(e)))
    assert m.joints[0].settling_time == pytest.approx(8.0, abs=DT)


def test_zero_error_from_the_start_settles_at_zero():
    e = np.zeros((len(TIME), 1))
    assert compute_metrics(synthetic(TIME, e, e.copy())).joints[0].settling_time == 0.0


def test_short_run_has_no_after_5s_metric():
    t = TIME[TIME <= 2.0]
    e = np.full((len(t), 1), 0.1)
    j = compute_metrics(synthetic(t, e, e.copy())).joints[0]
    assert j.max_error_after_5s is None and j.rms_error == pytest.approx(0.1)


def test_diverged_run_has_no_metrics():
    e = np.full((len(TIME), 2), 0.1)
    m = compute_metrics(synthetic(TIME, e, e.copy(), status=Status.NONFINITE, diverged_at=3.2))
    assert m.status == Status.NONFINITE.value and m.diverged_at == 3.2
    assert all(getattr(j, k) is None for j in m.joints for k in METRIC_NAMES)
    assert m.final_params is None
    assert "diverged" in m.table() and "3.2" in m.table()


def test_to_dict_and_table_name_every_metric():
    res = da.paper_scenario(controllers=("dual",), t_final=6.0).simulate("dual")
    m = compute_metrics(res)
    d = m.to_dict()
    assert d["controller"] == "dual" and d["status"] == "ok"
    assert [set(j) for j in d["joints"]] == [set(METRIC_NAMES)] * 2
    table = m.table()
    for k in METRIC_NAMES:
        assert k in table
