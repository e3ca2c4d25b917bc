"""Writing a run's results to a folder, all or nothing.

Layout of the folder::

    scenario.txt          the scenario as run (plant, reference, gains, every default)
    metrics.json          {"scenario", "version", "elapsed_s", "controllers": {name: {"joints":
                          [{metric: value, ...}, ...], "status", "diverged_at", "final_params",
                          "true_params"}}}
    metrics.csv           one row per controller and joint
    timeseries/<name>.csv every recorded signal of each controller, columns named

The folder is first written under a hidden temporary name next to it and renamed when complete,
so an interrupted run never leaves a folder that looks finished; an existing folder is replaced
only when asked, and only after the new one is complete.
"""

from __future__ import annotations

import csv
import json
import os
import shutil
import uuid
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from . import __version__
from .metrics import METRIC_NAMES, Metrics, compute_metrics
from .result import SimulationResult
from .scenario import Scenario

__all__ = ["RunSummary", "write_run", "metrics_document", "staged_folder"]


def _recover_interrupted(out: Path) -> None:
    """Finish what a killed :func:`staged_folder` left beside ``out``.

    Replacing a folder takes two renames (``out`` -> hidden ``.old``, the new one -> ``out``) and
    then deleting the ``.old``.  Killed between the renames, ``out`` is missing and the previous
    results sit in the ``.old``: they are put back (the interrupted replacement is rolled back).
    Killed while deleting, the ``.old`` is a leftover of results already replaced: it is removed.
    (``.partial`` folders are left alone: one may be another run's, still being written.)"""
    olds = sorted(out.parent.glob(f".{out.name}.old-*"), key=lambda q: q.stat().st_mtime)
    if not olds:
        return
    if not out.exists():
        os.replace(olds.pop(), out)  # the newest: the last results that were published
    for old in olds:
        shutil.rmtree(old, ignore_errors=True)


@contextmanager
def staged_folder(out: Path, *, overwrite: bool = False):
    """Yield a hidden temporary folder beside ``out``; on success publish it as ``out`` (an
    existing ``out`` is replaced only if ``overwrite``, and only now), on failure remove it.

    A replacement killed half-way by a previous run is repaired first (see
    :func:`_recover_interrupted`): the previous results are never left under a hidden name."""
    out = Path(out)
    if out.parent.is_dir():
        _recover_interrupted(out)
    if out.exists() and not overwrite:
        raise FileExistsError(f"{out} exists; pass overwrite=True to replace it")
    if out.exists() and not out.is_dir():
        raise FileExistsError(f"{out} exists and is not a folder; it is not replaced")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.parent / f".{out.name}.partial-{uuid.uuid4().hex[:8]}"
    tmp.mkdir()
    try:
        yield tmp
        if out.exists():
            old = out.parent / f".{out.name}.old-{uuid.uuid4().hex[:8]}"
            os.replace(out, old)
            os.replace(tmp, out)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


@dataclass(frozen=True)
class RunSummary:
    path: Path
    metrics: dict[str, Metrics]
    table: str


def metrics_document(scenario: Scenario, metrics: dict[str, Metrics], elapsed: float | None = None) -> dict:
    """The ``metrics.json`` document (layout in the module docstring)."""
    return {
        "scenario": scenario.name,
        "version": __version__,
        "elapsed_s": elapsed,
        "controllers": {
            name: {
                "joints": m.to_dict()["joints"],
                "status": m.status,
                "diverged_at": m.diverged_at,
                "final_params": m.final_params,
                "true_params": m.true_params,
            }
            for name, m in metrics.items()
        },
    }


def _table(metrics: dict[str, Metrics]) -> str:
    short = {
        "rms_error": "RMS e", "rms_error_second_half": "RMS e 2nd half", "max_error_after_5s": "max|e| t>5",
        "settling_time": "settle [s]", "rms_velocity_error": "RMS de", "rms_torque": "RMS tau",
        "peak_torque": "peak tau", "torque_variation_per_s": "TV(tau)/s",
    }
    head = f"{'controller':<11} {'joint':>5} " + " ".join(f"{short[k]:>14}" for k in METRIC_NAMES) + "  status"
    lines = [head, "-" * len(head)]
    for name, m in metrics.items():
        for i, j in enumerate(m.joints):
            vals = [getattr(j, k) for k in METRIC_NAMES]
            cells = " ".join(f"{'-' if v is None else f'{v:.4g}':>14}" for v in vals)
            status = m.status + (f" at t = {m.diverged_at:.4g} s" if m.diverged_at is not None else "")
            lines.append(f"{name:<11} {i + 1:>5} {cells}  {status}")
    return "\n".join(lines)


def write_run(out, scenario: Scenario, results: dict[str, SimulationResult], *, elapsed: float | None = None,
              overwrite: bool = False, extra_writers=()) -> RunSummary:
    """Write ``results`` of ``scenario`` into the folder ``out`` (layout in the module docstring).

    ``extra_writers`` are callables ``f(tmp_folder, scenario, results, metrics)`` that add files
    (figures, a report) before the folder is published.
    """
    out = Path(out)
    metrics = {name: compute_metrics(r) for name, r in results.items()}
    with staged_folder(out, overwrite=overwrite) as tmp:
        (tmp / "scenario.txt").write_text(scenario.describe() + "\n")
        doc = metrics_document(scenario, metrics, elapsed)
        (tmp / "metrics.json").write_text(json.dumps(doc, indent=2) + "\n")
        with open(tmp / "metrics.csv", "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["controller", "joint", *METRIC_NAMES, "status", "diverged_at"])
            for name, m in metrics.items():
                for i, j in enumerate(m.joints):
                    w.writerow([name, i + 1, *("" if getattr(j, k) is None else repr(getattr(j, k)) for k in METRIC_NAMES),
                                m.status, "" if m.diverged_at is None else repr(m.diverged_at)])
        (tmp / "timeseries").mkdir()
        for name, r in results.items():
            r.to_csv(tmp / "timeseries" / f"{name}.csv")
        for writer in extra_writers:
            writer(tmp, scenario, results, metrics)
    return RunSummary(out, metrics, _table(metrics))
