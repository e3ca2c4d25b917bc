"""The command line, end to end (short simulated times where the numbers do not matter)."""

from __future__ import annotations

import csv
import json
import re
import subprocess
import sys

import numpy as np
import pytest
from click.testing import CliRunner

import dualadapt as da
from dualadapt.cli import main
from dualadapt.metrics import METRIC_NAMES


def read_series(path) -> dict:
    """A run's Parquet time series, column by column."""
    pq = pytest.importorskip("pyarrow.parquet")
    table = pq.read_table(path)
    return {name: table.column(name).to_numpy() for name in table.column_names}

def doc_value(out, name, joint, key):
    return json.loads((out / "metrics.json").read_text())["controllers"][name]["joints"][joint][key]


def invoke(*args):
    return CliRunner().invoke(main, list(args), catch_exceptions=False)


@pytest.mark.parametrize("command", [[], ["run"], ["scenarios"], ["bench"], ["show"], ["validate"], ["excite"],
                                     ["study"], ["study", "drift"]])
def test_help_of_every_command(command):
    r = invoke(*command, "--help")
    assert r.exit_code == 0 and "Usage:" in r.output


def test_scenarios_lists_paper():
    r = invoke("scenarios")
    assert r.exit_code == 0 and r.output.startswith("paper ")


def test_run_paper_writes_every_file_and_the_library_metrics(tmp_path):
    out = tmp_path / "paper"
    r = invoke("run", "paper", "--out", str(out), "--set", "t_final=6", "--quiet")
    assert r.exit_code == 0, r.output
    assert r.output == ""
    names = ["dual", "slotine_li", "fuzzy", "ctc"]
    assert sorted(p.name for p in out.iterdir()) == [
        "figures", "metrics.csv", "metrics.json", "report.html", "scenario.toml", "scenario.txt", "timeseries"]
    figs = {p.name for p in (out / "figures").iterdir()}
    stems = ["memberships", "errors", "estimates-dual", "estimates-slotine_li", "friction-dual", "friction-fuzzy"]
    stems += [f"{n}-{k}" for n in names for k in ("position", "position-error", "velocity", "velocity-error", "torque")]
    assert figs == {f"{s}.{ext}" for s in stems for ext in ("png", "svg")}
    page = (out / "report.html").read_text()
    assert page.count("<img ") == len(stems) and page.count("src='data:image/png;base64,") == len(stems)
    text = re.sub(r"data:image/png;base64,[A-Za-z0-9+/=]*", "", page)  # (base64 can spell anything)
    assert "http" not in text.replace("http-equiv", "") and "<script" not in text and "<link" not in text
    assert "Gamma = 2 I" in page and f"{doc_value(out, 'dual', 0, 'rms_error'):.4g}" in page
    assert sorted(p.name for p in (out / "timeseries").iterdir()) == sorted(f"{n}.parquet" for n in names)
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["scenario"] == "paper" and list(doc["controllers"]) == names
    lib = da.paper_scenario(t_final=6.0).run()
    for name in names:
        entry = doc["controllers"][name]
        assert entry["status"] == "ok" and len(entry["joints"]) == 2
        expected = da.compute_metrics(lib[name])
        for j, jm in zip(entry["joints"], expected.joints):
            assert set(j) == set(METRIC_NAMES)
            for k in METRIC_NAMES:
                assert j[k] == getattr(jm, k), (name, k)
    rows = list(csv.DictReader(open(out / "metrics.csv")))
    assert len(rows) == 8 and float(rows[0]["rms_error"]) == doc["controllers"]["dual"]["joints"][0]["rms_error"]
    ts = read_series(out / "timeseries" / "dual.parquet")
    np.testing.assert_array_equal(ts["q_1"], lib["dual"].q[:, 0])
    assert "Gamma = 2 I" in (out / "scenario.txt").read_text()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary left


def test_run_prints_the_table_the_path_and_the_size(tmp_path):
    out = tmp_path / "o"
    r = invoke("run", "paper", "--out", str(out), "--set", "t_final=1", "--controllers", "dual,ctc", "--no-figures",
               "--series", "csv")
    assert r.exit_code == 0
    assert "RMS e 2nd half" in r.output
    size = sum(p.stat().st_size for p in out.rglob("*") if p.is_file())
    assert f"wrote {out}, {size / 1e6:.1f} MB" in r.output, r.output
    assert sorted(p.name for p in (out / "timeseries").iterdir()) == ["ctc.csv", "dual.csv"]


