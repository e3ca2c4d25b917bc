r"""Gains that are tuned, not guessed: a multi-objective Optuna study over one controller's gains
(``dualadapt tune``; ``pip install 'dualadapt[tune]'``).

Every gain of the controller is searched, log-uniformly from a tenth to ten times its value in the
scenario (a vector or matrix gain by a factor on it), unless the scenario's ``[tune]`` table gives a
range.  A trial runs the scenario with the trial's gains and scores each objective, a metric of
:mod:`dualadapt.metrics` taken on its worst joint (by default the second-half RMS error and the
RMS torque).  With ``robust = M`` it runs the scenario and ``M`` Monte-Carlo perturbations of its
arm (the scenario's ``[montecarlo]`` perturbations, fixed for the whole study) and scores each
objective by a quantile (90 %) of the ``M + 1`` runs.  A trial is infeasible (Optuna's constraints)
if a run diverges or its torque reaches the actuator's limit.

The study lives in ``DIR/study.db`` (Optuna's RDB storage on SQLite; ``optuna-dashboard
sqlite:///DIR/study.db`` opens it).  Running the same command again resumes it: a trial that a
killed run left unfinished is run again once, and the study stops at the asked number of finished
trials.  The default gains are the first trial, so the front can be read against them.

The chosen trade-off (``best.toml``): among the feasible points of the Pareto front that beat the
default gains on every joint of every objective, the one with the largest geometric-mean
improvement over them; where no point does, the front's point nearest the ideal one (the least sum
of the objectives' logarithms, each relative to its best on the front), and the outputs say so.
"""

from __future__ import annotations

import copy
import json
import math
import multiprocessing as mp
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .config import GAINS_USED, ScenarioError, build, dumps, validate
from .config.schema import TuneSpec
from .controllers.term import term_class
from .metrics import METRIC_NAMES, compute_metrics
from .perturbations import set_key

__all__ = ["Gain", "TuneError", "TuneSetup", "make_setup", "run_tuning", "pareto_front", "choose", "DEFAULT_OBJECTIVES"]

DEFAULT_OBJECTIVES = ("rms_error_second_half", "rms_torque")
STUDY_NAME = "dualadapt-tune"
#: a diverged run's objective value (infeasible trials still need a number)
_PENALTY = 1e6


class TuneError(ValueError):
    """Bad tuning input (a gain name, a range, an objective) or a folder holding another study."""


@dataclass(frozen=True)
class Gain:
    """One searched gain: ``name`` (relative to the controller, e.g. ``gains.kd``), its range and
    its value in the scenario; ``factor`` means the trial value multiplies ``default`` (a vector
    or matrix gain)."""

    name: str
    low: float
    high: float
    default: object
    factor: bool = False
    log: bool = True

    @property
    def default_value(self) -> float:
        return 1.0 if self.factor else float(self.default)

    def apply(self, value: float):
        return (np.asarray(self.default, dtype=float) * value).tolist() if self.factor else float(value)


@dataclass(frozen=True)
class TuneSetup:
    """What a study searches and how it scores a trial (everything a worker needs)."""

    document: dict  # the resolved scenario, with the tuned controller only
    controller: str
    gains: tuple[Gain, ...]
    objectives: tuple[str, ...] = DEFAULT_OBJECTIVES
    robust: int = 0
    quantile: float = 0.9
    samples: tuple = field(default=(), repr=False)  # the M perturbed documents

    def definition(self) -> dict:
        """What identifies the study (a resumed study must have the same)."""
        return {"document": self.document, "controller": self.controller,
                "gains": [[g.name, g.low, g.high, g.factor] for g in self.gains],
                "objectives": list(self.objectives), "robust": self.robust, "quantile": self.quantile}

    def documents(self) -> list[dict]:
        return [self.document] + list(self.samples)

    def trial_document(self, doc: dict, values: dict) -> dict:
        for g in self.gains:
            doc = set_key(doc, f"controllers.{self.controller}.{g.name}", g.apply(values[g.name]))
        return doc

    def evaluate(self, values: dict) -> dict:
        """Score the gains ``values`` (by gain name): per objective its worst-joint value (the
        quantile over the runs when robust), the per-joint values, and whether it is feasible (no
        run diverged or reached the actuator's limit; a run that reached it is still scored)."""
        per_run, nominal, why = [], None, ""
        for i, doc in enumerate(self.documents()):
            where = f" (perturbed arm {i})" if i else ""
            try:
                sc = build(validate(self.trial_document(doc, values), "trial"))
            except ScenarioError as exc:
                return self._infeasible(f"invalid gains: {exc}".splitlines()[0], None)
            res = sc.simulate(self.controller)
            if not res.ok:
                return self._infeasible(f"diverged at t = {res.t[-1]:.3g} s{where}", nominal)
            m = compute_metrics(res)
            joints = {k: [getattr(j, k) for j in m.joints] for k in self.objectives}
            limit = sc.plant.actuator.limits(sc.plant.n_joints) if sc.plant.actuator is not None else None
            if not why and limit is not None and np.any(np.array([j.peak_torque for j in m.joints])
                                                        >= limit * (1 - 1e-9)):
                why = f"the torque reaches the actuator's limit{where}"
            per_run.append(joints)
            if i == 0:
                nominal = joints
        q = self.quantile if self.robust else 1.0
        joints = {k: np.quantile(np.array([r[k] for r in per_run], dtype=float), q, axis=0).tolist()
                  for k in self.objectives}
        return {"values": [max(joints[k]) for k in self.objectives], "feasible": not why, "why": why,
                "joints": joints, "nominal": nominal}

    def _infeasible(self, why: str, nominal) -> dict:
        return {"values": [_PENALTY] * len(self.objectives), "feasible": False, "why": why, "joints": None,
                "nominal": nominal}


