"""Fault injection (docs/reliability.md): what a user can get wrong is refused with a message that
names it, never run as if it were right (class 7, physics validation; class 1, writing only where
asked); a destination is checked before the work, and a write that fails keeps the numbers
(class 2); every ending has its own exit status and one line, never a traceback (class 5)."""

from __future__ import annotations

import copy
import re

import numpy as np
import pytest
from click.testing import CliRunner

import dualadapt as da
from dualadapt.cli import main
from dualadapt.config import ScenarioError, build, validate
from dualadapt.config.builtin import PAPER_DOCUMENT
from dualadapt.realtime import MeasurementError
from dualadapt.studies.table import count_rows


def invoke(*args):
    return CliRunner().invoke(main, list(args), catch_exceptions=False)


@pytest.mark.parametrize("key, value, match", [
    ("m1", -1.0, "m1 must be > 0 (a mass or a link length)"),
    ("me", 0.0, "me must be > 0"),
    ("l1", -0.5, "l1 must be > 0"),
    ("I1", -0.01, "I1 must be >= 0 (an inertia or a distance)"),
    ("Ie", -1.0, "Ie must be >= 0"),
    ("lce", -1.0, "lce must be >= 0"),
])
def test_a_body_no_rigid_body_has_is_refused(key, value, match):
    phys = dict(m1=1.0, l1=1.0, lc1=0.5, I1=1 / 12, me=3.0, lce=1.0, Ie=0.4)
    phys[key] = value
    with pytest.raises(ValueError, match=re.escape(match)):
        da.TwoLinkArm.from_physical(**phys)
    # and from the command line: exit 2, nothing run
    r = invoke("validate", "paper", "--set", f"robot.physical.{key}={value}")
    assert r.exit_code == 2 and match in r.output


def test_duplicate_fuzzy_centres_are_refused():
    with pytest.raises(ValueError, match=re.escape("joint 1 has the centre 0.5 twice")):
        da.FuzzyBasis.uniform(2, [-0.5, 0.5, 0.5], 0.2)
    doc = copy.deepcopy(PAPER_DOCUMENT)
    doc["controllers"] = [{"name": "dual", "kind": "dual", "model_scale": 0.7,
                           "fuzzy": {"centres": [0.0, 0.0, 1.0], "width": 0.3}}]
    with pytest.raises(ScenarioError, match="has the centre 0 twice"):
        build(validate(doc))


def test_an_event_after_the_horizon_is_said_not_to_happen():
    r = invoke("validate", "paper-realistic", "--set", "t_final=2")
    assert r.exit_code == 0
    assert "note: the event at t = 10 s is after T = 2 s and never happens in this run" in r.output
    from dualadapt.config import load_scenario

    sc, _ = load_scenario("paper-realistic", ["t_final=2"])
    assert "after T = 2 s: never reached in this run" in sc.describe()


def test_a_step_api_time_that_goes_back_is_refused_and_reset_starts_over():
    arm = da.TwoLinkArm.paper()
    rt = da.RealTimeController(da.slotine_li(arm.with_params(0.7 * arm.params)), 1e-3, reference=da.Sinusoid(2))
    st = rt.initial_state()
    out = rt.step(0.002, [0.5, 0.5], [0.0, 0.0], st)
    rt.step(0.002, [0.5, 0.5], [0.0, 0.0], out.state)  # (the same time again is allowed: a repeated sample)
    with pytest.raises(MeasurementError, match=re.escape("t = 0.001 s goes back in time: the previous step was at "
                                                         "t = 0.002 s")):
        rt.step(0.001, [0.5, 0.5], [0.0, 0.0], out.state)
    rt.reset()
    assert np.all(np.isfinite(rt.step(0.0, [0.5, 0.5], [0.0, 0.0], st).tau))


# -- class 1: writing only where asked -----------------------------------------------------------
def test_a_scenario_name_never_writes_outside_results(tmp_path, monkeypatch):
    from dualadapt.report.output import default_folder, safe_folder_name

    assert safe_folder_name("../../x") == "_.._x"
    assert safe_folder_name("a/b") == "a_b"
    assert safe_folder_name("...") == "scenario"
    assert default_folder("tune", "../evil", "dual").parent.name == "results"
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    invoke("show", "paper").output  # (the resolved paper scenario, renamed below)
    text = invoke("show", "paper", "--set", "t_final=0.2").output.replace('name = "paper"', 'name = "../../x"', 1)
    (work / "evil.toml").write_text(text)
    r = invoke("run", "evil.toml", "--no-figures", "-q", "--controllers", "ctc")
    assert r.exit_code == 0, r.output
    made = [p for p in (work / "results").iterdir()]
    assert len(made) == 1 and made[0].name.startswith("_.._x-")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["work"]  # nothing beside the work folder


