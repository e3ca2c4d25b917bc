"""What ``dualadapt identify`` writes to its folder.

- ``identified.json``: the identification (:meth:`~.fit.Identification.as_json`);
- ``residuals.csv``: per joint and fit, the residual RMS (N m) on the fitted and held-out part;
- ``identified.toml``: the consistent fit as a scenario fragment (a controller's
  ``model_params`` and a ``[friction]`` table);
- ``identified.urdf``: the robot's URDF with the consistent fit's inertials, and
  ``identified.xml``, the MJCF of the MuJoCo plant with them (with the mujoco extra)
  (:mod:`.robot_files`);
- ``torque.png``: measured against predicted torque per joint over the held-out part;
- ``report.html``: the table and the figure on one page.

``dualadapt replay`` writes ``replay.json`` (:meth:`~.replay.Replay.as_json`), ``residuals.csv``
(the online estimate and the batch consistent fit) and ``replay.png`` (the prediction error and
the first friction coefficient of every joint against time).

A folder is written whole or not at all (:func:`~dualadapt.report.output.staged_folder`).
"""

from __future__ import annotations

import html
import json
from pathlib import Path

import numpy as np

from .fit import FITS, Identification

__all__ = ["write_identification", "residual_table", "write_replay", "replay_table"]

_LABEL = {"urdf": "robot's own (URDF)", "unconstrained": "unconstrained", "consistent": "consistent"}


def residual_table(ident: Identification) -> str:
    """A plain-text table of residual RMS per joint (fitted / held-out) for every fit."""
    head = f"{'joint':<18}" + "".join(f"{_LABEL[k]:>26}" for k in FITS)
    lines = [head, f"{'':<18}" + "".join(f"{'fitted  held-out':>26}" for _ in FITS)]
    for j, name in enumerate(ident.joints):
        row = f"{name:<18}"
        for k in FITS:
            f = ident.fits[k]
            row += f"{f.residual_fitted[j]:>17.4f}{f.residual_held_out[j]:>9.4f}"
        lines.append(row)
    phys = "  ".join(f"{_LABEL[k]}: {ident.fits[k].nonphysical.size}" for k in FITS)
    lines.append(f"non-physical bodies (pseudo-inertia not positive semi-definite)  {phys}")
    return "\n".join(lines)


def _fragment(ident: Identification) -> str:
    import tomli_w

    fit = ident.fits["consistent"]
    params = {name: float(v) for name, v in zip(ident.param_names, fit.inertial)}
    fr = dict(fit.friction)
    if fr["model"] == "viscous_coulomb":
        friction = {"model": "viscous_coulomb", "viscous": fr["viscous"], "coulomb": fr["coulomb"]}
        note = ("# the constant torque offsets the fit found (N m, not a friction: a sensor's bias):\n# "
                + ", ".join(f"{v:.4g}" for v in fr["offset"]) + "\n")
    else:
        friction = {"model": "sigmoid", "amplitude": fr["amplitude"], "steepness": fr["steepness"],
                    "offset": fr["offset"]}
        note = ""
    body = tomli_w.dumps({"friction": friction, "controllers": [{"name": "identified", "kind": "dual",
                                                                 "model_params": params}]})
    return (f"# {ident.robot} identified from {ident.signals.n_samples} samples (dualadapt identify), the "
            f"physically consistent fit.\n# Merge into a scenario of the same robot: [friction] as the plant's "
            f"friction, model_params in any controller's table.\n" + note + body)


