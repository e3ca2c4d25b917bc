"""Closed-loop simulation: accuracy, the theory's Lyapunov function, exactness of computed torque,
divergence reporting, the paper's claim, and the result object."""

from __future__ import annotations

import math

import numpy as np
import pytest

import dualadapt as da
from conftest import PythonTwoLink, make_controllers
from dualadapt.metrics import METRIC_NAMES, compute_metrics


@pytest.fixture(scope="module")
def paper_runs():
    return da.paper_scenario().run()


def test_every_controller_runs_on_every_model(model, controller_name):
    """Each built-in controller on each model (printed C and Python kernels included) completes a
    short run of the paper's motion with finite data and a consistent record."""
    plant = da.Plant(model, da.ViscousCoulomb(0.5, 0.2, n=2))
    built = make_controllers(model)
    if controller_name not in built:  # (make_controllers checked that it refuses the model)
        return
    c = built[controller_name]
    res = da.simulate(plant, c, da.Sinusoid(2), t_final=1.0, q0=[0.5, 0.5])
    assert res.ok, res.message
    assert res.t.shape == (1001,) and res.q.shape == (1001, 2)
    for spec in c.state_specs:  # every term's state, by name, time-major in its shape
        held = res.sparse_states if spec.sparse else res.states  # (a large one at every 100th row)
        assert held[spec.name].shape == ((11,) if spec.sparse else (1001,)) + spec.shape
        np.testing.assert_array_equal(held[spec.name][0], spec.initial)
    if res.sparse_states:
        np.testing.assert_array_equal(res.sparse_t, res.t[::100])
    for name, arr in res.columns().items():
        assert np.all(np.isfinite(arr)), name
    np.testing.assert_allclose(res.t[-1], 1.0)
    # the recorded torque is the controller's output at the recorded state
    k = 500
    state = c.state(**{name: res.states[name][k] if name in res.states else res.sparse_states[name][k // 100]
                       for name in c.state_layout.names})
    out = c.output(res.q[k], res.dq[k], state, res.q_d[k], res.dq_d[k], res.ddq_d[k])
    np.testing.assert_allclose(out.tau, res.tau[k], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(out.s, res.s[k], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(res.friction[k], plant.friction(res.dq[k]), rtol=1e-12, atol=1e-12)


def test_python_kernels_give_the_compiled_trajectory():
    """The non-compiled path (what a Pinocchio model takes) runs the same loop to round-off."""
    arm = da.TwoLinkArm.paper()
    slow = PythonTwoLink(arm)
    fr = da.ViscousCoulomb(0.5, 0.2, n=2)
    runs = []
    for m in (arm, slow):
        c = da.dual_adaptive(m.with_params(0.7 * m.params))
        runs.append(da.simulate(da.Plant(m, fr), c, da.Sinusoid(2), t_final=0.5, q0=[0.5, 0.5]))
    np.testing.assert_allclose(runs[0].q, runs[1].q, rtol=0, atol=1e-11)
    np.testing.assert_allclose(runs[0].a_hat, runs[1].a_hat, rtol=0, atol=1e-10)


def test_one_millisecond_is_accurate_to_four_digits():
    """dt = 1 ms (the default) gives the metrics of dt = 0.1 ms to 4 significant digits."""
    coarse = da.paper_scenario(controllers=("dual", "ctc")).run()
    fine = da.paper_scenario(controllers=("dual", "ctc"), dt=1e-4).run()
    for name in coarse:
        mc, mf = compute_metrics(coarse[name]), compute_metrics(fine[name])
        for jc, jf in zip(mc.joints, mf.joints):
            for key in ("rms_error", "rms_error_second_half", "rms_velocity_error", "rms_torque"):
                a, b = getattr(jc, key), getattr(jf, key)
                assert abs(a - b) <= 5e-4 * abs(b), (name, key, a, b)


@pytest.mark.parametrize("name", ["slotine_li", "dual"])
def test_lyapunov_function_never_increases(name):
    """Frictionless arm whose structure the controller knows exactly, wrong initial estimates:
    ``V = 1/2 s^T D s + 1/2 a~^T Gamma^-1 a~ + 1/2 sum_i |Theta_i|^2 / rate_i`` (Slotine-Li; the
    friction term for the dual law, whose ideal Theta is 0 here) has
    ``dV/dt = -s^T K_D s - s^T W tanh(s/phi) <= 0``.  Checked sample by sample (RK4 round-off
    allowance 1e-9 V(0)) and against that rate."""
    arm = da.TwoLinkArm.paper()
    gains = da.DEFAULT_GAINS
    c = da.CONTROLLERS[name](arm.with_params(0.5 * arm.params))
    res = da.simulate(da.Plant(arm), c, da.Sinusoid(2), t_final=5.0, q0=[0.5, 0.5])
    assert res.ok
    a_err = res.a_hat - arm.params
    V = np.array([0.5 * s @ arm.mass_matrix(q) @ s for s, q in zip(res.s, res.q)])
    V += 0.5 * np.sum(a_err * a_err, axis=1) / gains.gamma
    if name == "dual":
        V += 0.5 * np.sum(res.theta ** 2, axis=(1, 2)) / gains.fuzzy_rate
    assert np.max(np.diff(V)) <= 1e-9 * V[0], np.max(np.diff(V))
    assert V[-1] < 0.5 * V[0]
    rate = -gains.kd * np.sum(res.s ** 2, axis=1)
    if name == "dual":
        rate -= gains.w * np.sum(res.s * np.tanh(res.s / gains.phi), axis=1)
    # V(t) - V(0) against the integral of the promised rate (trapezoid, O(dt^2))
    integral = np.concatenate([[0.0], np.cumsum(0.5 * (rate[1:] + rate[:-1]) * np.diff(res.t))])
    np.testing.assert_allclose(V - V[0], integral, rtol=0, atol=1e-4 * V[0])


def test_exact_computed_torque_with_friction_feedforward_tracks_exactly():
    """With the true model and the true friction fed forward, computed torque cancels the plant:
    ``e`` obeys ``de2 + Kv de + Kp e = 0``, so starting on the reference it stays there."""
    arm = da.TwoLinkArm.paper()
    fr = da.ViscousCoulomb(0.5, 0.2, n=2)
    c = da.computed_torque(arm, friction=fr)
    res = da.simulate(da.Plant(arm, fr), c, da.Sinusoid(2), t_final=20.0)
    assert np.abs(res.e[res.t >= 10.0]).max() < 1e-9
    # and from an offset start it follows the second-order error dynamics
    res = da.simulate(da.Plant(arm, fr), c, da.Sinusoid(2), t_final=2.0, q0=[0.5, 0.5])
    kp, kv = da.DEFAULT_GAINS.kp, da.DEFAULT_GAINS.kv
    wn = math.sqrt(kp)
    assert kv == 2 * wn  # the defaults are critically damped
    e0, de0 = 0.5, -1.0  # q(0) - sin 0, dq(0) - cos 0
    t = res.t
    e_expected = (e0 + (de0 + wn * e0) * t) * np.exp(-wn * t)
    np.testing.assert_allclose(res.e[:, 0], e_expected, atol=1e-9)
    np.testing.assert_allclose(res.e[:, 1], e_expected, atol=1e-9)


def test_paper_claim_dual_beats_computed_torque_tenfold(paper_runs):
    """The paper's conclusion (Figs 3-10): the dual adaptive controller tracks with a far smaller
    error than computed torque with the same wrong model and no friction compensation."""
    dual, ctc = compute_metrics(paper_runs["dual"]), compute_metrics(paper_runs["ctc"])
    for jd, jc in zip(dual.joints, ctc.joints):
        assert jd.rms_error_second_half * 10 < jc.rms_error_second_half
        assert jd.max_error_after_5s < 0.02
        assert jd.settling_time is not None and jd.settling_time < 10.0
    assert ctc.joints[0].settling_time is None  # computed torque never gets within 0.01 rad


def test_recorded_friction_estimate_is_the_fuzzy_system(paper_runs):
    """``friction_estimate`` is ``Theta_i^T xi_i(dq_i)`` of the recorded state, for every sample.

    (It is a lumped compensator, not a friction identifier: on the paper's run it also absorbs
    the model error of the unconverged a^, so it is not compared with the true friction here;
    see docs/paper-reproduction.md.)
    """
    res = paper_runs["dual"]
    basis = da.FuzzyBasis.paper()
    for k in range(0, len(res.t), 997):
        np.testing.assert_allclose(res.friction_estimate[k], basis.evaluate(res.theta[k], res.dq[k]),
                                   rtol=1e-12, atol=1e-12)
    assert np.abs(res.friction_estimate).max() > 0.1  # it did learn something


def test_unstable_gains_are_reported_as_diverged_with_a_time():
    """Large negative feedback through a huge adaptation gain blows up: the run stops, keeps the
    finite data up to then, says when, and has no metrics."""
    arm = da.TwoLinkArm.paper()
    gains = da.Gains(gamma=1e6, lam=50.0, kd=1e4)
    c = da.slotine_li(arm.with_params(0.7 * arm.params), gains)
    res = da.simulate(da.Plant(arm), c, da.Sinusoid(2), t_final=5.0, dt=1e-2, q0=[1.5, -1.5])
    assert not res.ok
    assert res.status.diverged
    assert 0.0 < res.diverged_at < 5.0
    assert res.t[-1] <= res.diverged_at
    for name, arr in res.columns().items():
        assert np.all(np.isfinite(arr)), name
    assert "diverged" in res.message and f"{res.diverged_at:.4g}" in res.message
    m = compute_metrics(res)
    assert m.status == res.status.value and m.diverged_at == res.diverged_at
    assert all(getattr(j, k) is None for j in m.joints for k in METRIC_NAMES)
    with pytest.raises(da.DivergedError, match="diverged"):
        res.require_ok()


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(t_final=0.0), "t_final"),
        (dict(t_final=-1.0), "t_final"),
        (dict(dt=0.0), "dt"),
        (dict(t_final=1.0, dt=0.3), "whole number"),
        (dict(t_final=float("nan")), "t_final"),
        (dict(q0=[0.1, 0.2, 0.3]), "q0"),
        (dict(dq0=[0.0, float("inf")]), "dq0"),
        (dict(divergence_bound=-1.0), "divergence_bound"),
    ],
)
def test_bad_simulation_arguments_are_rejected(kwargs, match):
    arm = da.TwoLinkArm.paper()
    with pytest.raises(ValueError, match=match):
        da.simulate(da.Plant(arm), da.slotine_li(arm), da.Sinusoid(2), **kwargs)


