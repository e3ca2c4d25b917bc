"""The outputs of a tuning study (:mod:`dualadapt.tuning.study`): the trials, the Pareto front as a
table and a figure, the chosen trade-off as ``best.toml``, ``tune.json`` and a report page."""

from __future__ import annotations

import csv
import html
import json
from pathlib import Path

import numpy as np

from ..report.output import write_whole
from .front import best_document, choose, pareto_front
from .setup import TuneSetup

__all__ = ["write_outputs", "format_summary"]


def _rows(study) -> tuple[list[dict], dict | None]:
    import optuna

    rows, default = [], None
    for t in study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,)):
        row = {"number": t.number, "params": dict(t.params), "values": list(t.values),
               "feasible": bool(t.user_attrs.get("feasible")), "why": t.user_attrs.get("why", ""),
               "joints": t.user_attrs.get("joints"), "nominal": t.user_attrs.get("nominal"),
               "default": bool(t.user_attrs.get("default"))}
        rows.append(row)
        if row["default"] and row["joints"] is not None and default is None:
            default = row  # (scored even where infeasible: a torque at the actuator's limit)
    return rows, default


def _write_csv(path: Path, setup: TuneSetup, rows: list[dict]) -> None:
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["trial", "feasible", "default"] + [g.name for g in setup.gains] + list(setup.objectives) + ["note"])
        for r in rows:
            w.writerow([r["number"], int(r["feasible"]), int(r["default"])]
                       + [repr(r["params"][g.name]) for g in setup.gains] + [repr(v) for v in r["values"]] + [r["why"]])


#: the unit of each metric, for axis labels
_UNITS = {"rms_error": "rad", "rms_error_second_half": "rad", "max_error_after_5s": "rad", "settling_time": "s",
          "rms_velocity_error": "rad/s", "rms_torque": "N m", "peak_torque": "N m", "torque_variation_per_s": "N m/s"}


#: each objective as an axis names it
_NAMES = {"rms_error": "RMS error $e$", "rms_error_second_half": "RMS error $e$, second half",
          "max_error_after_5s": r"$\max\,|e|$, $t > 5$ s", "settling_time": "settling time",
          "rms_velocity_error": r"RMS velocity error $\dot e$", "rms_torque": r"RMS torque $\tau$",
          "peak_torque": r"peak torque $|\tau|$", "torque_variation_per_s": r"torque variation $\sum|\Delta\tau|/T$"}


def _limits(values: np.ndarray) -> tuple[float, float]:
    """A log axis around ``values`` (the front and the default): a factor of 1.6 beyond them."""
    v = values[np.isfinite(values) & (values > 0)]
    if v.size == 0:
        return 1e-3, 1.0
    lo, hi = float(v.min()), float(v.max())
    return lo / 1.6, hi * 1.6


def _figure(out: Path, setup: TuneSetup, feasible: list[dict], front: np.ndarray, chosen: int | None,
            default: dict | None) -> str:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    vals = np.array([r["values"] for r in feasible], dtype=float)
    if vals.shape[1] == 1:  # one objective: the trials in order, the best marked
        vals = np.column_stack([[r["number"] + 1 for r in feasible], vals[:, 0]])
        default = None if default is None else dict(default, values=[default["number"] + 1, default["values"][0]])
    from ..report.figures import plain_log_ticks

    fig, ax = plt.subplots(figsize=(9, 5), layout="constrained")
    fr = vals[front][np.argsort(vals[front][:, 0])]
    marked = [fr] + ([np.atleast_2d(np.asarray(default["values"][:2], dtype=float))] if default is not None else [])
    (x0, x1), (y0, y1) = _limits(np.vstack(marked)[:, 0]), _limits(np.vstack(marked)[:, 1])
    inside = (vals[:, 0] >= x0) & (vals[:, 0] <= x1) & (vals[:, 1] >= y0) & (vals[:, 1] <= y1)
    ax.loglog(vals[inside, 0], vals[inside, 1], "o", color="0.7", ms=4, label="feasible trials")
    if not inside.all():  # the trials beyond the front's neighbourhood, at the edge they lie past
        edge = np.column_stack([np.clip(vals[~inside, 0], x0, x1), np.clip(vals[~inside, 1], y0, y1)])
        ax.loglog(edge[:, 0], edge[:, 1], "x", color="0.5", ms=5, clip_on=False,
                  label=f"{int((~inside).sum())} trials off the axes (at the edge they lie past)")
    ax.loglog(fr[:, 0], fr[:, 1], "o-", color="C0", ms=5, lw=1.2, label="Pareto front")
    if default is not None:
        ax.loglog(*default["values"][:2], "s", color="C3", ms=9, label="default gains")
    if chosen is not None:
        ax.loglog(*vals[chosen][:2], "*", color="C2", ms=16, label="chosen (best.toml)")
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    for axis in (ax.xaxis, ax.yaxis):
        plain_log_ticks(axis)
    what = f"{setup.quantile:.0%} quantile over the arms, " if setup.robust else ""
    axes = setup.objectives[:2] if len(setup.objectives) > 1 else ("trial",) + setup.objectives
    for axis, o in ((ax.set_xlabel, axes[0]), (ax.set_ylabel, axes[1])):
        axis("trial" if o == "trial" else f"{_NAMES.get(o, o)} [{_UNITS.get(o, '')}] ({what}worst joint)")
    ax.set_title(f"tuning {setup.controller}: {len(vals)} feasible trials", fontsize=10)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    for ext in ("png", "svg"):
        fig.savefig(out / f"pareto.{ext}", dpi=100)
    plt.close(fig)
    return "pareto.png"


