"""The Optuna study of a tuning run (:func:`run_tuning`): its SQLite storage, resumed where a
killed run stopped; the trials run in forked worker processes or on a Dask pool, until the asked
number has finished; then the outputs (:mod:`~dualadapt.tuning.report`)."""

from __future__ import annotations

import errno
import json
import logging
import multiprocessing as mp
import os
import signal
import sys
import time
from pathlib import Path

import numpy as np

from ..report.output import disk_full, folder_lock
from .setup import TuneError, TuneSetup

__all__ = ["run_tuning", "STUDY_NAME"]

STUDY_NAME = "dualadapt-tune"


def _storage(out: Path):
    """The study's SQLite storage, its transactions made ``BEGIN IMMEDIATE``.

    Optuna claims a queued trial by reading it as waiting and then marking it running; SQLite
    ignores the row lock Optuna asks for, so two workers could both claim one trial (and the second
    to finish it fails).  Taking the write lock when a transaction begins makes the claim atomic."""
    import optuna
    from sqlalchemy import event

    storage = optuna.storages.RDBStorage(f"sqlite:///{out / 'study.db'}",
                                         engine_kwargs={"connect_args": {"timeout": 60}})

    @event.listens_for(storage.engine, "connect")
    def _no_implicit_begin(dbapi_connection, _record):
        dbapi_connection.isolation_level = None  # (the driver's own deferred BEGIN off)

    @event.listens_for(storage.engine, "begin")
    def _begin_immediate(connection):
        connection.exec_driver_sql("BEGIN IMMEDIATE")

    storage.engine.dispose()  # (connections opened before the listeners)
    return storage


def _sampler(setup: TuneSetup, seed: int):
    import optuna

    # (a trial's constraint, set by the objective, tells TPE which trials are feasible)
    return optuna.samplers.TPESampler(seed=seed, multivariate=True, n_startup_trials=20)


def _objective(setup: TuneSetup, n_trials: int):
    import optuna

    def objective(trial):
        # the first n_trials trials (by number) that finish are the study: one started beyond them
        # by a parallel worker stops, before it draws its gains (so the count is exact)
        states = (optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.RUNNING)
        ahead = [t for t in trial.study.get_trials(deepcopy=False, states=states) if t.number < trial.number]
        if len(ahead) >= n_trials:
            trial.study.stop()
            raise optuna.TrialPruned("the study has its trials")
        trial.set_user_attr("owner", _OWNER)  # (a trial of a live command is not requeued by another)
        values = {g.name: trial.suggest_float(g.name, g.low, g.high, log=g.log) for g in setup.gains}
        r = setup.evaluate(values)
        trial.set_constraint("feasible", 0.0 if r["feasible"] else 1.0)
        trial.set_user_attr("feasible", r["feasible"])
        trial.set_user_attr("why", r["why"])
        trial.set_user_attr("joints", r["joints"])
        trial.set_user_attr("nominal", r["nominal"])
        return r["values"]

    return objective


def _worker_seed(seed: int, worker: int, existing: int) -> int:
    """The sampler's seed of one worker starting on a study of ``existing`` trials: a resumed study
    (or another worker) must not replay the random start-up points it has already tried."""
    return int(np.random.SeedSequence([seed, worker, existing]).generate_state(1)[0])


def _worker(out: Path, setup: TuneSetup, n_trials: int, seed: int, worker: int = 0) -> None:
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.load_study(study_name=STUDY_NAME, storage=_storage(out))
    study.sampler = _sampler(setup, _worker_seed(seed, worker, len(study.get_trials(deepcopy=False))))
    if len(study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,))) >= n_trials:
        return
    study.optimize(_objective(setup, n_trials), callbacks=[_stop_at(n_trials)])


def _stop_at(n_trials: int):
    """Stop once the finished trials and those other workers are running make ``n_trials`` (so
    that parallel workers do not overshoot)."""
    import optuna

    return optuna.study.MaxTrialsCallback(n_trials, states=(optuna.trial.TrialState.COMPLETE,
                                                            optuna.trial.TrialState.RUNNING))


#: the command whose trials these are: the process that opened the study (its workers are forked)
_OWNER = os.getpid()


def _alive(pid) -> bool:
    try:
        os.kill(int(pid), 0)
    except (OSError, ValueError, TypeError):
        return False
    return True


def _marker(out: Path, pid: int) -> Path:
    """The file that says command ``pid`` is at work on the study in ``out`` (while it runs)."""
    return out / f".tune-command-{pid}"


