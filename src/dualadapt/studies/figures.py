"""Figures of a Monte-Carlo study or a sweep.  Needs matplotlib; written with the run's figure
settings (:func:`dualadapt.report.figures.save_figure`: PNG and a reproducible SVG), each figure a
job of its own, drawn on every core (:func:`dualadapt._forked.run_jobs`).

* A Monte-Carlo study: ``distribution-<metric>``, the distribution of each main metric per
  controller (box plots, whiskers 5-95 %), and ``against-<key>``, the second-half error of every
  sample against each perturbed value.
* A sweep of one key: ``sweep-<metric>``, each main metric against the swept value, a line per
  controller (a controller the key does not change is its one run, dashed).
* A sweep of two keys: ``heatmap-<controller>``, the second-half error over the grid per joint
  for each controller both keys change (the best point boxed); a controller only one key changes
  gets its line against that key (``sweep-<controller>``).
* More keys: ``against-<key>`` as in a Monte-Carlo study.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..report.figures import _colors, plain_log_ticks, plt, save_figure
from .montecarlo import StudySpec
from .sweeps import ControllerSweep, short_keys, sweep_rows

__all__ = ["write_study_figures", "study_figure_jobs", "METRIC_LABELS"]

#: each metric as an axis label: the quantity and its unit
METRIC_LABELS = {
    "rms_error_second_half": r"RMS $e$, second half [rad]",
    "max_error_after_5s": r"$\max\,|e|$, $t > 5$ s [rad]",
    "peak_torque": r"peak $|\tau|$ [N m]",
    "torque_variation_per_s": r"$\sum_k |\tau_{k+1} - \tau_k|\,/\,T$ [N m/s]",
}
_MONTECARLO_METRICS = ("rms_error_second_half", "max_error_after_5s", "peak_torque", "torque_variation_per_s")
_SWEEP_METRICS = ("rms_error_second_half", "max_error_after_5s", "peak_torque")


def write_study_figures(out, table: list[dict], spec: StudySpec, n_joints: int, *,
                        workers: int = 1) -> dict[str, Path]:
    """Distributions of the main metrics per controller, and each metric against each perturbed
    (or swept) quantity; PNG and SVG in ``out/figures``, drawn in up to ``workers`` forked
    processes (the same files either way).  Returns ``{name: png path}``.  Needs matplotlib."""
    from .._forked import run_jobs

    folder = Path(out) / "figures"
    folder.mkdir(parents=True, exist_ok=True)
    jobs = [(f"figure {name}", fn, (folder, *args)) for name, fn, args in study_figure_jobs(table, spec, n_joints)]
    return {p.stem: p for p in run_jobs(jobs, workers)}


def study_figure_jobs(table: list[dict], spec: StudySpec, n_joints: int) -> list[tuple]:
    """``[(name, fn, args)]``: ``fn(folder, *args)`` draws figure ``name`` and returns its PNG."""
    if spec.grid and len(spec.grid) <= 2:
        return _sweep_jobs(table, spec, n_joints)
    names = list(dict.fromkeys(r["controller"] for r in table))
    ok = [r for r in table if r["status"] == "ok"]
    jobs = [(f"distribution-{k}", _distribution, (k, names, ok, spec.n_samples, n_joints))
            for k in _MONTECARLO_METRICS]
    jobs += [(f"against-{key}", _against, (key, names, ok, n_joints)) for key in spec.columns]
    return jobs


def _distribution(folder: Path, k: str, names, ok, n_samples: int, n_joints: int) -> Path:
    fig, axes = plt.subplots(1, n_joints, figsize=(4.0 * n_joints, 3.6), squeeze=False, layout="constrained")
    for j, ax in enumerate(axes[0]):
        data = [[float(r[f"{k}_{j + 1}"]) for r in ok if r["controller"] == c and r[f"{k}_{j + 1}"] != ""]
                for c in names]
        ax.boxplot([d if d else [np.nan] for d in data], tick_labels=names, whis=(5, 95), showfliers=True)
        if k != "torque_variation_per_s" and all(d for d in data) and min(min(d) for d in data) > 0:
            ax.set_yscale("log")
            plain_log_ticks(ax.yaxis)
        ax.set_title(f"joint {j + 1}", fontsize=9)
        ax.set_ylabel(METRIC_LABELS[k], fontsize=8)
        ax.grid(alpha=0.3)
        ax.tick_params(axis="x", labelsize=8, rotation=20)
    fig.suptitle(f"{METRIC_LABELS[k].split(' [')[0]} over {n_samples} samples (boxes 25-75 %, whiskers 5-95 %)",
                 fontsize=10)
    return save_figure(fig, folder, f"distribution-{k}")


def _against(folder: Path, key: str, names, ok, n_joints: int) -> Path:
    fig, axes = plt.subplots(1, n_joints, figsize=(4.0 * n_joints, 3.6), squeeze=False, layout="constrained")
    listed = bool(ok) and isinstance(json.loads(ok[0][key]), list)
    for j, ax in enumerate(axes[0]):
        for ci, c in enumerate(names):
            xs, ys = [], []
            for r in ok:
                if r["controller"] == c and r[f"rms_error_second_half_{j + 1}"] != "":
                    v = json.loads(r[key])
                    xs.append(float(np.mean(v)) if isinstance(v, list) else float(v))
                    ys.append(float(r[f"rms_error_second_half_{j + 1}"]))
            ax.semilogy(xs, ys, "o", ms=3, alpha=0.6, color=f"C{ci}", label=c)
        ax.set_xlabel(key + (" (mean over joints)" if listed else ""), fontsize=8)
        ax.set_ylabel(f"{METRIC_LABELS['rms_error_second_half']}, joint {j + 1}", fontsize=8)
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=7)
    return save_figure(fig, folder, f"against-{key}")


def _axis(ax, values) -> list:
    """x positions of the swept ``values``: the values themselves where they are numbers (a log
    axis where they are positive and span a decade or more), else their order."""
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values):
        if min(values) > 0 and max(values) >= 10 * min(values):
            ax.set_xscale("log")
        return [float(v) for v in values]
    ax.set_xticks(range(len(values)), [str(v) for v in values])
    return list(range(len(values)))


def _metric(row: dict, key: str) -> float:
    return float(row[key]) if row["status"] == "ok" and row[key] != "" else np.nan


def _sweep_jobs(table, spec: StudySpec, n_joints: int) -> list[tuple]:
    sweeps = {cs.controller: cs for cs in sweep_rows(table, spec, n_joints)}
    labels = short_keys(k for k, _ in spec.grid)
    by_sample = {(int(r["sample"]), r["controller"]): r for r in table}
    if len(spec.grid) == 1:
        return [(f"sweep-{metric}", _sweep_metric, (metric, sweeps, by_sample, spec, n_joints, labels))
                for metric in _SWEEP_METRICS]
    jobs = []
    for name, cs in sweeps.items():
        if len(cs.keys) == 2:
            jobs.append((f"heatmap-{name}", _heatmap, (cs, by_sample, spec, n_joints, labels)))
        elif len(cs.keys) == 1:
            jobs.append((f"sweep-{name}", _sweep_one_key, (cs, n_joints, labels, _colors(list(sweeps))[name])))
    return jobs


def _sweep_metric(folder: Path, metric: str, sweeps: dict, by_sample, spec: StudySpec, n_joints: int,
                  labels) -> Path:
    key, values = spec.grid[0]
    colors = _colors(list(sweeps))
    label = METRIC_LABELS[metric]
    fig, axes = plt.subplots(1, n_joints, figsize=(3.6 * n_joints + 1.6, 3.4), squeeze=False, layout="constrained")
    for j, ax in enumerate(axes[0]):
        xs = _axis(ax, list(values))
        for name, cs in sweeps.items():
            ys = [_metric(by_sample[(i, name)], f"{metric}_{j + 1}") for i in range(len(values))]
            if cs.keys:
                ax.plot(xs, ys, "o-", ms=4, color=colors[name], label=name)
                if cs.best is not None:  # its best point, by the mean second-half error
                    ax.plot(xs[cs.best.sample], ys[cs.best.sample], "*", ms=12, mfc="none", color=colors[name])
            else:
                ax.axhline(ys[0], ls="--", lw=1, color=colors[name], label=f"{name} (not changed by {labels[key]})")
        ax.set_xlabel(labels[key], fontsize=8)
        ax.set_ylabel(f"{label}, joint {j + 1}", fontsize=8)
        _log_if_positive(ax)
        ax.grid(alpha=0.3)
    handles, names = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, names, loc="outside right upper", fontsize=7)
    fig.suptitle(f"{label.split(' [')[0]} against {key} (star: each controller's best point)", fontsize=10)
    return save_figure(fig, folder, f"sweep-{metric}")


def _sweep_one_key(folder: Path, cs: ControllerSweep, n_joints: int, labels, color) -> Path:
    key = cs.keys[0]
    fig, axes = plt.subplots(1, n_joints, figsize=(3.6 * n_joints, 3.4), squeeze=False, layout="constrained")
    rows = sorted(cs.rows, key=lambda r: r.sample)  # (the grid's order)
    for j, ax in enumerate(axes[0]):
        xs = _axis(ax, [r.values[key] for r in rows])
        ax.plot(xs, [np.nan if r.rms_second_half[j] is None else r.rms_second_half[j] for r in rows], "o-",
                ms=4, color=color)
        ax.set_xlabel(labels[key], fontsize=8)
        ax.set_ylabel(f"{METRIC_LABELS['rms_error_second_half']}, joint {j + 1}", fontsize=8)
        _log_if_positive(ax)
        ax.grid(alpha=0.3)
    fig.suptitle(f"{cs.controller}: the second-half error against {key} (the other swept key does not change it)",
                 fontsize=9)
    return save_figure(fig, folder, f"sweep-{cs.controller}")


def _heatmap(folder: Path, cs: ControllerSweep, by_sample, spec: StudySpec, n_joints: int, labels) -> Path:
    (k1, v1), (k2, v2) = spec.grid
    fig, axes = plt.subplots(1, n_joints, figsize=(0.9 * len(v2) * n_joints + 2.5, 0.6 * len(v1) + 2.0),
                             squeeze=False, layout="constrained")
    best = cs.best
    for j, ax in enumerate(axes[0]):
        grid = np.array([[_metric(by_sample[(a * len(v2) + b, cs.controller)], f"rms_error_second_half_{j + 1}")
                          for b in range(len(v2))] for a in range(len(v1))])
        shown = np.log10(np.where(grid > 0, grid, np.nan))
        im = ax.imshow(shown, cmap="viridis_r", aspect="auto", origin="lower")
        if grid.size <= 144:
            for a in range(len(v1)):
                for b in range(len(v2)):
                    text = "diverged" if np.isnan(grid[a, b]) else f"{grid[a, b]:.2g}"
                    ax.text(b, a, text, ha="center", va="center", fontsize=7, color="w")
        if best is not None:
            a, b = divmod(best.sample, len(v2))
            ax.add_patch(plt.Rectangle((b - 0.5, a - 0.5), 1, 1, fill=False, ec="red", lw=2))
        ax.set_xticks(range(len(v2)), [str(v) for v in v2], fontsize=7)
        ax.set_yticks(range(len(v1)), [str(v) for v in v1], fontsize=7)
        ax.set_xlabel(labels[k2], fontsize=8)
        ax.set_ylabel(labels[k1], fontsize=8)
        ax.set_title(f"joint {j + 1}", fontsize=9)
        fig.colorbar(im, ax=ax, label=r"$\log_{10}$ RMS $e$, second half [rad]", shrink=0.9)
    fig.suptitle(f"{cs.controller}: the second-half RMS error over the grid (red: the best point, by the mean "
                 f"over the joints)", fontsize=9)
    return save_figure(fig, folder, f"heatmap-{cs.controller}")


def _log_if_positive(ax) -> None:
    ys = np.concatenate([ln.get_ydata() for ln in ax.get_lines()]) if ax.get_lines() else np.array([])
    ys = ys[np.isfinite(ys)]
    if ys.size and ys.min() > 0 and ys.max() >= 10 * ys.min():
        ax.set_yscale("log")