def tunable_gains(controller_doc: dict) -> list[tuple[str, object]]:
    """``(name, value)`` of every gain of a resolved controller entry, in order."""
    if controller_doc.get("kind") is not None:
        gains = controller_doc.get("gains") or {}
        return [(f"gains.{k}", gains[k]) for k in GAINS_USED[controller_doc["kind"]] if k in gains]
    out = [("lam", controller_doc.get("lam", 5.0))]
    for entry in controller_doc.get("terms") or ():
        cls = term_class(entry["kind"])
        for k in cls.tunable:
            if entry.get(k) is not None:
                out.append((f"terms.{entry['kind']}.{k}", entry[k]))
    return out


def _positive_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v > 0


def make_setup(document: dict, controller: str, *, robust: int = 0, objectives=None, quantile=None,
               seed: int = 0) -> TuneSetup:
    """Check everything before any trial runs; raises :class:`TuneError` naming what is wrong."""
    names = [c["name"] for c in document["controllers"]]
    if controller not in names:
        raise TuneError(f"--controller {controller!r}: the scenario has {', '.join(names)}")
    doc = copy.deepcopy(document)
    doc["controllers"] = [c for c in doc["controllers"] if c["name"] == controller]
    tune = TuneSpec(**(doc.pop("tune", None) or {}))
    objectives = tuple(objectives or tune.objectives or DEFAULT_OBJECTIVES)
    bad = [o for o in objectives if o not in METRIC_NAMES]
    if bad:
        raise TuneError(f"objective {bad[0]!r} is not a metric; the metrics are {', '.join(METRIC_NAMES)}")
    if len(set(objectives)) != len(objectives):
        raise TuneError(f"objectives given twice: {list(objectives)}")
    found = dict(tunable_gains(doc["controllers"][0]))
    unknown = sorted(set(tune.ranges) - set(found))
    if unknown:
        raise TuneError(f"[tune] ranges: {unknown} are not gains of controller {controller!r}; its gains are "
                        f"{', '.join(found)}")
    gains = []
    for name, value in found.items():
        arr = np.asarray(value, dtype=float)
        factor = arr.ndim > 0
        given = tune.ranges.get(name)
        if given is not None:
            if len(given) != 2 or not all(map(_positive_number, given)) or not given[0] < given[1]:
                raise TuneError(f"[tune] ranges.{name} = {given}: need [low, high] with 0 < low < high")
            low, high = float(given[0]), float(given[1])
        elif factor and np.all(arr > 0) or not factor and float(arr) > 0:
            low, high = (0.1, 10.0) if factor else (float(arr) / 10.0, float(arr) * 10.0)
        else:
            continue  # a zero (or off-diagonal) gain is left as it is unless given a range
        gains.append(Gain(name, low, high, value if factor else float(arr), factor=factor))
    if not gains:
        raise TuneError(f"controller {controller!r} has no gain to tune")
    samples = ()
    if robust:
        from . import montecarlo as mc
        from .perturbations import StudyError

        perturb = (document.get("montecarlo") or {}).get("perturb") or []
        if not perturb:
            raise TuneError("--robust needs the scenario's [montecarlo] perturb list (the arms to score on)")
        try:
            spec = mc.make_spec(doc, seed=seed, n=int(robust), perturb=perturb)
        except StudyError as exc:
            raise TuneError(str(exc)) from None
        samples = tuple(spec.sample_document(i)[0] for i in range(int(robust)))
        doc = spec.document  # (the controllers' models pinned to the unperturbed arm)
    q = float(quantile if quantile is not None else (tune.quantile or 0.9))
    setup = TuneSetup(doc, controller, tuple(gains), objectives, int(robust), q, samples)
    try:
        build(validate(setup.trial_document(doc, {g.name: g.default_value for g in gains}), "scenario"))
    except ScenarioError as exc:
        raise TuneError(str(exc)) from None
    return setup