def _others_at_work(out: Path) -> bool:
    """Whether another live command works on the study (its marker there; dead ones' removed)."""
    live = False
    for path in out.glob(".tune-command-*"):
        pid = path.name.rsplit("-", 1)[-1]
        if pid == str(_OWNER):
            continue
        if _alive(pid):
            live = True
        else:
            path.unlink(missing_ok=True)
    return live


def _open_study(out: Path, setup: TuneSetup, seed: int):
    """Create the study, or reopen it for the same definition; unfinished trials of a killed run
    are marked failed and queued again (once).  Another command at work on the same folder is
    joined: its running trials are left to it, and the trials are shared until there are enough."""
    import optuna
    from sqlalchemy.exc import DatabaseError

    global _OWNER
    _OWNER = os.getpid()
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    definition = json.dumps(setup.definition(), sort_keys=True)
    try:
        with folder_lock(out):  # (two commands starting at once: one creates the study, the other opens it)
            storage = _storage(out)
            study = optuna.create_study(study_name=STUDY_NAME, storage=storage, load_if_exists=True,
                                        directions=["minimize"] * len(setup.objectives),
                                        sampler=_sampler(setup, seed))
            _requeue_unfinished(out, study, storage, setup)
            _marker(out, _OWNER).touch()
    except DatabaseError as exc:  # (not a database, or one of another program: nothing was changed)
        reason = str(getattr(exc, "orig", exc))
        if disk_full(exc):
            raise OSError(errno.ENOSPC, f"the disk of {out} is full ({reason})") from None
        raise TuneError(f"{out / 'study.db'} is not a study this command can open ({reason}); "
                        "move it away, or choose another --out") from None
    held = study.user_attrs.get("definition")
    if held is None:
        study.set_user_attr("definition", definition)
        study.enqueue_trial({g.name: g.default_value for g in setup.gains}, user_attrs={"default": True})
    elif held != definition:
        _marker(out, _OWNER).unlink(missing_ok=True)
        raise TuneError(f"{out} holds a study of another scenario, controller or search space; choose another "
                        f"--out")
    return study


def _requeue_unfinished(out: Path, study, storage, setup: TuneSetup) -> None:
    """Mark failed, and queue again once, the running trials no live command holds: a trial is held
    by the command it names as its owner, or, not yet signed (asked a moment ago), by any other
    command at work on the folder."""
    import optuna

    others = _others_at_work(out)
    for t in study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.RUNNING,)):
        owner = t.user_attrs.get("owner")
        if _alive(owner) or (owner is None and others):
            continue  # (another command's, at work)
        storage.set_trial_state_values(t._trial_id, optuna.trial.TrialState.FAIL)
        if set(t.params) == {g.name for g in setup.gains}:  # (one killed before it drew its gains never ran)
            study.enqueue_trial(t.params, user_attrs={"default": bool(t.user_attrs.get("default")),
                                                      "rerun_of": t.number})


def _evaluate(setup: TuneSetup, values: dict) -> dict:
    """One trial's score (runs on a pool's worker)."""
    return setup.evaluate(values)


def _run_on_pool(study, setup: TuneSetup, trials: int, pool, width: int, seed: int, progress=None) -> None:
    """Ask-and-tell over a pool (a Dask cluster): ``width`` trials at a time asked here, scored on
    the pool, told back; the asked trials are the study's, so a killed run resumes like any."""
    import optuna

    done = optuna.trial.TrialState.COMPLETE
    study.sampler = _sampler(setup, _worker_seed(seed, 0, len(study.get_trials(deepcopy=False))))
    while True:
        left = trials - len(study.get_trials(deepcopy=False, states=(done,)))
        if left <= 0:
            return
        batch = []
        for _ in range(min(width, left)):
            t = study.ask()
            values = {g.name: t.suggest_float(g.name, g.low, g.high, log=g.log) for g in setup.gains}
            batch.append((t, pool.submit(_evaluate, setup, values)))
        by_future = {id(f): t for t, f in batch}
        for fut in pool.as_completed([f for _, f in batch]):
            t, r = by_future[id(fut)], fut.result()
            t.set_constraint("feasible", 0.0 if r["feasible"] else 1.0)
            for k in ("feasible", "why", "joints", "nominal"):
                t.set_user_attr(k, r[k])
            study.tell(t, r["values"])
            if progress:
                progress(_progress_line(study, trials, setup))


