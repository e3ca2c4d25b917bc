"""Sweeps say which value gave which result: a row per grid point and controller, sorted, the
best marked; a controller no swept key changes is run once; each metric plotted against the swept
value (a heat map for two keys)."""

from __future__ import annotations

import json
import re

import pytest
from click.testing import CliRunner

from dualadapt.cli import main
from dualadapt.config import load_scenario
from dualadapt.metrics import compute_metrics
from dualadapt.studies import montecarlo as mc
from dualadapt.studies.sweeps import format_sweep, short_keys, sweep_rows
from dualadapt.studies.table import count_rows

SHORT = ["t_final=2"]
KD = "controllers.dual.gains.kd"


def doc_of(*names):
    _, doc = load_scenario("paper", SHORT)
    doc["controllers"] = [c for c in doc["controllers"] if c["name"] in names]
    return doc


def test_a_controller_no_swept_key_changes_is_run_once_and_stands_for_every_point(tmp_path):
    s = mc.make_spec(doc_of("dual", "ctc"), vary=[f"{KD}=20,50,100"])
    assert [s.runs_at(i) for i in range(3)] == [["dual", "ctc"], ["dual"], ["dual"]]
    rows = mc.run_study(s, tmp_path / "sw", workers=1)
    assert count_rows(tmp_path / "sw") == 4  # three dual runs, one ctc run
    assert [(r["sample"], r["controller"], r[KD]) for r in rows] == [
        ("0", "dual", "20"), ("0", "ctc", "20"), ("1", "dual", "50"), ("1", "ctc", "50"),
        ("2", "dual", "100"), ("2", "ctc", "100")]
    ctc = [r for r in rows if r["controller"] == "ctc"]
    sc, _ = load_scenario("paper", SHORT)
    direct = compute_metrics(sc.simulate("ctc"))
    for r in ctc:
        assert float(r["rms_error_second_half_1"]) == direct.joints[0].rms_error_second_half
    duals = {r[KD]: float(r["rms_error_second_half_1"]) for r in rows if r["controller"] == "dual"}
    assert len(set(duals.values())) == 3  # each kd its own run


def test_two_keys_each_changing_one_controller_run_each_controller_per_own_value():
    s = mc.make_spec(doc_of("dual", "ctc"), vary=[f"{KD}=20,80", "controllers.ctc.gains.kp=10,25,100"])
    runs = [s.runs_at(i) for i in range(6)]
    # the grid is (kd, kp) with kp fastest: dual runs at kd's first point, ctc at kp's
    assert runs == [["dual", "ctc"], ["ctc"], ["ctc"], ["dual"], [], []]
    assert [s.source(i, "ctc") for i in range(6)] == [0, 1, 2, 0, 1, 2]


def test_a_swept_key_outside_the_controllers_changes_every_controller():
    s = mc.make_spec(doc_of("dual", "ctc"), vary=["robot.physical.me=2,4"])
    assert [s.runs_at(i) for i in range(2)] == [["dual", "ctc"], ["dual", "ctc"]]


def test_rows_by_grid_point_are_sorted_with_the_best_marked(tmp_path):
    s = mc.make_spec(doc_of("dual", "ctc"), vary=[f"{KD}=5,20,80", "controllers.dual.gains.gamma=0.5,2"])
    table = mc.run_study(s, tmp_path / "sw", workers=2)
    sweeps = {cs.controller: cs for cs in sweep_rows(table, s, 2)}
    dual, ctc = sweeps["dual"], sweeps["ctc"]
    assert dual.keys == (KD, "controllers.dual.gains.gamma") and ctc.keys == ()
    assert len(dual.rows) == 6 and len(ctc.rows) == 1
    scores = [r.score for r in dual.rows]
    assert scores == sorted(scores)
    by_values = {(r[KD], r["controllers.dual.gains.gamma"]): r for r in table if r["controller"] == "dual"}
    for row in dual.rows:
        source = by_values[(json.dumps(row.values[KD]), json.dumps(row.values["controllers.dual.gains.gamma"]))]
        assert row.rms_second_half == (float(source["rms_error_second_half_1"]),
                                       float(source["rms_error_second_half_2"]))
        assert row.score == pytest.approx(sum(row.rms_second_half) / 2, rel=1e-15)
    assert dual.best is dual.rows[0] and dual.best.values[KD] == 80  # more feedback, less error
    text = format_sweep(list(sweeps.values()), 2)
    marked = [line for line in text.splitlines() if line.startswith(" * ")]
    assert len(marked) == 1 and re.match(r" \* +80 +", marked[0])
    assert "ctc: no swept key changes it; run once" in text


def test_a_diverged_grid_point_sorts_last_with_its_status(tmp_path):
    s = mc.make_spec(doc_of("ctc"), vary=["controllers.ctc.gains.kp=25,1e9"])
    table = mc.run_study(s, tmp_path / "sw", workers=1)
    (ctc,) = sweep_rows(table, s, 2)
    assert ctc.rows[0].values["controllers.ctc.gains.kp"] == 25 and ctc.rows[0].ok
    last = ctc.rows[-1]
    assert not last.ok and last.score == float("inf") and last.status.startswith("diverged")
    assert "at t = 0.001 s" in last.status


def test_short_keys_name_each_key_by_its_last_part_where_that_is_enough():
    assert short_keys([KD, "controllers.ctc.gains.kp"]) == {KD: "kd", "controllers.ctc.gains.kp": "kp"}
    both = short_keys([KD, "controllers.ctc.gains.kd"])
    assert both == {KD: KD, "controllers.ctc.gains.kd": "controllers.ctc.gains.kd"}


def test_sweep_command_prints_the_rows_and_plots_against_the_value(tmp_path):
    pytest.importorskip("matplotlib")
    one, two = tmp_path / "one", tmp_path / "two"
    r = CliRunner().invoke(main, ["sweep", "paper", "--vary", f"{KD}=20,80", "--controllers", "dual,ctc",
                                  "--set", "t_final=2", "--out", str(one), "--workers", "1"])
    assert r.exit_code == 0, r.output
    assert "dual: 2 runs over controllers.dual.gains.kd" in r.output and "ctc: no swept key changes it" in r.output
    assert "2 grid points x 2 controllers (3 simulations)" in r.output
    figs = {p.stem for p in (one / "figures").glob("*.png")}
    assert figs == {"sweep-rms_error_second_half", "sweep-max_error_after_5s", "sweep-peak_torque"}
    page = (one / "report.html").read_text()
    assert "Results by grid point" in page and page.count("<tr class='best'>") == 1
    r = CliRunner().invoke(main, ["sweep", "paper", "--vary", f"{KD}=20,80", "--vary",
                                  "controllers.dual.gains.gamma=0.5,2", "--controllers", "dual", "--set", "t_final=2",
                                  "--out", str(two), "--workers", "1"])
    assert r.exit_code == 0, r.output
    assert {p.stem for p in (two / "figures").glob("*.png")} == {"heatmap-dual"}