def test_series_as_parquet_hold_the_csvs_numbers_in_less_room(tmp_path):
    for fmt in ("csv", "parquet"):
        r = invoke("run", "paper", "--out", str(tmp_path / fmt), "--set", "t_final=2", "--controllers", "dual",
                   "--no-figures", "--series", fmt, "-q")
        assert r.exit_code == 0, r.output
    text = np.genfromtxt(tmp_path / "csv" / "timeseries" / "dual.csv", delimiter=",", names=True)
    table = read_series(tmp_path / "parquet" / "timeseries" / "dual.parquet")
    assert list(table) == list(text.dtype.names)
    for name in table:
        np.testing.assert_array_equal(table[name], text[name])
    csv_size = (tmp_path / "csv" / "timeseries" / "dual.csv").stat().st_size
    assert (tmp_path / "parquet" / "timeseries" / "dual.parquet").stat().st_size < csv_size / 2


def test_series_parquet_without_pyarrow_is_refused(tmp_path, monkeypatch):
    from dualadapt.report import output

    monkeypatch.setattr(output, "default_series_format", lambda: "csv")
    r = invoke("run", "paper", "--out", str(tmp_path / "o"), "--set", "t_final=1", "--series", "parquet")
    assert r.exit_code == 2 and "--series parquet needs pyarrow" in r.output
    assert not (tmp_path / "o").exists()


def test_existing_folder_is_not_overwritten(tmp_path):
    out = tmp_path / "keep"
    out.mkdir()
    (out / "mine.txt").write_text("precious")
    r = invoke("run", "paper", "--out", str(out), "--set", "t_final=1")
    assert r.exit_code == 2 and "exists" in r.output
    assert [p.name for p in out.iterdir()] == ["mine.txt"]
    r = invoke("run", "paper", "--out", str(out), "--set", "t_final=1", "--overwrite", "-q", "--no-figures")
    assert r.exit_code == 0 and (out / "metrics.json").exists() and not (out / "mine.txt").exists()


@pytest.mark.parametrize(
    "args, match",
    [
        (["run", "nosuch"], "neither a built-in scenario"),
        (["run", "paper", "--controllers", "dual,pid"], "--controllers"),
        (["run", "paper", "--set", "t_final=-2"], "t_final: Input should be greater than 0 (got -2)"),
        (["run", "paper", "--set", "dt=0.0003"], "whole number"),
        (["run", "paper", "--set", "controllers.dual.gains.kd=-5"], "controllers[0] (dual): kd (feedback gain K_D)"),
        (["run", "paper", "--set", "controllers.dual.gains.kd=[1, 2, 3]"],
         "kd (feedback gain K_D) as a vector must have length 2"),
        (["run", "paper", "--set", "controllers.ctc.gains.gamma=3"], "['gamma'] not used by kind 'ctc'"),
        (["run", "paper", "--set", "robot.physical.Ie=-5"],
         "robot.physical: TwoLinkArm.from_physical: Ie must be >= 0 (an inertia or a distance), got -5"),
        (["run", "paper", "--set", "robot.params.beta=1"], "robot.params.alpha: missing (required)"),
        (["run", "paper", "--set", "robot.mass=3"],
         "robot.mass: not a key of robot model 'two_link' (its keys: coriolis_form, params"),
        (["run", "paper", "--set", "t_final=fast"], "t_final: Input should be a valid number (got 'fast')"),
        (["run", "paper", "--set", "initial.q=[0.1]"], "initial.q: needs one value or 2"),
        (["run", "paper", "--set", "controllers.pid.gains.kd=1"], "no controller 'pid'"),
        (["run", "paper", "--set", "friction.static=0.3"],
         "friction.static: not a key of friction model 'viscous_coulomb' (its keys: viscous, coulomb)"),
        (["run", "paper", "--set", "reference.kind=spline"],
         "reference.kind: unknown reference 'spline'; registered: sinusoid, sum_of_sines, quintic"),
        (["run", "paper", "--set", "kd"], "expected KEY=VALUE"),
        (["show", "paper", "--set", "robot.coriolis_form=skew"],
         "robot.coriolis_form: Input should be 'christoffel' or 'printed'"),
        (["validate", "missing.toml"], "neither a built-in scenario"),
        (["bench", "--repeat", "0"], "repeat"),
    ],
)
def test_bad_input_exits_2_naming_it(tmp_path, args, match):
    r = invoke(*args, *(["--out", str(tmp_path / "x")] if args[0] == "run" else []))
    assert r.exit_code == 2, r.output
    assert match in r.output
    assert not (tmp_path / "x").exists()


