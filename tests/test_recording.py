"""Recording every k-th step of a long run: the rows kept are the full record's, and the metrics,
accumulated in the loop over every step, are the full record's to the bit."""

from __future__ import annotations

import dataclasses
import json
import re

import numpy as np
import pytest
from click.testing import CliRunner

import dualadapt as da
from dualadapt.cli import main
from dualadapt.config import ScenarioError, load_scenario
from dualadapt.metrics import METRIC_NAMES

CASES = [("paper", name, []) for name in ("dual", "slotine_li", "fuzzy", "ctc")] + [
    ("paper-realistic", "dual", []),  # sampled at 1 ms, sensor noise, filtered velocity, torque limits
    ("paper", "dual", ["control.period=0.002", "control.delay=true"]),
]


@pytest.mark.parametrize("scenario, name, sets", CASES, ids=[f"{s}-{n}-{len(x)}" for s, n, x in CASES])
def test_every_kth_row_and_the_metrics_of_every_step(scenario, name, sets):
    sc, _ = load_scenario(scenario, ["t_final=6", *sets])
    full = sc.simulate(name)
    kept = sc.simulate(name, record_every=10)
    assert kept.ok and kept.record_every == 10 and kept.dt == pytest.approx(10 * full.dt)
    np.testing.assert_array_equal(kept.t, full.t[::10])
    for field in ("q", "dq", "q_d", "tau", "friction_estimate", "friction"):
        np.testing.assert_array_equal(getattr(kept, field), getattr(full, field)[::10], err_msg=field)
    for state in full.states:
        np.testing.assert_array_equal(kept.states[state], full.states[state][::10])
    a, b = da.compute_metrics(full), da.compute_metrics(kept)
    assert a.joints == b.joints  # every metric, every joint, bit for bit
    assert a.final_params == b.final_params
    # and not merely the kept rows' own metrics: those differ
    rows_only = da.compute_metrics(dataclasses.replace(kept, step_metrics=None))
    assert rows_only.joints[0].torque_variation_per_s != a.joints[0].torque_variation_per_s


def test_a_diverging_run_says_when_whatever_it_records():
    sc, _ = load_scenario("paper", ["t_final=2", "controllers.dual.gains.kd=1e7"])
    full = sc.simulate("dual")
    kept = sc.simulate("dual", record_every=50)
    assert not full.ok and not kept.ok
    assert kept.diverged_at == full.diverged_at and kept.status == full.status
    assert np.all(np.isfinite(kept.q)) and kept.t[-1] <= full.t[-1]
    m = da.compute_metrics(kept)
    assert m.status == full.status.value and all(getattr(j, k) is None for j in m.joints for k in METRIC_NAMES)


@pytest.mark.parametrize("sets, says", [
    (["record_every=7"], "record_every = 7 must divide the run's 20000 steps"),
    (["control.period=0.002", "record_every=3"], "record_every = 3 must divide the run's 10000 control samples"),
    (["record_every=0"], "record_every: Input should be greater than or equal to 1 (got 0)"),
    (["record_every=2.5"], "record_every: Input should be a valid integer (got 2.5)"),
])
def test_a_recording_that_does_not_fit_the_run_is_refused(sets, says):
    with pytest.raises(ScenarioError, match=re.escape(says)):
        load_scenario("paper", sets)


def test_simulate_checks_record_every():
    sc, _ = load_scenario("paper", ["t_final=1"])
    for bad in (0, True, 2.0, -3):
        with pytest.raises(ValueError, match="record_every must be a whole number >= 1"):
            sc.simulate("ctc", record_every=bad)
    with pytest.raises(ValueError, match="record_every=3 must divide the run's 1000 steps"):
        sc.simulate("ctc", record_every=3)


def test_the_mujoco_plant_records_every_kth_sample_with_the_full_metrics():
    pytest.importorskip("mujoco")
    sc, _ = load_scenario("paper-mujoco", ["t_final=6"])
    for name in ("dual", "ctc"):
        full = sc.simulate(name)
        kept = sc.simulate(name, record_every=20)
        np.testing.assert_array_equal(kept.t, full.t[::20])
        np.testing.assert_array_equal(kept.q, full.q[::20])
        np.testing.assert_array_equal(kept.tau, full.tau[::20])
        assert da.compute_metrics(kept).joints == da.compute_metrics(full).joints


def test_a_run_too_long_to_hold_is_offered_a_recording_that_fits(tmp_path):
    r = CliRunner().invoke(main, ["run", "paper", "--set", "t_final=20000", "--out", str(tmp_path / "run")])
    assert r.exit_code == 2 and "GB in memory" in r.output
    m = re.search(r"--set record_every=(\d+): the metrics still use every step", r.output)
    assert m, r.output
    k = int(m.group(1))
    assert 20_000_000 % k == 0
    from dualadapt.report.output import run_memory_estimate

    sc, _ = load_scenario("paper", ["t_final=20000", f"record_every={k}"])
    assert run_memory_estimate(sc, [c.name for c in sc.controllers]) <= 8e9
    assert r.output.count("record_every") == 1


def test_the_command_line_records_every_kth_step_with_the_full_metrics(tmp_path):
    runner = CliRunner()
    base = ["run", "paper", "--controllers", "dual", "--set", "t_final=4", "--no-figures", "-q", "--series", "csv"]
    assert runner.invoke(main, [*base, "--out", str(tmp_path / "full")]).exit_code == 0
    assert runner.invoke(main, [*base, "--set", "record_every=20", "--out", str(tmp_path / "sparse")]).exit_code == 0
    full, sparse = ((tmp_path / d / "metrics.json").read_text() for d in ("full", "sparse"))
    a, b = json.loads(full)["controllers"], json.loads(sparse)["controllers"]
    assert a == b
    rows = (tmp_path / "sparse" / "timeseries" / "dual.csv").read_text().count("\n")
    assert rows == 1 + 4000 // 20 + 1
    assert "recorded: one in 20 steps (a row every 0.02 s)" in (tmp_path / "sparse" / "scenario.txt").read_text()
