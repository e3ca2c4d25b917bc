"""Monte-Carlo and sweeps: reproducible tables whatever the workers, resuming after a kill, the
Dask path, and bad specifications."""

from __future__ import annotations

import csv
import json
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from click.testing import CliRunner

from dualadapt.cli import main
from dualadapt.config import load_scenario
from dualadapt.studies import montecarlo as mc
from dualadapt.studies.table import count_rows

SHORT = ["t_final=2"]
PERTURB = ["robot.physical.me=normal:0.2:rel", "friction.viscous=uniform:0.3:rel", "initial.q=uniform:0.1:abs"]


def spec(n=6, seed=11, controllers=("dual", "ctc"), sets=SHORT):
    _, doc = load_scenario("paper", sets)
    doc["controllers"] = [c for c in doc["controllers"] if c["name"] in controllers]
    return mc.make_spec(doc, seed=seed, n=n, perturb=PERTURB)


def table_text(folder):
    return (folder / "table.csv").read_text()


def test_same_seed_same_table_with_one_and_two_workers(tmp_path):
    s = spec()
    a = mc.run_study(s, tmp_path / "w1", workers=1)
    b = mc.run_study(s, tmp_path / "w2", workers=2)
    assert a == b
    assert table_text(tmp_path / "w1") == table_text(tmp_path / "w2")
    assert len(a) == 12 and [r["controller"] for r in a[:2]] == ["dual", "ctc"]
    # the draws depend on (seed, sample) only: a longer study starts with the same samples
    longer = mc.run_study(spec(n=8), tmp_path / "n8", workers=2)
    assert longer[:12] == a
    # and another seed differs
    other = mc.run_study(spec(seed=12), tmp_path / "s12", workers=1)
    assert other[0]["robot.physical.me"] != a[0]["robot.physical.me"]


def test_perturbations_are_applied_and_controller_models_stay_put(tmp_path):
    s = spec(n=40)
    docs = [s.sample_document(i)[0] for i in range(40)]
    me = np.array([d["robot"]["physical"]["me"] for d in docs])
    assert abs(me.mean() / 3.0 - 1) < 0.1 and 0.1 < me.std() / 3.0 < 0.3
    q0 = np.array([d["initial"]["q"] for d in docs])
    assert np.all(np.abs(q0 - 0.5) <= 0.1) and q0.std() > 0.03
    # every sample's controllers use the nominal arm's 0.7 model, not the perturbed arm's
    models = {json.dumps(d["controllers"][0]["model_params"], sort_keys=True) for d in docs}
    assert len(models) == 1
    assert json.loads(models.pop())["alpha"] == pytest.approx(0.7 * 6.733333333333333)


