"""dualadapt tune: bad input refused before any trial, the front and the chosen trade-off, best.toml
re-running to the chosen numbers, and a killed study resumed with every trial once."""

from __future__ import annotations

import json
import os
import signal
import sqlite3
import subprocess
import sys
import time

import numpy as np
import pytest
from click.testing import CliRunner

pytest.importorskip("optuna", reason="the tune extra is not installed")

from dualadapt.cli import main  # noqa: E402
from dualadapt.config import load_scenario  # noqa: E402
from dualadapt.tuning import TuneError, choose, make_setup, pareto_front  # noqa: E402

SHORT = ("--set", "t_final=2")


def invoke(*args):
    return CliRunner().invoke(main, list(args), catch_exceptions=False)


@pytest.mark.parametrize("args, match", [
    (("--controller", "nope"), "--controller 'nope': the scenario has dual, slotine_li, fuzzy, ctc"),
    (("--controller", "dual", "--objective", "speed"), "objective 'speed' is not a metric; the metrics are"),
    (("--controller", "dual", "--set", "tune.ranges.\"gains.kx\"=[1.0, 2.0]"),
     "[tune] ranges: ['gains.kx'] are not gains of controller 'dual'; its gains are gains.lam, gains.kd"),
    (("--controller", "dual", "--set", "tune.ranges.\"gains.kd\"=[50.0, 5.0]"),
     "[tune] ranges.gains.kd = [50.0, 5.0]: need [low, high] with 0 < low < high"),
    (("--controller", "dual", "--set", "tune.ranges.\"gains.kd\"=[0.0, 5.0]"), "need [low, high] with 0 < low < high"),
    (("--controller", "ctc", "--robust", "2", "--set", "montecarlo.perturb=[]"),
     "--robust needs the scenario's [montecarlo] perturb list"),
])
def test_bad_input_exits_2_before_any_trial(tmp_path, args, match):
    out = tmp_path / "study"
    r = invoke("tune", "paper", *args, "--trials", "3", "--out", str(out))
    assert r.exit_code == 2, r.output
    assert match in r.output
    assert not out.exists()


def test_the_search_space_is_every_gain_of_the_controller():
    _, doc = load_scenario("paper")
    setup = make_setup(doc, "dual")
    assert [g.name for g in setup.gains] == ["gains.lam", "gains.kd", "gains.gamma", "gains.fuzzy_rate", "gains.w",
                                             "gains.phi"]
    kd = setup.gains[1]
    assert (kd.low, kd.high, kd.default) == (5.0, 500.0, 50.0)
    # a controller listed as terms: Lambda and each term's own gains
    doc["controllers"] = [{"name": "pd", "lam": 5.0, "model_scale": 0.7,
                           "terms": [{"kind": "model_compensation", "gamma": 2.0},
                                     {"kind": "sliding_feedback", "kd": [50.0, 30.0]}]}]
    setup = make_setup(doc, "pd")
    assert [(g.name, g.factor) for g in setup.gains] == [("lam", False), ("terms.model_compensation.gamma", False),
                                                         ("terms.sliding_feedback.kd", True)]
    assert setup.gains[2].apply(2.0) == [100.0, 60.0]
    # a gain a term does not use (a fixed fuzzy compensator has no rate) is not searched
    doc["controllers"] = [{"name": "f", "lam": 5.0, "model_scale": 0.7,
                           "terms": [{"kind": "model_compensation", "gamma": 2.0}, {"kind": "fuzzy_friction"}]}]
    assert [g.name for g in make_setup(doc, "f").gains] == ["lam", "terms.model_compensation.gamma"]
    with pytest.raises(TuneError, match=r"\['terms.fuzzy_friction.rate'\] are not gains of controller 'f'"):
        make_setup(dict(doc, tune={"ranges": {"terms.fuzzy_friction.rate": [1.0, 2.0]}}), "f")


def test_the_front_and_the_rule_that_chooses():
    pts = np.array([[1.0, 5.0], [2.0, 2.0], [3.0, 3.0], [5.0, 1.0], [2.0, 6.0]])
    assert pareto_front(pts).tolist() == [0, 1, 3]
    rows = [{"values": list(p), "joints": {"a": [p[0], p[0] / 2], "b": [p[1]]}} for p in pts]
    default = {"values": [4.0, 4.0], "joints": {"a": [4.0, 2.0], "b": [4.0]}}
    k, rule = choose(rows, default)
    assert k == 1 and "beats the default gains" in rule  # the only front point below the default in both
    k, rule = choose(rows, {"values": [0.5, 0.5], "joints": {"a": [0.5, 0.25], "b": [0.5]}})
    assert k == 1 and rule.startswith("no point of the front beats the default gains")


def test_a_short_study_writes_its_outputs_and_best_toml_reruns_to_its_numbers(tmp_path):
    out = tmp_path / "study"
    r = invoke("tune", "paper", "--controller", "dual", "--trials", "16", "--workers", "1", "--out", str(out), *SHORT)
    assert r.exit_code == 0, r.output
    for name in ("study.db", "trials.csv", "pareto.csv", "pareto.png", "best.toml", "tune.json", "report.html"):
        assert (out / name).exists(), name
    summary = json.loads((out / "tune.json").read_text())
    assert summary["trials"] == 16 and summary["chosen"] is not None
    sc, _ = load_scenario(str(out / "best.toml"))
    assert [c.name for c in sc.controllers] == ["dual", "slotine_li", "fuzzy", "ctc"]  # every controller kept
    from dualadapt.metrics import compute_metrics

    m = compute_metrics(sc.simulate("dual"))
    chosen = summary["chosen"]["joints"]
    assert [j.rms_error_second_half for j in m.joints] == chosen["rms_error_second_half"]
    assert [j.rms_torque for j in m.joints] == chosen["rms_torque"]
    # the default gains were the first trial, and the report names the rule
    assert summary["default"] is not None
    assert "Pareto front" in (out / "report.html").read_text()
    # the same command again: nothing to add, the same choice
    again = invoke("tune", "paper", "--controller", "dual", "--trials", "16", "--workers", "1", "--out", str(out),
                   *SHORT)
    assert again.exit_code == 0 and json.loads((out / "tune.json").read_text())["chosen"] == summary["chosen"]


