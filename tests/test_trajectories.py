"""Reference trajectories: consistent derivatives, the paper's sin t, rest-to-rest quintic."""

from __future__ import annotations

import math

import numpy as np
import pytest

import dualadapt as da

TRAJECTORIES = {
    "paper-sin": da.Sinusoid(2),
    "sum-of-sines": da.SumOfSines(
        amplitudes=[[0.3, 0.1, 0.05], [0.2, 0.15, 0.1]], frequencies=[[0.5, 1.3, 2.9], [0.7, 1.9, 3.1]],
        phases=[[0.0, 1.0, 2.0], [0.5, 1.5, 2.5]], offset=[0.2, -0.4],
    ),
    "quintic": da.Quintic(q0=[0.0, 0.5], q1=[1.0, -0.5], t0=1.0, t1=3.0),
}


@pytest.fixture(params=sorted(TRAJECTORIES), ids=str)
def trajectory(request):
    return TRAJECTORIES[request.param]


def test_derivatives_are_consistent(trajectory):
    h = 1e-5
    for t in np.linspace(0.0, 5.0, 41):
        q_m, dq_m, _ = trajectory(t - h)
        q_p, dq_p, _ = trajectory(t + h)
        _, dq, ddq = trajectory(t)
        np.testing.assert_allclose((q_p - q_m) / (2 * h), dq, atol=1e-7)
        # 1e-4: at the ends of a quintic the jerk jumps, so the central difference is off by
        # O(h * jerk) ~ 2e-5 there
        np.testing.assert_allclose((dq_p - dq_m) / (2 * h), ddq, atol=1e-4)


def test_paper_reference_is_sin_t():
    q, dq, ddq = da.Sinusoid(2)(0.7)
    np.testing.assert_allclose(q, [math.sin(0.7)] * 2)
    np.testing.assert_allclose(dq, [math.cos(0.7)] * 2)
    np.testing.assert_allclose(ddq, [-math.sin(0.7)] * 2)


def test_quintic_rests_at_both_ends():
    tr = TRAJECTORIES["quintic"]
    for t, q_expect in ((0.0, [0.0, 0.5]), (1.0, [0.0, 0.5]), (3.0, [1.0, -0.5]), (9.0, [1.0, -0.5])):
        q, dq, ddq = tr(t)
        np.testing.assert_allclose(q, q_expect, atol=1e-15)
        np.testing.assert_allclose(dq, 0.0, atol=1e-15)
        np.testing.assert_allclose(ddq, 0.0, atol=1e-12)
    q, dq, _ = tr(2.0)
    np.testing.assert_allclose(q, [0.5, 0.0], atol=1e-15)  # symmetric: halfway at the midpoint
    np.testing.assert_allclose(dq, [15 / 16, -15 / 16], rtol=1e-14)  # peak speed 1.875 * d / T


def test_sample_is_time_major(trajectory):
    q, dq, ddq = trajectory.sample(np.linspace(0, 1, 11))
    assert q.shape == dq.shape == ddq.shape == (11, 2)
    np.testing.assert_allclose(q[3], trajectory(0.3)[0])


def test_bad_trajectories_are_rejected():
    with pytest.raises(ValueError, match="t1 > t0"):
        da.Quintic(q0=[0, 0], q1=[1, 1], t0=2.0, t1=1.0)
    with pytest.raises(ValueError, match="shape of amplitudes"):
        da.SumOfSines(amplitudes=[[1.0, 2.0]], frequencies=[[1.0]])