def test_a_study_does_not_write_into_a_folder_it_did_not_make(tmp_path):
    run = tmp_path / "run"
    r = invoke("run", "paper", "--set", "t_final=0.2", "--controllers", "ctc", "--no-figures", "-q", "--out", str(run))
    assert r.exit_code == 0
    before = {p.name: p.stat().st_mtime_ns for p in run.iterdir()}
    r = invoke("montecarlo", "paper", "--n", "1", "--set", "t_final=0.2", "--controllers", "ctc", "--out", str(run))
    assert r.exit_code == 2 and "holds no study" in r.output
    assert {p.name: p.stat().st_mtime_ns for p in run.iterdir()} == before  # untouched


# -- class 2: the destination checked before the work; a write that fails keeps the numbers --------
def _unwritable(tmp_path):
    """A folder no process can create files in, not even root's (its permissions do not stop root)."""
    proc = __import__("pathlib").Path("/proc")
    if not proc.is_dir():
        pytest.skip("needs /proc")
    return proc / "dualadapt-out"


@pytest.mark.parametrize("command", [
    ["run", "paper", "--controllers", "ctc"],
    ["montecarlo", "paper", "--n", "2", "--controllers", "ctc"],
    ["sweep", "paper", "--vary", "controllers.ctc.gains.kp=25,50", "--controllers", "ctc"],
])
def test_an_unwritable_destination_is_refused_before_anything_runs(tmp_path, command):
    bad = _unwritable(tmp_path)
    r = CliRunner().invoke(main, [*command, "--out", str(bad), "--set", "t_final=0.5"])
    assert r.exit_code == 2, r.output
    assert f"--out {bad}: cannot write in /proc" in r.output
    assert "simulating" not in r.output and "Traceback" not in r.output


def test_a_file_in_the_way_of_the_destination_is_refused(tmp_path):
    (tmp_path / "afile").write_text("x")
    r = CliRunner().invoke(main, ["run", "paper", "--out", str(tmp_path / "afile" / "run")])
    assert r.exit_code == 2 and "is a file, not a folder" in r.output


def test_a_disk_too_full_for_the_run_is_refused_with_both_sizes(tmp_path, monkeypatch):
    import shutil

    from dualadapt.report import output

    usage = shutil.disk_usage(tmp_path)
    monkeypatch.setattr(output.shutil, "disk_usage", lambda p: usage._replace(free=1_000_000))
    r = CliRunner().invoke(main, ["run", "paper", "--out", str(tmp_path / "run")])
    assert r.exit_code == 2, r.output
    assert re.search(r"1\.0 MB free on its disk, and this needs about \d+\.\d MB", r.output)
    assert not (tmp_path / "run").exists()


def test_a_write_that_fails_after_the_runs_prints_the_metrics_and_leaves_nothing(tmp_path, monkeypatch):
    import errno

    from dualadapt.result import SimulationResult

    def full(self, path):
        raise OSError(errno.ENOSPC, "No space left on device", str(path))

    monkeypatch.setattr(SimulationResult, "to_csv", full)
    monkeypatch.setattr(SimulationResult, "to_parquet", full)
    out = tmp_path / "run"
    r = CliRunner().invoke(main, ["run", "paper", "--controllers", "ctc", "--set", "t_final=1", "--out", str(out),
                                  "--no-figures"])
    assert r.exit_code == 3, r.output
    text = r.output  # (stdout and stderr)
    assert "ctc" in text and "RMS e 2nd half" in text  # the metrics, printed
    assert "the results could not be written to" in text and "No space left on device" in text
    assert "Traceback" not in text
    assert list(tmp_path.iterdir()) == []  # no folder, no partial folder