def _states(db):
    with sqlite3.connect(db) as con:
        return con.execute("select number, state from trials order by number").fetchall()


def test_a_killed_study_resumes_with_every_trial_once(tmp_path):
    out = tmp_path / "study"
    cmd = [sys.executable, "-m", "dualadapt", "tune", "paper", "--controller", "slotine_li", "--trials", "40",
           "--workers", "2", "--out", str(out), *SHORT]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.time() + 120
    while time.time() < deadline:
        time.sleep(0.2)
        if (out / "study.db").exists():
            try:
                if sum(s == "COMPLETE" for _, s in _states(out / "study.db")) >= 12:
                    break
            except sqlite3.OperationalError:
                pass
    os.killpg(proc.pid, signal.SIGKILL)  # the parent and its workers, mid-trial
    proc.wait()
    before = _states(out / "study.db")
    assert 12 <= sum(s == "COMPLETE" for _, s in before) < 40
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    import optuna

    study = optuna.load_study(study_name="dualadapt-tune", storage=f"sqlite:///{out / 'study.db'}")
    complete = study.get_trials(states=(optuna.trial.TrialState.COMPLETE,))
    assert len(complete) == 40
    params = [tuple(sorted(t.params.items())) for t in complete]
    assert len(set(params)) == len(params)  # no trial ran twice
    for t in study.get_trials(states=(optuna.trial.TrialState.FAIL,)):  # each one killed mid-run, run again once
        if len(t.params) == 3:  # (one killed before it drew all its gains never ran)
            assert params.count(tuple(sorted(t.params.items()))) == 1
    assert sum(bool(t.user_attrs.get("default")) for t in complete) == 1


def _claim(out, n, queue):
    import optuna

    from dualadapt.tuning.study import _storage

    study = optuna.load_study(study_name="race", storage=_storage(out))
    queue.put([study.ask()._trial_id for _ in range(n)])


def test_two_workers_never_claim_one_queued_trial(tmp_path):
    """SQLite ignores the row lock Optuna takes when a worker claims a queued trial; the study's
    storage makes the claim atomic (plain storage gives a few shared claims in 200 here)."""
    import multiprocessing as mp

    import optuna

    from dualadapt.tuning.study import _storage

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study(study_name="race", storage=_storage(tmp_path))
    for i in range(200):
        study.enqueue_trial({"x": float(i)})
    ctx = mp.get_context("fork")
    queue = ctx.Queue()
    procs = [ctx.Process(target=_claim, args=(tmp_path, 100, queue)) for _ in range(2)]
    for p in procs:
        p.start()
    a, b = queue.get(timeout=120), queue.get(timeout=120)
    for p in procs:
        p.join()
    assert len(a) == len(b) == 100
    assert not set(a) & set(b)
    assert len(study.get_trials(states=(optuna.trial.TrialState.WAITING,))) == 0


def test_trials_run_on_a_dask_cluster_by_ask_and_tell(tmp_path):
    pytest.importorskip("distributed", reason="the dask extra is not installed")
    out = tmp_path / "study"
    r = invoke("tune", "paper", "--controller", "ctc", "--trials", "10", "--dask-local", "2", "--out", str(out),
               *SHORT)
    assert r.exit_code == 0, r.output
    summary = json.loads((out / "tune.json").read_text())
    assert summary["trials"] == 10 and summary["default"] is not None
    sc, _ = load_scenario(str(out / "best.toml"))
    from dualadapt.metrics import compute_metrics

    m = compute_metrics(sc.simulate("ctc"))
    assert [j.rms_torque for j in m.joints] == summary["chosen"]["joints"]["rms_torque"]


def test_a_corrupt_study_file_is_bad_input_and_left_as_it_was(tmp_path):
    (tmp_path / "study.db").write_bytes(b"not a database at all")
    r = subprocess.run([sys.executable, "-m", "dualadapt", "tune", "paper", "--controller", "dual", "--trials", "2",
                        "--out", str(tmp_path)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 2, r.stderr
    assert "study.db is not a study this command can open (file is not a database)" in r.stderr
    assert "Traceback" not in r.stderr
    assert (tmp_path / "study.db").read_bytes() == b"not a database at all"


def test_ctrl_c_of_a_tune_with_workers_is_one_line_and_130(tmp_path):
    """Ctrl-C reaches the whole process group: the workers leave it to the parent, which stops
    them and says "interrupted" (no worker's traceback)."""
    p = subprocess.Popen([sys.executable, "-m", "dualadapt", "tune", "paper", "--controller", "dual", "--trials",
                          "400", "--workers", "2", "--out", str(tmp_path / "tune")], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, start_new_session=True)
    seen = []
    for line in p.stderr:  # (until the workers run trials)
        seen.append(line)
        if "trials; best so far" in line and not line.startswith("[ "):
            break
    os.killpg(p.pid, signal.SIGINT)
    _, rest = p.communicate(timeout=120)
    err = "".join(seen) + rest
    assert p.returncode == 130, err[-3000:]
    assert "Traceback" not in err and "interrupted" in err, err[-3000:]