# -- the study ----------------------------------------------------------------------------------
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


def _open_study(out: Path, setup: TuneSetup, seed: int):
    """Create the study, or reopen it for the same definition; unfinished trials of a killed run
    are marked failed and queued again (once)."""
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    storage = _storage(out)
    definition = json.dumps(setup.definition(), sort_keys=True)
    study = optuna.create_study(study_name=STUDY_NAME, storage=storage, load_if_exists=True,
                                directions=["minimize"] * len(setup.objectives), sampler=_sampler(setup, seed))
    held = study.user_attrs.get("definition")
    if held is None:
        study.set_user_attr("definition", definition)
        study.enqueue_trial({g.name: g.default_value for g in setup.gains}, user_attrs={"default": True})
    elif held != definition:
        raise TuneError(f"{out} holds a study of another scenario, controller or search space; choose another "
                        f"--out")
    for t in study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.RUNNING,)):
        storage.set_trial_state_values(t._trial_id, optuna.trial.TrialState.FAIL)
        if set(t.params) == {g.name for g in setup.gains}:  # (one killed before it drew its gains never ran)
            study.enqueue_trial(t.params, user_attrs={"default": bool(t.user_attrs.get("default")),
                                                      "rerun_of": t.number})
    return study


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
    :class:`~dualadapt.pools.DaskPool`) the trials run on it, ``workers`` at a time."""
    import optuna

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    study = _open_study(out, setup, seed)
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
        for p in procs:
            p.start()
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
        if failed:
            raise RuntimeError(f"a tuning worker failed (exit {failed[0]}); rerun the command to resume the study")
    from .tuning_report import write_outputs

    return write_outputs(out, setup, study, original=original)


def _worker_main(out, setup, trials, seed, worker):
    from ._forked import _die_with_parent

    _die_with_parent(os.getppid())
    _worker(out, setup, trials, seed, worker)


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


# -- reading the front --------------------------------------------------------------------------
def pareto_front(points: np.ndarray) -> np.ndarray:
    """Indices of the non-dominated rows of ``points`` (minimised), in row order."""
    keep = []
    for i, p in enumerate(points):
        dominated = np.any(np.all(points <= p, axis=1) & np.any(points < p, axis=1))
        if not dominated:
            keep.append(i)
    return np.array(keep, dtype=int)


def _beats(joints: dict, reference: dict) -> bool:
    return all(np.all(np.asarray(joints[k]) < np.asarray(reference[k])) for k in reference)


def choose(rows: list[dict], default: dict | None) -> tuple[int, str]:
    """The chosen row among feasible ``rows`` (each with ``values`` and per-joint ``joints``) and
    the rule that chose it (module docstring)."""
    values = np.array([r["values"] for r in rows], dtype=float)
    front = pareto_front(values)
    if default is not None:
        better = [i for i in front if _beats(rows[i]["joints"], default["joints"])]
        if better:
            gain = [np.sum(np.log(values[i] / np.asarray(default["values"]))) for i in better]
            return int(better[int(np.argmin(gain))]), ("the point of the Pareto front that beats the default gains on "
                                                       "every joint of every objective with the largest geometric-mean "
                                                       "improvement")
    best = values[front].min(axis=0)
    score = [np.sum(np.log(values[i] / best)) for i in front]
    return int(front[int(np.argmin(score))]), ("no point of the front beats the default gains on every joint of every "
                                               "objective; the front's point nearest the ideal point (least sum of "
                                               "log(objective / best on the front))")


def best_document(setup: TuneSetup, document: dict, params: dict) -> str:
    """``best.toml``: the scenario (every controller) with the tuned controller's gains set."""
    doc = copy.deepcopy(document)
    doc.pop("tune", None)
    for g in setup.gains:
        doc = set_key(doc, f"controllers.{setup.controller}.{g.name}", g.apply(params[g.name]))
    return dumps(doc)