def test_show_output_reruns_to_identical_metrics(tmp_path):
    r = invoke("show", "paper", "--set", "t_final=3", "--set", "controllers.dual.gains.gamma=1.5")
    assert r.exit_code == 0
    path = tmp_path / "s.toml"
    path.write_text(r.output)
    assert invoke("validate", str(path)).exit_code == 0
    # show of the file is the file: the resolved document is a fixed point
    assert invoke("show", str(path)).output == r.output
    a, b = tmp_path / "a", tmp_path / "b"
    assert invoke("run", "paper", "--set", "t_final=3", "--set", "controllers.dual.gains.gamma=1.5",
                  "--out", str(a), "-q", "--no-figures").exit_code == 0
    assert invoke("run", str(path), "--out", str(b), "-q", "--no-figures").exit_code == 0
    ma, mb = (json.loads((d / "metrics.json").read_text())["controllers"] for d in (a, b))
    assert ma == mb
    assert ma["dual"]["joints"][0]["rms_error"] != json.loads(  # the --set really changed something
        (a / "metrics.json").read_text())["controllers"]["slotine_li"]["joints"][0]["rms_error"]
    # and the scenario.toml written with the run re-runs to the same numbers too
    c = tmp_path / "c"
    assert invoke("run", str(a / "scenario.toml"), "--out", str(c), "-q", "--no-figures").exit_code == 0
    assert json.loads((c / "metrics.json").read_text())["controllers"] == ma


def test_paper_document_is_the_library_scenario():
    from dualadapt.config import load_scenario

    sc, _ = load_scenario("paper", ["t_final=2"])
    lib = da.paper_scenario(t_final=2.0)
    for name in ("dual", "ctc"):
        assert da.compute_metrics(sc.simulate(name)).joints == da.compute_metrics(lib.simulate(name)).joints


def test_diverged_run_exits_1_and_says_which_and_when(tmp_path):
    out = tmp_path / "div"
    r = invoke("run", "paper", "--controllers", "slotine_li,ctc", "--no-figures", "--out", str(out),
               "--set", "dt=0.01", "--set", "t_final=5", "--set", "controllers.slotine_li.gains.gamma=1e6",
               "--set", "controllers.slotine_li.gains.lam=50", "--set", "controllers.slotine_li.gains.kd=1e4",
               "--set", "initial.q=[1.5, -1.5]")
    assert r.exit_code == 1
    assert "error: slotine_li: diverged" in r.output and "at t = " in r.output
    doc = json.loads((out / "metrics.json").read_text())["controllers"]
    assert doc["slotine_li"]["status"].startswith("diverged") and doc["slotine_li"]["diverged_at"] > 0
    assert all(v is None for j in doc["slotine_li"]["joints"] for v in j.values())
    assert doc["ctc"]["status"] == "ok"


def test_interrupted_write_leaves_nothing(tmp_path, monkeypatch):
    """A failure while writing removes the partial folder and publishes nothing."""
    from dualadapt.report import output

    sc = da.paper_scenario(t_final=0.5, controllers=("dual",))
    results = sc.run()

    def boom(tmp, *_):
        assert (tmp / "metrics.json").exists()
        raise KeyboardInterrupt

    monkeypatch.setattr(output, "_figure_writer", lambda wanted: (boom, ""))
    with pytest.raises(KeyboardInterrupt):
        output.write_run(tmp_path / "run", sc, results)
    assert list(tmp_path.iterdir()) == []


def test_realistic_scenario_runs_from_the_cli(tmp_path):
    out = tmp_path / "real"
    r = invoke("run", "paper-realistic", "--set", "t_final=2", "--out", str(out), "-q", "--no-figures")
    assert r.exit_code == 0, r.output
    doc = json.loads((out / "metrics.json").read_text())["controllers"]
    assert list(doc) == ["dual", "dual_no_aw", "slotine_li", "fuzzy", "ctc"]
    ts = read_series(out / "timeseries" / "dual.parquet")
    assert len(ts["t"]) == 2001  # one row per 1 ms control sample
    assert np.abs(ts["tau_1"]).max() <= 100.0
    assert "sampled every 0.001 s" in (out / "scenario.txt").read_text()