def test_mismatched_joint_counts_are_rejected():
    arm = da.TwoLinkArm.paper()
    with pytest.raises(ValueError, match="joint counts"):
        da.simulate(da.Plant(arm), da.slotine_li(arm), da.Sinusoid(3))


def test_result_is_read_only_and_exports_columns(tmp_path, paper_runs):
    res = paper_runs["dual"]
    with pytest.raises(ValueError):
        res.q[0, 0] = 1.0
    df = res.to_pandas()
    assert len(df) == len(res.t)
    np.testing.assert_array_equal(df.index.to_numpy(), res.t)
    assert {"q_1", "q_2", "q_d_1", "e_1", "tau_2", "a_hat_alpha", "theta_1_3", "friction_estimate_2"} <= set(df.columns)
    np.testing.assert_array_equal(df["q_2"].to_numpy(), res.q[:, 1])
    path = res.to_csv(tmp_path / "dual.csv")
    back = np.genfromtxt(path, delimiter=",", names=True)
    np.testing.assert_allclose(back["tau_1"], res.tau[:, 0], rtol=1e-15)
    assert [p.name for p in tmp_path.iterdir()] == ["dual.csv"]


def test_parquet_holds_every_column_exactly_and_refuses_to_overwrite(tmp_path, paper_runs):
    pq = pytest.importorskip("pyarrow.parquet")
    res = paper_runs["dual"]
    path = res.to_parquet(tmp_path / "dual.parquet")
    table = pq.read_table(path)
    cols = res.columns()
    assert table.column_names == list(cols)
    for name, values in cols.items():
        np.testing.assert_array_equal(table.column(name).to_numpy(), values)
    with pytest.raises(FileExistsError):
        res.to_parquet(path)
    res.to_parquet(path, overwrite=True)
    assert [p.name for p in tmp_path.iterdir()] == ["dual.parquet"]


