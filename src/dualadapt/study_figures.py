"""Figures of a Monte-Carlo study or a sweep: the distribution of the main metrics per
controller, and the tracking error against each perturbed or swept value.  Needs matplotlib;
written with the run's figure settings (:func:`dualadapt.figures.save_figure`: PNG and a
reproducible SVG)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .figures import plt, save_figure
from .montecarlo import StudySpec

__all__ = ["write_study_figures"]


def write_study_figures(out, table: list[dict], spec: StudySpec, n_joints: int) -> dict[str, Path]:
    """Distributions of the main metrics per controller, and each metric against each perturbed
    (or swept) quantity; PNG and SVG in ``out/figures``.  Needs matplotlib."""
    folder = Path(out) / "figures"
    folder.mkdir(parents=True, exist_ok=True)
    names = list(dict.fromkeys(r["controller"] for r in table))
    ok = [r for r in table if r["status"] == "ok"]
    written = {}

    def save(fig, name):
        fig.tight_layout()
        written[name] = save_figure(fig, folder, name)

    metrics = ("rms_error_second_half", "max_error_after_5s", "peak_torque", "torque_variation_per_s")
    for k in metrics:
        fig, axes = plt.subplots(1, n_joints, figsize=(4.0 * n_joints, 3.6), squeeze=False)
        for j, ax in enumerate(axes[0]):
            data = [[float(r[f"{k}_{j + 1}"]) for r in ok if r["controller"] == c and r[f"{k}_{j + 1}"] != ""]
                    for c in names]
            ax.boxplot([d if d else [np.nan] for d in data], tick_labels=names, whis=(5, 95), showfliers=True)
            if k != "torque_variation_per_s" and all(d for d in data) and min(min(d) for d in data) > 0:
                ax.set_yscale("log")
            ax.set_title(f"{k}, joint {j + 1}", fontsize=9)
            ax.grid(alpha=0.3)
            ax.tick_params(axis="x", labelsize=8, rotation=20)
        fig.suptitle(f"{k} over {spec.n_samples} samples (whiskers 5-95 %)", fontsize=10)
        save(fig, f"distribution-{k}")
    for key in spec.columns:
        fig, axes = plt.subplots(1, n_joints, figsize=(4.0 * n_joints, 3.6), squeeze=False)
        for j, ax in enumerate(axes[0]):
            for ci, c in enumerate(names):
                xs, ys = [], []
                for r in ok:
                    if r["controller"] == c and r[f"rms_error_second_half_{j + 1}"] != "":
                        v = json.loads(r[key])
                        xs.append(float(np.mean(v)) if isinstance(v, list) else float(v))
                        ys.append(float(r[f"rms_error_second_half_{j + 1}"]))
                ax.semilogy(xs, ys, "o", ms=3, alpha=0.6, color=f"C{ci}", label=c)
            ax.set_xlabel(key + (" (mean over joints)" if isinstance(json.loads(ok[0][key]), list) else "")
                          if ok else key,
                          fontsize=8)
            ax.set_ylabel(f"RMS e, 2nd half, joint {j + 1} [rad]", fontsize=8)
            ax.grid(alpha=0.3)
        axes[0][0].legend(fontsize=7)
        save(fig, f"against-{key}")
    return written