def write_outputs(out: Path, setup: TuneSetup, study, *, original: dict | None = None) -> dict:
    """Write every output into ``out`` (each file written whole, then moved into place) and
    return the summary."""
    rows, default = _rows(study)
    feasible = [r for r in rows if r["feasible"]]
    write_whole(out / "trials.csv", lambda p: _write_csv(p, setup, rows))
    summary = {"controller": setup.controller, "objectives": list(setup.objectives), "robust": setup.robust,
               "quantile": setup.quantile if setup.robust else None, "trials": len(rows),
               "feasible": len(feasible), "gains": {g.name: [g.low, g.high] for g in setup.gains},
               "default": None if default is None else {"values": default["values"], "joints": default["joints"],
                                                         "feasible": default["feasible"], "why": default["why"]},
               "chosen": None, "rule": None, "front": []}
    if not feasible:
        write_whole(out / "tune.json", lambda p: p.write_text(json.dumps(summary, indent=1)))
        return summary
    vals = np.array([r["values"] for r in feasible], dtype=float)
    front = pareto_front(vals)
    k, rule = choose(feasible, default)
    best = feasible[k]
    summary.update(chosen={"trial": best["number"], "params": best["params"], "values": best["values"],
                           "joints": best["joints"], "nominal": best["nominal"]}, rule=rule,
                   front=[{"trial": feasible[i]["number"], "params": feasible[i]["params"],
                           "values": feasible[i]["values"]} for i in front])
    doc = setup.document if original is None else original
    write_whole(out / "best.toml", lambda p: p.write_text(
        f"# dualadapt tune: {setup.controller}'s gains of trial {best['number']} ({rule})\n"
        + best_document(setup, doc, best["params"]), encoding="utf-8"))
    with_front = [dict(feasible[i], on_front=True) for i in front]
    write_whole(out / "pareto.csv", lambda p: _write_csv(p, setup, with_front))
    figure = _figure(out, setup, feasible, front, k, default)
    write_whole(out / "tune.json", lambda p: p.write_text(json.dumps(summary, indent=1)))
    write_whole(out / "report.html", lambda p: p.write_text(_page(setup, summary, figure), encoding="utf-8"))
    return summary


def format_summary(summary: dict) -> str:
    """The chosen gains against the defaults, as text."""
    lines = [f"{summary['trials']} trials ({summary['feasible']} feasible) of {summary['controller']}"
             + (f", robust: {summary['robust']} perturbed arms, {summary['quantile']:.0%} quantile"
                if summary["robust"] else "")]
    if summary["chosen"] is None:
        return "\n".join(lines + ["no feasible trial: no gains chosen"])
    c, d = summary["chosen"], summary["default"]
    lines.append(f"chosen: trial {c['trial']} ({summary['rule']})")
    if d is None:
        lines.append("  the default gains diverged: no reference to compare with")
    elif not d["feasible"]:
        lines.append(f"  the default gains are infeasible ({d['why']}); compared all the same")
    lines.append("  " + ", ".join(f"{k} = {v:.4g}" for k, v in c["params"].items()))
    for i, o in enumerate(summary["objectives"]):
        per = ", ".join(f"{v:.4g}" for v in c["joints"][o])
        ref = "" if d is None else "   default: " + ", ".join(f"{v:.4g}" for v in d["joints"][o])
        lines.append(f"  {o} per joint: {per}{ref}")
    lines.append(f"Pareto front: {len(summary['front'])} points")
    return "\n".join(lines)


def _page(setup: TuneSetup, summary: dict, figure: str) -> str:
    front = sorted(summary["front"], key=lambda r: r["values"][0])
    head = "".join(f"<th>{html.escape(g.name)}</th>" for g in setup.gains) + "".join(
        f"<th>{html.escape(o)}</th>" for o in setup.objectives)
    chosen = (summary.get("chosen") or {}).get("trial")
    body = "".join(("<tr class=\"chosen\">" if r["trial"] == chosen else "<tr>") + "<td>" + str(r["trial"]) + "</td>"
                   + "".join(f"<td>{r['params'][g.name]:.4g}</td>"
                                                                      for g in setup.gains)
                   + "".join(f"<td>{v:.4g}</td>" for v in r["values"]) + "</tr>" for r in front)
    name = html.escape(setup.controller)
    return f"""<!doctype html><html><head><meta charset="utf-8"><title>dualadapt: tuning {name}</title>
<style>body{{font-family:sans-serif;max-width:1000px;margin:2em auto;line-height:1.4}}
table{{border-collapse:collapse;font-size:0.85em}}td,th{{border:1px solid #ccc;padding:3px 6px}}img{{max-width:100%}}
pre{{background:#f6f6f6;padding:0.6em;white-space:pre-wrap}}
tr.chosen td{{font-weight:bold;background:#eef7ee}}</style></head><body>
<h1>Tuning {html.escape(setup.controller)}</h1>
<pre>{html.escape(format_summary(summary))}</pre>
<figure><img src="{figure}" alt="Pareto front"><figcaption>The objectives of every feasible trial, the Pareto
front, the default gains and the chosen point (best.toml).</figcaption></figure>
<h2>The Pareto front (the chosen point in bold)</h2><table><tr><th>trial</th>{head}</tr>{body}</table>
<p>trials.csv holds every trial; study.db is the Optuna study (optuna-dashboard sqlite:///study.db).</p>
</body></html>
"""