def _figure(ident: Identification, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sig = ident.signals
    n = len(ident.joints)
    held = slice(ident.n_fitted, None)
    t = sig.t[held]
    fig, axes = plt.subplots(n, 1, figsize=(9, 1.7 * n + 0.8), sharex=True, squeeze=False)
    styles = {"urdf": ("tab:gray", "--"), "unconstrained": ("tab:orange", "-"), "consistent": ("tab:blue", "-")}
    for j, ax in enumerate(axes[:, 0]):
        ax.plot(t, sig.tau[held, j], color="black", lw=1.6, label="measured (filtered)")
        for k in FITS:
            c, ls = styles[k]
            ax.plot(t, ident.predictions[k][held, j], color=c, ls=ls, lw=0.9, label=_LABEL[k])
        ax.set_ylabel(f"$\\tau_{{{j + 1}}}$ (N m)")
        ax.grid(alpha=0.3)
    top = 1.0 - 0.75 / fig.get_figheight()  # (the title and the legend above the panels, in inches)
    fig.suptitle(f"{ident.robot}: torque on the held-out {ident.held_out_fraction:.0%} of the log",
                 y=1.0 - 0.12 / fig.get_figheight(), va="top")
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="upper center", bbox_to_anchor=(0.5, 1.0 - 0.42 / fig.get_figheight()), ncol=4,
               fontsize=8, frameon=False)
    axes[-1, 0].set_xlabel("time $t$ (s)")
    fig.tight_layout(rect=(0, 0, 1, top))
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _html(ident: Identification) -> str:
    rows = []
    for j, name in enumerate(ident.joints):
        cells = "".join(f"<td>{ident.fits[k].residual_fitted[j]:.4f}</td><td>{ident.fits[k].residual_held_out[j]:.4f}"
                        f"</td>" for k in FITS)
        rows.append(f"<tr><th>{html.escape(name)}</th>{cells}</tr>")
    bad = "".join(f"<td colspan=2>{ident.fits[k].nonphysical.size} of "
                  f"{ident.fits[k].min_eigenvalues.size}</td>" for k in FITS)
    heads = "".join(f"<th colspan=2>{_LABEL[k]}</th>" for k in FITS)
    return f"""<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>{html.escape(ident.robot)}: identification</title>
<style>body{{font-family:sans-serif;max-width:60rem;margin:2rem auto;line-height:1.4}}
table{{border-collapse:collapse}}td,th{{border:1px solid #ccc;padding:.25rem .6rem;text-align:right}}
img{{max-width:100%}}</style></head><body>
<h1>{html.escape(ident.robot)}: identification from a log</h1>
<p>{html.escape(ident.signals.describe())}. Fitted on the first {ident.n_fitted} samples, judged on the last
{ident.n_held_out} ({ident.held_out_fraction:.0%}). The stacked regressor has rank {ident.rank} (the robot's
{ident.structural_rank}), condition number {ident.condition_number:.4g} on its base columns. Consistent fit:
{html.escape(ident.solver)}, log-det prior weight {ident.prior_weight:g}.</p>
<h2>Residual torque RMS (N m)</h2>
<table><tr><th rowspan=2>joint</th>{heads}</tr>
<tr>{"<th>fitted</th><th>held-out</th>" * len(FITS)}</tr>
{"".join(rows)}
<tr><th>non-physical bodies</th>{bad}</tr></table>
<p>The residual is the measured torque less the model's prediction, both through the same zero-phase
filter: what the model leaves unexplained (sensor noise, unmodelled friction, flexibility). A held-out
residual well above the fitted one means the fit learnt the noise of its own part.</p>
<h2>Torque on the held-out part</h2>
<img src="torque.png" alt="measured and predicted torque per joint">
</body></html>
"""