def run_tuning(out, setup: TuneSetup, *, trials: int, workers: int = 1, seed: int = 0, progress=None,
               original: dict | None = None, pool=None) -> dict:
    """Run (or resume) the study in ``out`` until ``trials`` trials have finished, then write the
    outputs (``best.toml`` from the scenario document ``original``, every controller kept; default
    the tuned one alone); returns the summary (``tune.json``).  With ``pool`` (a
    :class:`~dualadapt.studies.pools.DaskPool`) the trials run on it, ``workers`` at a time.  A
    full disk raises OSError (ENOSPC), the trials finished kept."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    study = _open_study(out, setup, seed)
    try:
        try:
            _run_trials(out, study, setup, trials=trials, workers=workers, seed=seed, progress=progress, pool=pool)
        except Exception as exc:
            if disk_full(exc):
                raise _DiskFull(out) from None
            raise
        from .report import write_outputs

        with folder_lock(out):  # (two commands ending on one folder write one after the other)
            return write_outputs(out, setup, study, original=original)
    finally:
        _marker(out, _OWNER).unlink(missing_ok=True)


#: a tuning worker's exit status where the study's disk is full (ENOSPC)
_EXIT_DISK_FULL = 28


def _end_on_disk_full(record: logging.LogRecord) -> bool:
    """A worker's log filter: a record of a full disk ends the worker (its parent says it once)."""
    if record.exc_info and disk_full(record.exc_info[1]):
        os._exit(_EXIT_DISK_FULL)
    return True


def _DiskFull(out: Path) -> OSError:  # noqa: N802 - builds the exception, as a class would
    return OSError(errno.ENOSPC, "the disk is full; the trials finished are kept in study.db: free some space and "
                                 "run the same command again to go on", str(out))


def _run_trials(out: Path, study, setup: TuneSetup, *, trials: int, workers: int, seed: int, progress, pool) -> None:
    import optuna

    done = optuna.trial.TrialState.COMPLETE
    workers = max(1, min(int(workers), trials))
    if pool is not None:
        _run_on_pool(study, setup, trials, pool, workers, seed, progress)
    elif workers == 1 or not sys.platform.startswith("linux"):
        if len(study.get_trials(deepcopy=False, states=(done,))) < trials:
            existing = len(study.get_trials(deepcopy=False))
            study.sampler = _sampler(setup, _worker_seed(seed, 0, existing))
            report = [] if progress is None else [lambda s, t: progress(_progress_line(s, trials, setup))]
            study.optimize(_objective(setup, trials), callbacks=[_stop_at(trials)] + report)
    else:
        ctx = mp.get_context("fork")
        procs = [ctx.Process(target=_worker_main, args=(out, setup, trials, seed, k), daemon=True)
                 for k in range(workers)]
        # SIGINT held while forking: a Ctrl-C then reaches the parent once the workers ignore it
        signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
        try:
            for p in procs:
                p.start()
        finally:
            signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
        try:
            last = ""
            while any(p.is_alive() for p in procs):
                time.sleep(0.5)
                if progress:
                    line = _progress_line(study, trials, setup)
                    if line != last:
                        progress(line)
                        last = line
        finally:
            for p in procs:
                if p.is_alive():
                    p.terminate()
                p.join()
        failed = [p.exitcode for p in procs if p.exitcode not in (0, None)]
        if failed and all(code == _EXIT_DISK_FULL for code in failed):
            raise _DiskFull(out)
        if failed:
            raise RuntimeError(f"a tuning worker failed (exit {failed[0]}); rerun the command to resume the study")


def _worker_main(out, setup, trials, seed, worker):
    from .._forked import _die_with_parent

    # Ctrl-C reaches the whole process group: the parent alone answers it (it stops the workers
    # and says "interrupted"), so no worker prints a traceback of its own (SIGINT is held from
    # the fork until here); the parent stops a worker with SIGTERM, which ends it at once (not
    # the command's own handler, inherited through the fork, which raises SystemExit)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
    _die_with_parent(os.getppid())
    for handler in logging.getLogger("optuna").handlers:  # (before Optuna logs it with its traceback)
        handler.addFilter(_end_on_disk_full)
    try:
        _worker(out, setup, trials, seed, worker)
    except Exception as exc:
        if disk_full(exc):  # (said once, by the parent, from this exit status)
            os._exit(_EXIT_DISK_FULL)
        raise


def _progress_line(study, trials: int, setup: TuneSetup) -> str:
    import optuna

    got = [t for t in study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,))
           if t.user_attrs.get("feasible")]
    n = len(study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,)))
    width = 30
    bar = "#" * int(width * min(n, trials) / trials)
    best = ", ".join(f"{o} {min(t.values[i] for t in got):.3g}" for i, o in enumerate(setup.objectives)) if got \
        else "no feasible trial yet"
    return f"[{bar:<{width}}] {n}/{trials} trials; best so far: {best}"
