"""Ctrl-C at any moment of a command, a disk that fills while a command writes, and two commands on
one tuning folder (docs/reliability.md, classes 2 and 5): each ends in one line and its documented
exit status (130 interrupted, 3 an environment failure), and nothing finished is lost."""

from __future__ import annotations

import ctypes
import errno
import os
import signal
import sqlite3
import subprocess
import sys
import time

import pytest
from click.testing import CliRunner

from dualadapt.cli import main

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="signals and forks as on Linux")


def _command(*args):
    return [sys.executable, "-m", "dualadapt", *args]


# -- Ctrl-C ---------------------------------------------------------------------------------------
def test_an_interrupt_python_drops_is_delivered_again_and_ends_the_command(tmp_path, monkeypatch):
    """An interrupt raised in a callback from C (as in the compiler's) or in a handler of
    ``os.fork`` is reported and dropped by Python: the command still ends with 130."""
    from dualadapt.scenario import Scenario

    def run(*a, **k):
        def raise_interrupt():
            raise KeyboardInterrupt

        ctypes.CFUNCTYPE(None)(raise_interrupt)()  # dropped by ctypes: "Exception ignored ..."
        time.sleep(5.0)  # (without the delivery again, the command would go on from here)
        raise AssertionError("the interrupt was lost")

    monkeypatch.setattr(Scenario, "run", run)
    t0 = time.perf_counter()
    r = CliRunner().invoke(main, ["run", "paper", "--out", str(tmp_path / "run")])
    assert r.exit_code == 130, r.output
    assert "interrupted" in r.output and time.perf_counter() - t0 < 4.0
    assert not (tmp_path / "run").exists()