def test_csv_refuses_to_overwrite_unless_asked(tmp_path, paper_runs):
    res = paper_runs["ctc"]
    path = tmp_path / "ctc.csv"
    path.write_text("precious")
    with pytest.raises(FileExistsError):
        res.to_csv(path)
    assert path.read_text() == "precious"
    res.to_csv(path, overwrite=True)
    assert path.read_text().startswith("t,")


def test_a_state_that_blows_up_within_a_step_is_reported_cleanly():
    """Huge friction sends a stage state to inf/NaN inside the first step: the run says
    'not finite', and (run in a subprocess) nothing writes out of bounds on the way."""
    import subprocess
    import sys

    code = (
        "import dualadapt as da\n"
        "from dualadapt.config import load_scenario\n"
        "sc, _ = load_scenario('paper', ['friction.viscous=1e300', 'divergence_bound=1e300', 't_final=1'])\n"
        "for name in ('dual', 'slotine_li', 'fuzzy', 'ctc'):\n"
        "    r = sc.simulate(name)\n"
        "    assert r.status is da.Status.NONFINITE, (name, r.status)\n"
        "print('clean')\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip() == "clean"


def test_projection_needs_a_start_inside_the_box():
    arm = da.TwoLinkArm.paper()
    with pytest.raises(ValueError, match=r"outside the projection bounds in \['alpha'\]"):
        da.dual_adaptive(arm, safeguards=da.Safeguards(bounds=([10, 0, 0, -1], [20, 5, 5, 1])))


@pytest.mark.parametrize("period", [None, 1e-3], ids=["continuous", "sampled"])
def test_a_sparse_state_is_every_hundredth_row_and_the_last_of_the_full_record(period):
    """The least-squares gain (a sparse state) at every 100th row and the last, the same numbers as
    a run that records it at every row; the other states at every row, the same run."""
    arm = da.TwoLinkArm.paper()
    c = da.Controller(arm.with_params(0.7 * arm.params), (da.CompositeAdaptation(gamma=10.0), da.SlidingFeedback(50.0)),
                      lam=5.0, name="ls")
    kw = dict(t_final=1.05, q0=[0.5, 0.5], control_period=period)
    thin = da.simulate(da.Plant(arm), c, da.Sinusoid(2), **kw)
    full = da.simulate(da.Plant(arm), c, da.Sinusoid(2), sparse_every=1, **kw)
    assert set(thin.sparse_states) == {"gain", "regressor_filter"} and "gain" not in thin.states
    assert not full.sparse_states and full.sparse_t is None
    rows = np.r_[np.arange(0, len(full.t), 100), len(full.t) - 1]
    np.testing.assert_array_equal(thin.sparse_t, full.t[rows])
    for name in ("gain", "regressor_filter"):
        np.testing.assert_array_equal(thin.sparse_states[name], full.states[name][rows])
        np.testing.assert_array_equal(getattr(thin, name), thin.sparse_states[name])
    np.testing.assert_array_equal(thin.a_hat, full.a_hat)
    np.testing.assert_array_equal(thin.q, full.q)