def test_drift_study_writes_its_table_and_figures(tmp_path):
    out = tmp_path / "drift"
    r = invoke("study", "drift", "--t-final", "10", "--out", str(out))
    assert r.exit_code == 0, r.output
    assert sorted(p.name for p in out.iterdir()) == sorted(
        ["drift.csv", "drift.md"] + [f"drift-noise{i}.{e}" for i in (1, 2, 3) for e in ("png", "svg")])
    rows = list(csv.DictReader(open(out / "drift.csv")))
    assert len(rows) == 15 and {r["variant"] for r in rows} == {"plain", "sigma", "dead_zone", "projection", "all"}
    assert all(r["status"] == "ok" for r in rows)
    # projection keeps every estimate inside its box [0.5 a - 0.5, 1.5 a + 0.5]
    a = da.TwoLinkArm.paper().params
    for row in rows:
        if row["variant"] == "projection":
            est = np.array([float(row[f"a_hat_{k}"]) for k in ("alpha", "beta", "eps", "eta")])
            assert np.all(est >= 0.5 * a - 0.5 - 1e-12) and np.all(est <= 1.5 * a + 0.5 + 1e-12)
    assert invoke("study", "drift", "--t-final", "10", "--out", str(out)).exit_code == 2  # not overwritten


def test_excite_writes_a_scenario_whose_reference_is_better_conditioned(tmp_path):
    from dualadapt.config import load_scenario
    from dualadapt.learning.excitation import condition_number

    out = tmp_path / "exciting.toml"
    res = invoke("excite", "paper", "--out", str(out), "--harmonics", "3", "--dq-max", "1.2")
    assert res.exit_code == 0, res.output
    line = next(x for x in res.output.splitlines() if x.startswith("condition number"))
    before, after = (float(v) for v in re.findall(r": ([0-9.]+)(?:;|$)", line))
    assert before == pytest.approx(32.81, abs=0.01)  # sin t over the 20 s
    assert after < before / 3
    sc, _ = load_scenario(str(out))
    assert condition_number(sc.plant.model, sc.reference, period=20.0, samples=400) == pytest.approx(after, rel=1e-3)
    q, dq, ddq = sc.reference.sample(np.linspace(0.0, 20.0, 4001))
    assert np.max(np.abs(q)) <= 1.0 + 1e-9 and np.max(np.abs(dq)) <= 1.2 + 1e-9 and np.max(np.abs(ddq)) <= 3.0 + 1e-9
    np.testing.assert_allclose(sc.q0, q[0])
    np.testing.assert_allclose(sc.dq0, dq[0])
    assert [c.name for c in sc.controllers] == ["dual", "slotine_li", "fuzzy", "ctc"]
    # it does not replace a file it did not write
    again = invoke("excite", "paper", "--out", str(out))
    assert again.exit_code == 2 and "exists" in again.output


def test_a_run_reports_compiling_apart_from_simulating(tmp_path):
    out = tmp_path / "run"
    r = invoke("run", "paper", "--controllers", "dual,ctc", "--set", "t_final=1", "--out", str(out), "--no-figures")
    assert r.exit_code == 0, r.output
    m = re.search(r"in ([\d.]+) s on the clock; the runs took ([\d.]+) s of it \(2 controllers (side by side in 2 "
                  r"processes|one after the other): compiling or loading their closed loops ([\d.]+) s and simulating "
                  r"([\d.]+) s, each summed over the controllers\)", r.output)
    assert m, r.output
    assert float(m.group(2)) <= float(m.group(1))
    timings = json.loads((out / "metrics.json").read_text())["timings_s"]
    assert set(timings) == {"dual", "ctc"}
    assert all(t["prepare_s"] > 0 and t["simulate_s"] > 0 for t in timings.values())


@pytest.mark.parametrize("args, message", [
    (["run", "paper", "--max-memory", "nan"], "'nan' is not a finite number"),
    (["excite", "paper", "--period", "nan"], "'nan' is not a finite number"),
    (["excite", "paper", "--q-range", "inf"], "'inf' is not a finite number"),
    (["tune", "paper", "--trials", "1000000000000"], "is not in the range 1<=x<=1000000"),
    (["excite", "paper", "--dq-max", "1e-9", "--out", "x.toml"], "no exciting reference found within the limits"),
    (None, "terms: empty; a controller without a preset kind needs"),
])
def test_numbers_that_are_not_numbers_and_empty_lists_are_bad_input(args, message, tmp_path):
    if args is None:  # (a controller of no term, from a file)
        path = tmp_path / "empty.toml"
        path.write_text('[robot]\nmodel = "two_link"\nparams = {alpha = 6.7, beta = 3.4, eps = 3.0}\n'
                        '[initial]\nq = [0.5, 0.5]\n[[controllers]]\nname = "none"\nterms = []\n')
        args = ["validate", str(path)]
    r = subprocess.run([sys.executable, "-m", "dualadapt", *args], capture_output=True, text=True, timeout=300,
                       cwd=tmp_path)
    assert r.returncode == 2, r.stderr
    assert message in r.stderr and "Traceback" not in r.stderr, r.stderr
