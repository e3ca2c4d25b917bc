"""What a tuning study searches and how it scores a trial: the gains and their ranges
(:class:`Gain`), the objectives, the perturbed arms of a robust study, all checked before any
trial runs (:func:`make_setup`), and one trial's score (:meth:`TuneSetup.evaluate`)."""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field

import numpy as np

from ..config import GAINS_USED, ScenarioError, build, validate
from ..config.schema import TuneSpec
from ..controllers.term import term_class
from ..metrics import METRIC_NAMES, compute_metrics
from ..studies.perturbations import set_key

__all__ = ["Gain", "TuneError", "TuneSetup", "make_setup", "tunable_gains", "DEFAULT_OBJECTIVES"]

DEFAULT_OBJECTIVES = ("rms_error_second_half", "rms_torque")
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
        from ..studies import montecarlo as mc
        from ..studies.perturbations import StudyError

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
