"""Reading a tuning study's Pareto front: the non-dominated trials (:func:`pareto_front`), the
chosen trade-off (:func:`choose`, the rule in :mod:`dualadapt.tuning`) and ``best.toml``, the
scenario with the chosen gains (:func:`best_document`)."""

from __future__ import annotations

import copy

import numpy as np

from ..config import dumps
from ..studies.perturbations import set_key
from .setup import TuneSetup

__all__ = ["pareto_front", "choose", "best_document"]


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