# -- class 5: exit codes that mean one thing --------------------------------------------------------
@pytest.mark.parametrize("error, code, says", [
    (KeyboardInterrupt, 130, "interrupted"),
    (MemoryError, 3, "error: out of memory"),
    (OSError(5, "Input/output error"), 3, "error: Input/output error"),
])
def test_an_interrupt_or_an_environment_failure_has_its_own_exit_status(tmp_path, monkeypatch, error, code, says):
    from dualadapt.scenario import Scenario

    def fail(*a, **k):
        raise error

    monkeypatch.setattr(Scenario, "run", fail)
    r = CliRunner().invoke(main, ["run", "paper", "--out", str(tmp_path / "run")])
    assert r.exit_code == code, r.output
    assert says in r.output and "Traceback" not in r.output
    assert not (tmp_path / "run").exists()


def test_the_exit_statuses_are_in_the_help():
    r = CliRunner().invoke(main, ["--help"])
    assert "0 done, 1 a simulation diverged, 2 bad input (nothing run), 3 an environment or I/O failure" in \
        r.output.replace("\n  ", " ").replace("\n", " ")


# -- class 6: nothing outlives its parent -----------------------------------------------------------
def _study_under_way(out, pool, **popen):
    """A 400-sample study started in a process of its own on ``pool``, returned once it has
    written a few rows (its workers are running)."""
    import subprocess
    import sys
    import time

    if pool[0] == "--dask-local":
        pytest.importorskip("distributed", reason="the dask extra is not installed")
    proc = subprocess.Popen([sys.executable, "-m", "dualadapt", "montecarlo", "paper", "--n", "400", "--controllers",
                             "ctc", "--set", "t_final=2", "--out", str(out), "--no-figures", "-q", *pool], **popen)
    deadline = time.time() + 180
    while time.time() < deadline and proc.poll() is None:
        time.sleep(0.3)
        if count_rows(out) > 2:
            break
    return proc


POOLS = pytest.mark.parametrize("pool", [["--workers", "2"], ["--dask-local", "2"]],
                                ids=["local", "dask-local"])


