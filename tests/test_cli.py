"""The command line, end to end (short simulated times where the numbers do not matter)."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
from click.testing import CliRunner

import dualadapt as da
from dualadapt.cli import main
from dualadapt.metrics import METRIC_NAMES


def doc_value(out, name, joint, key):
    return json.loads((out / "metrics.json").read_text())["controllers"][name]["joints"][joint][key]


def invoke(*args):
    return CliRunner().invoke(main, list(args), catch_exceptions=False)


@pytest.mark.parametrize("command", [[], ["run"], ["scenarios"], ["bench"]])
def test_help_of_every_command(command):
    r = invoke(*command, "--help")
    assert r.exit_code == 0 and "Usage:" in r.output


def test_scenarios_lists_paper():
    r = invoke("scenarios")
    assert r.exit_code == 0 and r.output.startswith("paper ")


def test_run_paper_writes_every_file_and_the_library_metrics(tmp_path):
    out = tmp_path / "paper"
    r = invoke("run", "paper", "--out", str(out), "--t-final", "6", "--quiet")
    assert r.exit_code == 0, r.output
    assert r.output == ""
    names = ["dual", "slotine_li", "fuzzy", "ctc"]
    assert sorted(p.name for p in out.iterdir()) == [
        "figures", "metrics.csv", "metrics.json", "report.html", "scenario.txt", "timeseries"]
    figs = {p.name for p in (out / "figures").iterdir()}
    stems = ["memberships", "errors", "estimates-dual", "estimates-slotine_li", "friction-dual", "friction-fuzzy"]
    stems += [f"{n}-{k}" for n in names for k in ("position", "position-error", "velocity", "velocity-error", "torque")]
    assert figs == {f"{s}.{ext}" for s in stems for ext in ("png", "svg")}
    page = (out / "report.html").read_text()
    assert page.count("<img ") == len(stems) and page.count("src='data:image/png;base64,") == len(stems)
    assert "http" not in page.replace("http-equiv", "") and "<script" not in page and "<link" not in page
    assert "Gamma = 2 I" in page and f"{doc_value(out, 'dual', 0, 'rms_error'):.4g}" in page
    assert sorted(p.name for p in (out / "timeseries").iterdir()) == sorted(f"{n}.csv" for n in names)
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
    ts = np.genfromtxt(out / "timeseries" / "dual.csv", delimiter=",", names=True)
    np.testing.assert_array_equal(ts["q_1"], lib["dual"].q[:, 0])
    assert "Gamma = 2 I" in (out / "scenario.txt").read_text()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary left


def test_run_prints_the_table_and_the_path(tmp_path):
    out = tmp_path / "o"
    r = invoke("run", "paper", "--out", str(out), "--t-final", "1", "--controllers", "dual,ctc", "--no-figures")
    assert r.exit_code == 0
    assert "RMS e 2nd half" in r.output and f"wrote {out}" in r.output
    assert sorted(p.name for p in (out / "timeseries").iterdir()) == ["ctc.csv", "dual.csv"]


def test_existing_folder_is_not_overwritten(tmp_path):
    out = tmp_path / "keep"
    out.mkdir()
    (out / "mine.txt").write_text("precious")
    r = invoke("run", "paper", "--out", str(out), "--t-final", "1")
    assert r.exit_code == 2 and "exists" in r.output
    assert [p.name for p in out.iterdir()] == ["mine.txt"]
    r = invoke("run", "paper", "--out", str(out), "--t-final", "1", "--overwrite", "-q", "--no-figures")
    assert r.exit_code == 0 and (out / "metrics.json").exists() and not (out / "mine.txt").exists()


@pytest.mark.parametrize(
    "args, match",
    [
        (["run", "nosuch"], "unknown scenario 'nosuch'"),
        (["run", "paper", "--controllers", "dual,pid"], "--controllers"),
        (["run", "paper", "--t-final", "-2"], "t_final"),
        (["run", "paper", "--t-final", "0.0005"], "whole number"),
        (["bench", "--repeat", "0"], "repeat"),
    ],
)
def test_bad_input_exits_2_naming_it(tmp_path, args, match):
    r = invoke(*args, *(["--out", str(tmp_path / "x")] if args[0] == "run" else []))
    assert r.exit_code == 2
    assert match in r.output
    assert not (tmp_path / "x").exists()


def test_interrupted_write_leaves_nothing(tmp_path, monkeypatch):
    """A failure while writing removes the partial folder and publishes nothing."""
    from dualadapt import output

    sc = da.paper_scenario(t_final=0.5, controllers=("dual",))
    results = sc.run()

    def boom(tmp, *_):
        assert (tmp / "metrics.json").exists()
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        output.write_run(tmp_path / "run", sc, results, extra_writers=[boom])
    assert list(tmp_path.iterdir()) == []