def test_interrupted_study_resumes_to_the_same_table(tmp_path):
    """Kill a running study (SIGKILL, mid-write if it happens), run the same command again:
    the final table is the one of an uninterrupted run."""
    ref_dir = tmp_path / "ref"
    mc.run_study(spec(n=60, sets=["t_final=20"]), ref_dir, workers=2)
    out = tmp_path / "killed"
    args = [sys.executable, "-m", "dualadapt", "montecarlo", "paper", "--n", "60", "--seed", "11", "--workers", "1",
            "--controllers", "dual,ctc", "--no-figures", "-q", "--out", str(out)]
    for p in PERTURB:
        args += ["--perturb", p]
    args += ["--set", "t_final=20"]
    proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.time() + 120
    while time.time() < deadline:
        if count_rows(out) >= 4:  # at least 2 samples
            break
        if proc.poll() is not None:
            pytest.fail(f"study ended before it could be killed: {proc.stderr.read().decode()}")
        time.sleep(0.01)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not (out / "table.csv").exists(), "the study finished before it was killed"
    done_before = count_rows(out)
    assert done_before % 2 == 0  # a sample's two rows are one transaction: both or neither
    r = subprocess.run(args, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert table_text(out) == table_text(ref_dir)
    assert count_rows(out) == 120 and done_before < 120


def test_dask_local_cluster_gives_the_process_pool_table(tmp_path):
    pytest.importorskip("distributed")
    s = spec(n=4)
    mc.run_study(s, tmp_path / "pool", workers=2)
    pool = mc.DaskPool(local_workers=2)
    try:
        mc.run_study(s, tmp_path / "dask", pool=pool)
    finally:
        pool.close()
    assert table_text(tmp_path / "dask") == table_text(tmp_path / "pool")


def test_sweep_runs_the_grid(tmp_path):
    _, doc = load_scenario("paper", SHORT)
    doc["controllers"] = [c for c in doc["controllers"] if c["name"] == "dual"]
    s = mc.make_spec(doc, vary=["controllers.dual.gains.kd=20,80", "controllers.dual.gains.gamma=0.5,2"])
    assert s.n_samples == 4
    rows = mc.run_study(s, tmp_path / "sweep", workers=2)
    combos = [(json.loads(r["controllers.dual.gains.kd"]), json.loads(r["controllers.dual.gains.gamma"])) for r in rows]
    assert combos == [(20, 0.5), (20, 2), (80, 0.5), (80, 2)]
    errs = {c: float(r["rms_error_second_half_1"]) for c, r in zip(combos, rows)}
    assert errs[(80, 2)] < errs[(20, 2)]  # more feedback, less error
    summary = list(csv.DictReader(open(tmp_path / "sweep" / "summary.csv")))
    assert summary[0]["controller"] == "dual" and int(summary[0]["runs"]) == 4


@pytest.mark.parametrize(
    "perturb, match",
    [
        (["robot.physical.me"], "expected KEY=DIST:SPREAD"),
        (["robot.physical.me=gauss:0.1"], "distribution 'gauss' unknown; allowed: normal, uniform"),
        (["robot.physical.me=normal:-0.1"], "spread must be a finite number > 0"),
        (["robot.physical.me=normal:lots"], "spread 'lots' is not a number"),
        (["robot.physical.me=normal:0.1:relative"], "mode 'relative' unknown; allowed: rel, abs"),
        (["robot.physical.mass=normal:0.1"], "the scenario has no value at 'robot.physical.mass'"),
        (["robot.model=normal:0.1"], "not a number or a list of numbers"),
        (["controllers.dual.gains.kd=normal:0.1"], "perturb the true arm"),
        (["robot.physical.me=normal:0.1", "robot.physical.me=uniform:0.1"], "keys given twice"),
    ],
)
def test_bad_perturbation_specs_are_rejected(perturb, match):
    _, doc = load_scenario("paper", SHORT)
    with pytest.raises(mc.StudyError, match=match.replace("(", r"\(").replace(")", r"\)")):
        mc.make_spec(doc, n=3, perturb=perturb)


def test_cli_bad_specs_exit_2_and_another_study_is_not_mixed_in(tmp_path):
    runner = CliRunner()
    r = runner.invoke(main, ["montecarlo", "paper", "--n", "2", "--perturb", "robot.physical.me=normal:0"])
    assert r.exit_code == 2 and "spread must be a finite number > 0" in r.output
    r = runner.invoke(main, ["sweep", "paper", "--vary", "controllers.dual.gains.kd=-5,5", "--set", "t_final=1"])
    assert r.exit_code == 2 and "sample 0 is not a valid scenario" in r.output and "kd" in r.output
    out = tmp_path / "mc"
    base = ["montecarlo", "paper", "--n", "2", "--controllers", "ctc", "--set", "t_final=1", "--no-figures", "-q",
            "--out", str(out)]
    assert runner.invoke(main, base).exit_code == 0
    r = runner.invoke(main, base[:4] + ["--seed", "5"] + base[4:])
    assert r.exit_code == 2 and "holds another study" in r.output


def test_cli_montecarlo_writes_report_and_figures(tmp_path):
    out = tmp_path / "mc"
    r = CliRunner().invoke(main, ["montecarlo", "paper", "--n", "3", "--controllers", "dual,ctc", "--set", "t_final=1",
                                  "--workers", "1", "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert "median [p5, p95]" in r.output
    assert ({"study.sqlite", "table.csv", "summary.csv", "study.json", "report.html", "figures"}
            <= {p.name for p in out.iterdir()})
    page = (out / "report.html").read_text()
    assert page.count("data:image/png;base64,") == len(list((out / "figures").glob("*.png")))
    assert "robot.physical.me=normal:0.2:rel" in page


def test_a_table_of_another_study_is_refused_for_its_columns(tmp_path):
    """Not "cannot operate on a closed database": the mismatch itself is what the refusal says."""
    from dualadapt.studies.table import StudyTable

    StudyTable(tmp_path, ["sample", "controller", "diverged_at", "a"], numeric=["diverged_at", "a"]).close()
    with pytest.raises(ValueError, match="has other columns than this study"):
        StudyTable(tmp_path, ["sample", "controller", "diverged_at", "b"], numeric=["diverged_at", "b"])


class _InterruptedBegin:
    """A connection whose next ``BEGIN`` runs and then raises KeyboardInterrupt, as Ctrl-C does
    when its signal arrives while SQLite executes it."""

    def __init__(self, db):
        self._db, self.armed = db, True

    def execute(self, sql, *args):
        out = self._db.execute(sql, *args)
        if self.armed and sql.startswith("BEGIN"):
            self.armed = False
            raise KeyboardInterrupt
        return out

    def __getattr__(self, name):
        return getattr(self._db, name)


def test_ctrl_c_as_a_transaction_begins_leaves_none_open(tmp_path):
    """The next transaction (a stopped study releasing its claims) begins; nothing was written."""
    from dualadapt.studies.table import StudyTable

    table = StudyTable(tmp_path, ["sample", "controller", "diverged_at"], numeric=["diverged_at"])
    taken, _ = table.claim([0, 1, 2], 3)
    table._db = _InterruptedBegin(table._db)
    with pytest.raises(KeyboardInterrupt):
        table.add([{"sample": 0, "controller": "ctc", "diverged_at": ""}])
    assert not table._db.in_transaction
    table.release(taken)  # (was "cannot start a transaction within a transaction")
    assert table.rows() == {}
    table.close()


def test_two_commands_opening_one_new_table_at_once_both_get_it(tmp_path):
    """SQLite answers the second of two simultaneous switches of a new file to its write-ahead log
    "database is locked" at once (68 of 300 here before the retry): both opens succeed."""
    import sqlite3
    import threading

    from dualadapt.studies.table import StudyTable

    failed = []
    for k in range(100):
        folder = tmp_path / str(k)
        folder.mkdir()
        start = threading.Barrier(2)

        def one():
            start.wait()
            try:
                StudyTable(folder, ["sample", "controller", "diverged_at"], numeric=["diverged_at"])._db.close()
            except sqlite3.Error as exc:
                failed.append(exc)
        threads = [threading.Thread(target=one) for _ in range(2)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    assert failed == []


def test_two_commands_on_one_folder_run_each_sample_once(tmp_path, monkeypatch):
    """Two studies on one folder at once (here two threads, each its own connection): every sample
    is run by one of them, once, and both end with the whole table."""
    import threading

    s = spec(n=12)
    ref = mc.run_study(s, tmp_path / "ref", workers=1)
    calls = []
    real = mc.run_sample
    monkeypatch.setattr(mc, "run_sample", lambda *a: calls.append(a[1]) or real(*a))
    out = tmp_path / "shared"
    tables = [None, None]

    def one(k):
        tables[k] = mc.run_study(s, out, pool=mc.LocalPool(1))  # (in this thread; no forking)

    threads = [threading.Thread(target=one, args=(k,)) for k in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=300)
    assert tables[0] == tables[1] == ref
    assert sorted(calls) == list(range(12))
    assert count_rows(out) == 24
    mc.run_study(s, out, workers=1)  # a further run runs nothing
    assert sorted(calls) == list(range(12))


def test_two_processes_started_at_once_on_one_folder_share_it(tmp_path):
    """Two `montecarlo` commands started together on one new folder: one makes the folder, the
    other finds the study in it; both end with the whole table, each row once, and the figures
    and report (drawn one after the other)."""
    pytest.importorskip("matplotlib")
    out = tmp_path / "both"
    args = [sys.executable, "-m", "dualadapt", "montecarlo", "paper", "--n", "300", "--controllers", "ctc",
            "--set", "t_final=1", "--workers", "1", "-q", "--out", str(out)]
    procs = [subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for _ in range(2)]
    results = [p.communicate(timeout=300) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], results
    assert count_rows(out) == 300
    rows = list(csv.DictReader(open(out / "table.csv")))
    assert sorted(int(r["sample"]) for r in rows) == list(range(300))
    page = (out / "report.html").read_text()
    assert page.count("data:image/png;base64,") == len(list((out / "figures").glob("*.png"))) > 0


def test_the_claims_of_a_killed_command_are_taken_over(tmp_path):
    """A command killed while it held samples: the next one runs them (its process is gone)."""
    import sqlite3

    s = spec(n=4)
    ref = mc.run_study(s, tmp_path / "ref", workers=1)
    out = tmp_path / "cut"
    mc.run_study(s, out, workers=1, max_new=1)
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()  # a pid that is gone
    db = sqlite3.connect(out / "study.sqlite")
    with db:
        db.execute("INSERT INTO owners VALUES ('gone', ?, ?, ?)",
                   (__import__("socket").gethostname() + " 1", proc.pid, time.time()))
        db.executemany("INSERT INTO claims VALUES (?, 'gone')", [(1,), (2,)])
    db.close()
    assert mc.run_study(s, out, workers=1) == ref
    assert count_rows(out) == 8


def test_controllers_keep_the_nominal_constants(tmp_path):
    """Perturbing m1 changes the plant's known constant e1; the controllers keep the nominal one."""
    _, doc = load_scenario("paper", SHORT)
    s = mc.make_spec(doc, seed=1, n=5, perturb=["robot.physical.m1=normal:0.3:rel"])
    from dualadapt.config import build, validate

    e1 = set()
    for i in range(5):
        sc = build(validate(s.sample_document(i)[0]))
        e1.add(sc.controller("dual").model.e1)
        assert sc.plant.model.e1 != pytest.approx(-7 / 12)
    assert len(e1) == 1 and e1.pop() == pytest.approx(-7 / 12)


def test_sweep_is_a_grid_of_sets(tmp_path):
    """A sweep point equals `run --set` of the same value, model_scale included."""
    from dualadapt.metrics import compute_metrics as metrics_of

    _, doc = load_scenario("paper", SHORT)
    doc["controllers"] = [c for c in doc["controllers"] if c["name"] in ("dual", "ctc")]
    s = mc.make_spec(doc, vary=["robot.physical.me=4.0", "controllers.ctc.model_scale=0.5,0.9"])
    rows = mc.run_study(s, tmp_path / "sw", workers=1)
    sc, _ = load_scenario("paper", SHORT + ["robot.physical.me=4.0", "controllers.ctc.model_scale=0.9"])
    direct = metrics_of(sc.simulate("ctc"))
    row = [r for r in rows if r["controller"] == "ctc" and r["controllers.ctc.model_scale"] == "0.9"][0]
    assert float(row["rms_error_1"]) == direct.joints[0].rms_error


def test_invalid_samples_are_counted_apart(tmp_path):
    _, doc = load_scenario("paper", SHORT)
    doc["controllers"] = doc["controllers"][:1]
    s = mc.make_spec(doc, seed=0, n=30, perturb=["robot.physical.Ie=normal:2.0:rel"])
    rows = mc.run_study(s, tmp_path / "inv", workers=2)
    summary = mc.summarize(rows, 2)[0]
    invalid = sum(r["status"].startswith("invalid sample") for r in rows)
    assert invalid > 0 and summary["invalid"] == invalid and summary["diverged"] == 0
    assert summary["rms_error_1_count"] == 30 - invalid


def test_each_sample_has_its_own_sensor_noise():
    _, doc = load_scenario("paper-realistic", SHORT)
    s = mc.make_spec(doc, seed=3, n=3, perturb=["robot.physical.me=normal:0.1:rel"])
    seeds = {s.sample_document(i)[0]["sensor"]["seed"] for i in range(3)}
    assert len(seeds) == 3 and s.sample_document(1)[0]["sensor"]["seed"] == s.sample_document(1)[0]["sensor"]["seed"]


def test_list_elements_can_be_varied():
    _, doc = load_scenario("paper", SHORT)
    s = mc.make_spec(doc, vary=["initial.q.0=0.1,0.2"])
    assert [s.sample_document(i)[0]["initial"]["q"] for i in range(2)] == [[0.1, 0.5], [0.2, 0.5]]
    p = mc.make_spec(doc, n=2, perturb=["initial.q.1=uniform:0.1:abs"])
    q = p.sample_document(0)[0]["initial"]["q"]
    assert q[0] == 0.5 and q[1] != 0.5


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(perturb=["robot.physical.delta_e=normal:0.1:rel"]), "a relative spread of zero is zero"),
        (dict(vary=["initial.q.5=0.1,0.2"]), "initial.q.5"),
        (dict(perturb=["initial.dq.0.x=uniform:0.1:abs"]), "no value at 'initial.dq.0.x'"),
    ],
)
def test_more_bad_specs(kwargs, match):
    _, doc = load_scenario("paper", SHORT)
    with pytest.raises(mc.StudyError, match=match):
        mc.make_spec(doc, n=2, **kwargs)


def test_workers_keep_freed_memory_for_the_next_run():
    """glibc would return each simulation's records to the system and fault them in again for the
    next run (6 % of a study's wall time); the workers ask it to keep them (Linux/glibc only)."""
    import platform
    import subprocess
    import sys

    code = ("import resource, dualadapt as da\n"
            "from dualadapt.studies.montecarlo import keep_freed_memory\n"
            "import sys\n"
            "applied = keep_freed_memory() if sys.argv[1] == '1' else False\n"
            "sc = da.paper_scenario(controllers=('ctc',))\n"
            "da.compute_metrics(sc.simulate('ctc'))\n"
            "before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt\n"
            "for _ in range(5): da.compute_metrics(sc.simulate('ctc'))\n"
            "print(applied, resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)\n")
    import dualadapt as da

    # compile (or load) the loop here first: a subprocess that compiles grows its heap so much
    # that the records then fit in memory already faulted in, with or without the setting
    da.paper_scenario(t_final=0.01, controllers=("ctc",)).simulate("ctc")
    runs = {}
    for flag in ("0", "1"):
        out = subprocess.run([sys.executable, "-c", code, flag], capture_output=True, text=True, check=True).stdout
        applied, faults = out.split()
        runs[flag] = (applied == "True", int(faults))
    if platform.system() == "Linux" and platform.libc_ver()[0] == "glibc":
        assert runs["1"][0]
        # five runs of 20 s as a study makes them (records of ~3 MB, and the metrics' temporaries):
        # kept, they are not faulted in again
        assert runs["1"][1] < runs["0"][1] / 4, runs
    else:
        assert not runs["1"][0]


def test_one_worker_writes_each_sample_before_running_the_next(tmp_path, monkeypatch):
    """The in-process pool runs a sample when its result is asked for: a study stopped after two
    samples has run two (it used to run them all first, so a kill lost everything)."""
    calls = []
    real = mc.run_sample
    monkeypatch.setattr(mc, "run_sample", lambda *a: calls.append(a[1]) or real(*a))
    out = tmp_path / "study"

    def stop_after_two(done, total):
        if done == 2:
            assert count_rows(out) == 2 * 2  # 2 x 2 rows, on disk
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        mc.run_study(spec(n=6), out, workers=1, progress=stop_after_two)
    assert calls == [0, 1]


def test_overlapping_perturbation_keys_record_their_own_draws():
    """initial.q and then initial.q.0: the initial.q column keeps its own draw."""
    _, doc = load_scenario("paper", SHORT)
    doc["controllers"] = [c for c in doc["controllers"] if c["name"] == "ctc"]
    s = mc.make_spec(doc, seed=3, n=2, perturb=["initial.q=uniform:0.1:abs", "initial.q.0=uniform:0.1:abs"])
    sample, values = s.sample_document(0)
    assert values["initial.q"][0] != values["initial.q.0"]
    assert sample["initial"]["q"][0] == values["initial.q.0"] and sample["initial"]["q"][1] == values["initial.q"][1]


def test_every_built_in_scenarios_own_perturbations_make_valid_samples():
    """A scenario's [montecarlo] list must give arms its events accept (paper-realistic's payload
    event states link 1 as it is: its known constants are not perturbed)."""
    from dualadapt.config import SCENARIOS, load_scenario

    for name in SCENARIOS:
        _, doc = load_scenario(name)
        perturb = (doc.get("montecarlo") or {}).get("perturb")
        if perturb:
            spec = mc.make_spec(doc, seed=0, n=3, perturb=perturb)
            assert spec.n_samples == 3, name


def test_the_table_is_exported_as_parquet_with_the_csvs_values(tmp_path):
    pq = pytest.importorskip("pyarrow.parquet")
    s = spec(n=3)
    mc.run_study(s, tmp_path / "study", workers=1)
    rows = list(csv.DictReader(open(tmp_path / "study" / "table.csv")))
    table = pq.read_table(tmp_path / "study" / "table.parquet").to_pylist()
    assert len(table) == len(rows) == 6
    for a, b in zip(rows, table):
        assert set(a) == set(b)
        assert b["sample"] == int(a["sample"]) and b["controller"] == a["controller"]
        for k, v in a.items():
            if k.startswith("rms_error") or k == "diverged_at":
                assert b[k] == (None if v == "" else float(v)), k


@pytest.mark.parametrize("sets", [SHORT, SHORT + ["control.period=0.002", "sensor.q_noise=1e-4"]],
                         ids=["continuous", "sampled"])
def test_a_samples_rows_are_the_metrics_of_its_full_record(sets):
    """A sample keeps no series (its metrics are taken over every step in the loop): its row holds
    the numbers a full record's metrics give."""
    from dualadapt.config import build, validate
    from dualadapt.metrics import METRIC_NAMES, compute_metrics

    s = spec(n=3, sets=sets)
    rows = {r["controller"]: r for r in mc.run_sample(mc._spec_json(s), 2)}
    sc = build(validate(s.sample_document(2)[0]))
    for c in sc.controllers:
        full = compute_metrics(sc.simulate(c.name, record_every=1))
        for j, jm in enumerate(full.joints):
            for k in METRIC_NAMES:
                want, got = getattr(jm, k), rows[c.name][f"{k}_{j + 1}"]
                if want is None:
                    assert got == "", (c.name, k)
                else:
                    assert float(got) == pytest.approx(want, rel=1e-9, abs=1e-15), (c.name, k, j)