@POOLS
def test_a_killed_studys_workers_end_with_it(tmp_path, pool):
    import os
    import signal
    import subprocess

    psutil = pytest.importorskip("psutil")
    proc = _study_under_way(tmp_path / "study", pool, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    workers = psutil.Process(proc.pid).children(recursive=True)
    assert len(workers) >= 2 and proc.poll() is None  # (the study is running on its workers)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    gone, alive = psutil.wait_procs(workers, timeout=15)
    assert not alive, [p.pid for p in alive]


# -- class 4: a message, never a traceback ------------------------------------------------------------
def test_a_urdf_path_that_is_a_symlink_loop_is_refused(tmp_path):
    (tmp_path / "a.urdf").symlink_to(tmp_path / "b.urdf")
    (tmp_path / "b.urdf").symlink_to(tmp_path / "a.urdf")
    doc = tmp_path / "loop.toml"
    doc.write_text('[robot]\nmodel = "urdf"\npath = "a.urdf"\n[initial]\nq = [0.0]\n[[controllers]]\nname = "c"\n'
                   'kind = "ctc"\n')
    r = CliRunner().invoke(main, ["validate", str(doc)])
    assert r.exit_code == 2 and "robot.path = " in r.output and "cannot be resolved (Symlink loop" in r.output
    assert "Traceback" not in r.output


def test_overwrite_never_replaces_the_folder_you_are_in(tmp_path, monkeypatch):
    (tmp_path / "keep.txt").write_text("mine")
    monkeypatch.chdir(tmp_path)
    for out in (".", str(tmp_path.parent)):
        r = CliRunner().invoke(main, ["run", "paper", "--out", out, "--overwrite", "--set", "t_final=0.1"])
        assert r.exit_code == 2 and "is the folder you are in, or holds it" in r.output
    assert (tmp_path / "keep.txt").read_text() == "mine"


@pytest.mark.parametrize("args, says", [
    (["--scheduler", "notaurl"], "--scheduler 'notaurl' is not a scheduler's address (such as tcp://host:8786)"),
    (["--n", "1000000000"], "--n 1000000000: a study keeps each sample's rows in memory and in its table; at most "
                            "1,000,000 samples"),
])
def test_a_study_that_cannot_be_had_says_so(tmp_path, args, says):
    if args[0] == "--scheduler":
        pytest.importorskip("distributed", reason="the dask extra is not installed")
        args = ["--n", "2", *args]
    r = CliRunner().invoke(main, ["montecarlo", "paper", *args, "--set", "t_final=0.1", "--out",
                                  str(tmp_path / "study")])
    assert r.exit_code == 2 and says in r.output and "Traceback" not in r.output
    assert not (tmp_path / "study").exists()


@POOLS
def test_ctrl_c_of_a_study_is_one_line(tmp_path, pool):
    """Ctrl-C reaches the whole process group (the study and its workers): one line, exit 130."""
    import os
    import signal
    import subprocess

    out = tmp_path / "study"
    proc = _study_under_way(out, pool, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert err.strip().splitlines() == ["interrupted"], err
    assert count_rows(out) > 2  # the finished rows are kept


# -- class 3: a size guard --------------------------------------------------------------------------
def test_validate_says_what_a_run_holds_and_writes():
    r = invoke("validate", "paper")
    m = re.search(r"a run of every controller: about ([\d.]+) MB in memory, ([\d.]+) MB written \(with the figures, "
                  r"the time series as (parquet|csv)\)", r.output)
    assert m, r.output
    # (measured: ~250 MB held; 51 MB written with CSV time series, 26 MB with Parquet)
    low, high = (30, 90) if m.group(3) == "csv" else (15, 45)
    assert 100 < float(m.group(1)) < 400 and low < float(m.group(2)) < high
    r = invoke("validate", "paper", "--set", "t_final=2000")
    assert re.search(r"about [\d.]+ GB in memory, [\d.]+ GB written", r.output)


def test_a_run_too_large_for_memory_is_refused_before_it_starts(tmp_path):
    r = CliRunner().invoke(main, ["run", "paper", "--set", "t_final=1e9", "--out", str(tmp_path / "run")])
    assert r.exit_code == 2 and "this run would hold about" in r.output and "TB in memory" in r.output
    assert "raise --max-memory" in r.output and not (tmp_path / "run").exists()
    # the limit is the user's to move: a small one refuses the paper's study, a larger one runs it
    r = CliRunner().invoke(main, ["run", "paper", "--controllers", "ctc", "--max-memory", "0.1", "--set",
                                  "t_final=200", "--out", str(tmp_path / "run")])
    assert r.exit_code == 2 and "the limit is 100.0 MB" in r.output
    r = CliRunner().invoke(main, ["run", "paper", "--controllers", "ctc", "--max-memory", "2", "--set", "t_final=1",
                                  "--out", str(tmp_path / "run"), "--no-figures", "-q"])
    assert r.exit_code == 0, r.output


def test_a_study_too_large_for_its_workers_memory_is_refused_and_a_long_one_is_not(tmp_path):
    """A study's sample keeps its metrics, not its series: a horizon that a `run` could not hold
    in 1 GB (t_final = 1000 s) is no reason to refuse it; more workers than the memory allows are."""
    out = tmp_path / "study"
    r = CliRunner().invoke(main, ["montecarlo", "paper", "--n", "4", "--workers", "2", "--max-memory", "0.2",
                                  "--set", "t_final=1000", "--out", str(out)])
    assert r.exit_code == 2 and "this study's 2 workers would hold about" in r.output
    assert "the limit is 200.0 MB" in r.output and "use fewer --workers" in r.output and not out.exists()
    from dualadapt.cli.studies import _check_study_memory
    from dualadapt.config import load_scenario

    sc, _ = load_scenario("paper", ["t_final=1000"])
    _check_study_memory(sc, 2, 1.0)  # (no SystemExit: two workers of metrics fit in 1 GB)


def test_a_study_that_records_every_kth_step_has_the_full_records_table(tmp_path):
    from dualadapt.config import load_scenario
    from dualadapt.studies import montecarlo as mc

    tables = []
    for every in (1, 25):
        _, doc = load_scenario("paper", ["t_final=2", f"record_every={every}"])
        doc["controllers"] = [c for c in doc["controllers"] if c["name"] in ("dual", "ctc")]
        spec = mc.make_spec(doc, seed=2, n=3, perturb=["robot.physical.me=normal:0.2:rel"])
        tables.append(mc.run_study(spec, tmp_path / f"every-{every}", workers=1))
    assert tables[0] == tables[1] and len(tables[0]) == 6