def write_identification(ident: Identification, out, *, overwrite: bool = False, figures: bool = True,
                         model=None) -> list[str]:
    """Write the folder of the module docstring (the URDF and MJCF with ``model``, the robot
    identified); returns notes on what it could not write."""
    from ..report.output import staged_folder
    from .robot_files import identified_mjcf, identified_urdf

    out = Path(out)
    notes = []
    with staged_folder(out, overwrite=overwrite) as tmp:
        if model is not None:
            inertial = ident.fits["consistent"].inertial
            (tmp / "identified.urdf").write_text(identified_urdf(model, inertial), encoding="utf-8")
            try:
                (tmp / "identified.xml").write_text(identified_mjcf(model, inertial), encoding="utf-8")
            except ImportError:
                notes.append("no identified.xml: the MJCF needs MuJoCo (pip install 'dualadapt[mujoco]')")
        (tmp / "identified.json").write_text(json.dumps(ident.as_json(), indent=1), encoding="utf-8")
        lines = ["joint,fit,fitted_rms,held_out_rms"]
        for k in FITS:
            f = ident.fits[k]
            lines += [f"{name},{k},{f.residual_fitted[j]:.6g},{f.residual_held_out[j]:.6g}"
                      for j, name in enumerate(ident.joints)]
        (tmp / "residuals.csv").write_text("\n".join(lines) + "\n", encoding="utf-8")
        (tmp / "identified.toml").write_text(_fragment(ident), encoding="utf-8")
        if figures:
            _figure(ident, tmp / "torque.png")
        (tmp / "report.html").write_text(_html(ident), encoding="utf-8")
    return notes


def replay_table(rep) -> str:
    """Held-out residual RMS per joint of the online estimate and the batch consistent fit."""
    batch = rep.batch.fits["consistent"]
    lines = [f"estimate at t = {rep.boundary:.3g} s (the end of the fitted part), judged on the held-out "
             f"{rep.batch.held_out_fraction:.0%}; residual torque RMS, N m:",
             f"{'joint':<18}{'online':>10}{'batch':>10}{'ratio':>8}"]
    for j, name in enumerate(rep.batch.joints):
        a, b = rep.residual_held_out[j], batch.residual_held_out[j]
        lines.append(f"{name:<18}{a:>10.4f}{b:>10.4f}{a / b:>8.2f}")
    lines.append(f"samples of the record with a non-physical body: {rep.nonphysical_samples} of {rep.t.size}")
    return "\n".join(lines)


def _replay_figure(rep, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fit = rep.batch.fits["consistent"]
    p = fit.n_inertial
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    a1.semilogy(rep.t[1:], np.maximum(rep.prediction_error[1:], 1e-12), color="tab:blue", lw=0.8)
    a1.set_ylabel("prediction error $\\varepsilon$\nRMS over joints (N m)")
    per = len(rep.batch.columns.per_joint)
    name = rep.batch.columns.per_joint[0]
    for j in range(len(rep.batch.joints)):
        line, = a2.plot(rep.t, rep.x[:, p + per * j], lw=0.9, label=f"joint {j + 1}")
        a2.axhline(fit.x[p + per * j], color=line.get_color(), ls=":", lw=0.8)
    a2.set_ylabel(f"friction {name} (N m{' s/rad' if name == 'viscous' else ''})")
    a2.set_xlabel("time $t$ (s)")
    a2.legend(fontsize=7, ncol=4, loc="upper right")
    for ax in (a1, a2):
        ax.axvline(rep.boundary, color="black", lw=0.8, ls="--")
        ax.grid(alpha=0.3)
    a1.set_title(f"{rep.batch.robot}: the log replayed online (dashed: end of the fitted part; dotted: batch "
                 f"consistent fit)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_replay(rep, out, *, overwrite: bool = False, figures: bool = True) -> Path:
    """Write ``dualadapt replay``'s folder (module docstring); returns its path."""
    from ..report.output import staged_folder

    out = Path(out)
    with staged_folder(out, overwrite=overwrite) as tmp:
        (tmp / "replay.json").write_text(json.dumps(rep.as_json(), indent=1), encoding="utf-8")
        batch = rep.batch.fits["consistent"]
        lines = ["joint,estimate,fitted_rms,held_out_rms"]
        for name, f, h in (("online", rep.residual_fitted, rep.residual_held_out),
                           ("batch_consistent", batch.residual_fitted, batch.residual_held_out)):
            lines += [f"{j},{name},{f[i]:.6g},{h[i]:.6g}" for i, j in enumerate(rep.batch.joints)]
        (tmp / "residuals.csv").write_text("\n".join(lines) + "\n", encoding="utf-8")
        if figures:
            _replay_figure(rep, tmp / "replay.png")
    return out