def _interrupt_at(args, delay, env):
    """Ctrl-C ``delay`` seconds after the command's first line (once Python has imported the
    package: an interrupt during that import is Python's own, docs/reliability.md)."""
    p = subprocess.Popen(_command(*args), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    first = p.stdout.readline()
    time.sleep(delay)
    p.send_signal(signal.SIGINT)
    out, err = p.communicate(timeout=120)
    return p.returncode, first + out + err


def test_ctrl_c_ends_a_run_with_130_at_every_moment(tmp_path):
    """Interrupts spread over a whole run (start-up, loading the loops, forking the workers,
    simulating, drawing the figures, writing): every one ends it with 130 and leaves no folder."""
    env = dict(os.environ)
    args = ["run", "paper", "--controllers", "dual,ctc", "--set", "t_final=2"]
    t0 = time.perf_counter()
    done = subprocess.run(_command(*args, "--out", str(tmp_path / "whole")), capture_output=True, env=env)
    whole = time.perf_counter() - t0
    assert done.returncode == 0, done.stderr
    for k in range(10):
        delay = whole * 0.8 * k / 9
        out = tmp_path / f"run-{k}"
        code, text = _interrupt_at([*args, "--out", str(out)], delay, env)
        if code == 0:  # (finished before the signal came: a machine faster than the first run)
            continue
        if code == -signal.SIGINT:  # came as the process ended, its work done: the shell's $? is 130 too
            assert "report: " in text and (out / "report.html").exists(), text
            continue
        assert code == 130, f"interrupted at {delay:.2f} s of {whole:.2f}: exit {code}\n{text}"
        assert text.strip().splitlines()[-1] == "interrupted" and "Traceback" not in text
        assert not out.exists() and not [p for p in tmp_path.iterdir() if ".partial" in p.name]


def test_ctrl_c_ends_a_run_that_compiles_with_130(tmp_path):
    """With an empty compilation cache: the interrupt lands while numba compiles."""
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache"))
    out = tmp_path / "run"
    code, text = _interrupt_at(["run", "paper", "--controllers", "dual,ctc", "--set", "t_final=1", "--out", str(out)],
                               2.0, env)
    assert code == 130, text
    assert "Traceback" not in text and not out.exists()


# -- a full disk ----------------------------------------------------------------------------------
def test_a_job_s_disk_failure_in_a_worker_is_an_oserror_here():
    from dualadapt._forked import run_jobs

    def full():
        raise OSError(errno.ENOSPC, "No space left on device", "/somewhere/figure.png")

    with pytest.raises(OSError) as info:
        run_jobs([("figure a", full, ()), ("figure b", full, ())], 2)
    assert info.value.errno == errno.ENOSPC and "figure" in str(info.value)


def test_a_disk_that_fills_while_the_figures_are_drawn_keeps_the_metrics(tmp_path, monkeypatch):
    from dualadapt.report import figures

    def full(fig, folder, name):
        raise OSError(errno.ENOSPC, "No space left on device", str(folder / f"{name}.png"))

    monkeypatch.setattr(figures, "save_figure", full)  # (inherited by the forked figure workers)
    r = CliRunner().invoke(main, ["run", "paper", "--controllers", "dual,ctc", "--set", "t_final=1", "--out",
                                  str(tmp_path / "run")])
    assert r.exit_code == 3, r.output
    assert "RMS e 2nd half" in r.output and "No space left on device" in r.output
    assert "Traceback" not in r.output and list(tmp_path.iterdir()) == []


def test_a_study_on_a_disk_too_full_for_it_is_refused_before_it_starts(tmp_path, monkeypatch):
    import shutil

    from dualadapt.report import output

    usage = shutil.disk_usage(tmp_path)
    monkeypatch.setattr(output.shutil, "disk_usage", lambda p: usage._replace(free=200_000))
    for args in (["montecarlo", "paper", "--n", "100"], ["tune", "paper", "--controller", "ctc", "--trials", "50"]):
        r = CliRunner().invoke(main, [*args, "--out", str(tmp_path / "study")])
        assert r.exit_code == 2, r.output
        assert "200.0 kB free on its disk, and this needs about" in r.output
        assert not (tmp_path / "study").exists()


def test_a_disk_that_fills_during_a_study_keeps_its_samples_and_it_resumes(tmp_path, monkeypatch):
    from dualadapt.studies.table import StudyTable, count_rows

    out = tmp_path / "study"
    args = ["montecarlo", "paper", "--n", "6", "--controllers", "ctc", "--set", "t_final=1", "--workers", "1",
            "--no-figures", "--out", str(out)]
    add = StudyTable.add
    written = []

    def add_until_full(self, rows):
        if len(written) == 3:
            raise sqlite3.OperationalError("database or disk is full")
        add(self, rows)
        written.append(rows)

    monkeypatch.setattr(StudyTable, "add", add_until_full)
    r = CliRunner().invoke(main, args)
    assert r.exit_code == 3, r.output
    assert "the disk is full" in r.output and "the samples finished are kept" in r.output
    assert "Traceback" not in r.output and count_rows(out) == 3
    assert not (out / "table.csv").exists()
    monkeypatch.setattr(StudyTable, "add", add)
    again = CliRunner().invoke(main, args)
    assert again.exit_code == 0, again.output
    assert count_rows(out) == 6 and (out / "table.csv").exists()


def test_a_disk_that_fills_during_a_tune_keeps_its_trials(tmp_path, monkeypatch):
    pytest.importorskip("optuna")
    from dualadapt.tuning.setup import TuneSetup

    evaluate = TuneSetup.evaluate
    calls = []

    def evaluate_until_full(self, values):
        calls.append(values)
        if len(calls) > 3:
            raise sqlite3.OperationalError("database or disk is full")
        return evaluate(self, values)

    monkeypatch.setattr(TuneSetup, "evaluate", evaluate_until_full)
    out = tmp_path / "tune"
    r = CliRunner().invoke(main, ["tune", "paper", "--controller", "ctc", "--trials", "8", "--workers", "1",
                                  "--set", "t_final=1", "--out", str(out)])
    assert r.exit_code == 3, r.output
    assert "the disk is full; the trials finished are kept in study.db" in r.output
    assert "Traceback" not in r.output
    db = sqlite3.connect(out / "study.db")
    assert db.execute("SELECT count(*) FROM trials WHERE state = 'COMPLETE'").fetchone()[0] == 3


# -- two tunes on one folder ----------------------------------------------------------------------
def test_two_tunes_started_at_once_on_one_folder_share_its_trials(tmp_path):
    pytest.importorskip("optuna")
    out = tmp_path / "tune"
    args = _command("tune", "paper", "--controller", "ctc", "--trials", "12", "--set", "t_final=1", "--out", str(out))
    procs = [subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for _ in range(2)]
    results = [p.communicate(timeout=300) + (p.returncode,) for p in procs]
    for stdout, stderr, code in results:
        assert code == 0, stderr
        assert "Traceback" not in stderr and "wrote" in stdout
    db = sqlite3.connect(out / "study.db")
    states = dict(db.execute("SELECT state, count(*) FROM trials GROUP BY state").fetchall())
    assert states.get("COMPLETE") == 12 and states.get("FAIL", 0) == 0, states
    assert (out / "best.toml").exists() and (out / "report.html").exists()
