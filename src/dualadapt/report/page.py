"""``report.html``: one self-contained page (figures embedded as data URIs, no scripts, no
network) with a table of contents, the scenario as run, the gains, the metrics table, the final
parameter estimates, the figures (each numbered, with a caption saying what it shows and which
figure of the paper it corresponds to, :func:`figure_caption`), the package version and the time
the run took."""

from __future__ import annotations

import base64
import html
import platform
import re
import time
from pathlib import Path

from .._version import __version__
from ..metrics import METRIC_NAMES, Metrics
from ..scenario import Scenario

__all__ = ["render_report", "write_report", "figure_html", "figure_caption", "CSS"]

CSS = """
body { font-family: system-ui, sans-serif; max-width: 1100px; margin: 2em auto; padding: 0 1em; color: #222; }
h1 { font-size: 1.5em; } h2 { font-size: 1.2em; margin-top: 2em; border-bottom: 1px solid #ccc; }
pre { background: #f6f6f6; padding: 0.8em; white-space: pre-wrap; font-size: 0.85em; }
table { border-collapse: collapse; font-size: 0.85em; }
th, td { border: 1px solid #ccc; padding: 0.25em 0.6em; text-align: right; }
th { background: #eee; } td.name { text-align: left; }
tr.diverged td { background: #fde2e2; }
.warn { background: #fde2e2; padding: 0.6em; border: 1px solid #e99; }
.note { background: #eef3fb; padding: 0.6em; border: 1px solid #9bd; }
figure { margin: 1.5em 0; } figure img { width: 100%; height: auto; box-sizing: border-box; border: 1px solid #ddd; }
figcaption { font-size: 0.9em; color: #333; margin-top: 0.3em; } figcaption code { color: #777; }
nav.toc { background: #f6f6f6; padding: 0.4em 1em; border: 1px solid #ddd; font-size: 0.9em; }
nav.toc ol ol { columns: 2; font-size: 0.95em; } td.note { text-align: left; color: #a00; }
div.wide { overflow-x: auto; } table.params td { white-space: nowrap; } table.params td.note { white-space: normal; }
"""

_LABELS = {
    "rms_error": "RMS e [rad]", "rms_error_second_half": "RMS e, 2nd half [rad]",
    "max_error_after_5s": "max |e|, t &gt; 5 s [rad]", "settling_time": "settling (0.01 rad) [s]",
    "rms_velocity_error": "RMS de [rad/s]", "rms_torque": "RMS tau [N m]", "peak_torque": "peak |tau| [N m]",
    "torque_variation_per_s": "TV(tau) / s [N m/s]",
}


def _fmt(v, key: str) -> str:
    if v is None:
        return "never" if key == "settling_time" else "n/a"
    return f"{v:.4g}"


def _metrics_table(metrics: dict[str, Metrics]) -> str:
    head = "".join(f"<th>{_LABELS[k]}</th>" for k in METRIC_NAMES)
    rows = []
    for name, m in metrics.items():
        bad = m.diverged_at is not None or m.status != "ok"
        for i, j in enumerate(m.joints):
            cells = "".join(f"<td>{'-' if bad else _fmt(getattr(j, k), k)}</td>" for k in METRIC_NAMES)
            status = html.escape(m.status + (f" at t = {m.diverged_at:.4g} s" if m.diverged_at is not None else ""))
            rows.append(f"<tr class='{'diverged' if bad else 'ok'}'><td class='name'>{html.escape(name)}</td>"
                        f"<td>{i + 1}</td>{cells}<td class='name'>{status}</td></tr>")
    return (f"<table><tr><th>controller</th><th>joint</th>{head}<th>status</th></tr>"
            + "".join(rows) + "</table>")


# -- the final-estimates table ------------------------------------------------------------------

def _last_finite(result) -> tuple[dict[str, float], dict[str, float] | None, float]:
    """``(params, true, t)`` at a result's last finite state: the controller's model parameters
    (a^ where it adapts them, its fixed model otherwise), the plant's in force then where they are
    the same parameters (else None), and the time."""
    t = float(result.t[-1])
    final = dict(zip(result.param_names, (float(v) for v in result.final_params)))
    in_force = [a for since, a in result.a_true_history if since <= t]
    true = dict(zip(result.param_names, (float(v) for v in in_force[-1]))) if in_force else None
    return final, true, t


def _params_table(metrics: dict[str, Metrics], results=None) -> str:
    """One row per controller: its model parameters at the end of the run against the true ones.
    A diverged controller keeps its row, with its last finite estimates (from ``results``) and
    when it diverged."""
    rows = []
    for name, m in metrics.items():
        final, true, note = m.final_params, m.true_params, ""
        if m.status != "ok":
            kind, _, why = m.status.partition(": ")  # "diverged: state exceeded the divergence bound"
            note = (kind + ("" if m.diverged_at is None else f" at t = {m.diverged_at:.4g} s")
                    + (f" ({why})" if why else ""))
            if results is None or name not in results:
                final, true = None, None
                note += "; its estimates are not available"
            else:
                final, true, t_last = _last_finite(results[name])
                note += f"; last finite estimates, at t = {t_last:.4g} s"
        if final and true:
            cells = "".join(f"<td>{k} = {v:.4g} (true {true[k]:.4g})</td>" for k, v in final.items())
        elif final:
            cells = "".join(f"<td>{k} = {v:.4g}</td>" for k, v in final.items())
        elif note:
            cells = ""
        else:
            continue
        bad = m.status != "ok"
        rows.append(f"<tr class='{'diverged' if bad else 'ok'}'><td class='name'>{html.escape(name)}</td>{cells}"
                    + (f"<td class='note'>{html.escape(note)}</td>" if bad else "") + "</tr>")
    if not rows:
        return ""
    return ("<h2 id='parameters'>Model parameters at t = T (a^(T) for adaptive controllers, the fixed model "
            "otherwise; a diverged controller's at its last finite state)</h2><div class='wide'><table class='params'>"
            + "".join(rows) + "</table></div>")


# -- captions ------------------------------------------------------------------------------------

#: the paper's figure for each per-controller figure: Figs 3-6 for the dual controller and 7-10 for
#: computed torque (its captions: position tracking, position tracking error, velocity tracking,
#: control input; its text also names a velocity-error figure among Figs 3-6, but none is captioned so)
_PAPER_FIGURES = {"dual": {"position": 3, "position-error": 4, "velocity": 5, "torque": 6},
                  "ctc": {"position": 7, "position-error": 8, "velocity": 9, "torque": 10}}

_SHOWS = {
    "position": "Joint positions q (solid) and the desired q_d (dashed) of each joint under {c}.",
    "position-error": ("Position tracking error e = q - q_d of each joint under {c}: left the whole run, right the "
                       "same after the initial transient (the time range in its title) on its own y scale, where the "
                       "steady error can be read."),
    "velocity": "Joint velocities dq (solid) and the desired dq_d (dashed) of each joint under {c}.",
    "velocity-error": ("Velocity tracking error de = dq - dq_d of each joint under {c}: left the whole run, right "
                       "the same after the initial transient (the time range in its title) on its own y scale."),
    "torque": "Control input tau (the joint torques) of each joint under {c}.",
}


def _two_link(scenario: Scenario) -> bool:
    """Whether the plant is the paper's two-link arm (whatever its parameters)."""
    return type(scenario.plant.model).__name__ == "TwoLinkArm"


def _paper_ref(scenario: Scenario, number: int) -> str:
    """Where figure ``number`` of the paper corresponds: exactly for its two-link arm as it
    simulates it, with a proviso for a realistic variant, and as an arrangement for another robot."""
    plant = scenario.plant
    if not _two_link(scenario):
        return f" Arranged as the paper's Fig. {number}, which shows its two-link arm."
    ideal = (not plant.events and plant.engine is None and scenario.sensor is None
             and scenario.control_period is None)
    if ideal:
        return f" The paper's Fig. {number}."
    return (f" The counterpart of the paper's Fig. {number}, which shows its ideal simulation (no sampling, "
            "noise or plant change).")


def _kind(name: str, metrics) -> tuple[str, str | None]:
    """``(kind, controller)`` of a figure's file name: ``("position", "dual")`` for
    ``dual-position``, ``("estimates", "dual")``, ``("errors", None)``; ``(name, None)`` if unknown."""
    if name in ("memberships", "errors"):
        return name, None
    for c in sorted(metrics, key=len, reverse=True):  # the longest first: "dual_no_aw" before "dual"
        if name.startswith(f"{c}-") and name[len(c) + 1:] in _SHOWS:
            return name[len(c) + 1:], c
        for kind in ("estimates", "friction"):
            if name == f"{kind}-{c}":
                return kind, c
    return name, None


_TITLES = {"memberships": "fuzzy sets", "errors": "tracking errors of every controller",
           "position": "position tracking", "position-error": "position error", "velocity": "velocity tracking",
           "velocity-error": "velocity error", "torque": "control input", "estimates": "parameter estimates",
           "friction": "learnt friction"}


def _title(name: str, scenario: Scenario, metrics) -> str:
    """A short title for the contents: "dual: position tracking (paper Fig. 3)"."""
    kind, c = _kind(name, metrics)
    if kind not in _TITLES:
        return name
    number = 2 if kind == "memberships" else _PAPER_FIGURES.get(c, {}).get(kind)
    if not _two_link(scenario):
        number = None
    return (f"{c}: " if c else "") + _TITLES[kind] + ("" if number is None else f" (paper Fig. {number})")


def figure_caption(name: str, scenario: Scenario, metrics: dict[str, Metrics]) -> str:
    """A sentence or two on what figure ``name`` (a file name of :mod:`dualadapt.report.figures`) shows,
    with its symbols, and the figure of the paper it corresponds to where one does."""
    def diverged(c, timed=True):
        m = metrics.get(c)
        if m is None or m.status == "ok":
            return ""
        when = "" if m.diverged_at is None else f" at t = {m.diverged_at:.4g} s"
        if not timed:
            return f" {c} {m.status}{when}: this is its last finite state."
        return f" {c} {m.status}{when} (dotted line); its curves stop at its last finite state."

    kind, c = _kind(name, metrics)
    if kind == "memberships":
        return ("The fuzzy sets mu_k(dq_i) on each joint's velocity dq_i (Gaussian, centres c) and the largest "
                "normalised membership xi (dotted), which the fuzzy friction term F^ = Theta^T xi(dq) weighs."
                + _paper_ref(scenario, 2))
    if kind == "errors":
        return ("Tracking error |e| = |q - q_d| of every controller on a log scale, one panel per joint. "
                "Not a figure of the paper." + "".join(diverged(c) for c in metrics))
    if kind in _SHOWS:
        out = _SHOWS[kind].format(c=c)
        number = _PAPER_FIGURES.get(c, {}).get(kind)
        if number is not None:
            out += _paper_ref(scenario, number)
        elif kind == "velocity-error" and c in _PAPER_FIGURES:
            out += " No figure of the paper shows it (its Figs 6 and 10 are the control input)."
        return out + diverged(c)
    if kind == "estimates":
        try:
            many = len(scenario.controller(c).model.param_names) > 8
        except KeyError:
            many = False
        if many:
            out = (f"Each of {c}'s parameter estimates relative to its true value, a^_j(t) / a_j "
                   "(1, dashed: exact); parameters whose true value is zero are left out.")
        else:
            out = (f"{c}'s parameter estimates a^(t) (solid), one panel per parameter, against the plant's "
                   "true values a (dashed; a step where a plant event changes them).")
        return out + " Not a figure of the paper." + diverged(c)
    if kind == "friction":
        return (f"The friction F^(dq) = Theta^T xi(dq) that {c}'s fuzzy term has learnt by the end of the run, "
                "against the plant's true friction F(dq) (dashed), per joint; shaded: the velocities the joint "
                "visited. Not a figure of the paper." + diverged(c, timed=False))
    return name


# -- the page ------------------------------------------------------------------------------------

def _anchor(name: str) -> str:
    return "fig-" + re.sub(r"[^A-Za-z0-9_-]", "-", name)


def figure_html(name: str, path, caption: str | None = None, *, number: int | None = None,
                anchor: str | None = None) -> str:
    """A ``<figure>`` with the PNG at ``path`` embedded as a data URI (``id=anchor`` where given,
    its caption headed "Figure <number>." where given, and the file name after it)."""
    data = base64.b64encode(Path(path).read_bytes()).decode("ascii")
    head = "" if number is None else f"<b>Figure {number}.</b> "
    file = f" <code>{html.escape(Path(path).name)}</code>" if caption else ""
    ident = "" if anchor is None else f" id='{html.escape(anchor)}'"
    return (f"<figure{ident}><img alt='{html.escape(caption or name)}' src='data:image/png;base64,{data}'>"
            f"<figcaption>{head}{html.escape(caption or name)}{file}</figcaption></figure>")


def _toc(sections, figures) -> str:
    figs = "".join(f"<li><a href='#{html.escape(a)}'>{html.escape(title)}</a></li>" for title, a in figures)
    items = []
    for anchor, title in sections:
        sub = f"<ol>{figs}</ol>" if anchor == "figures" and figs else ""
        items.append(f"<li><a href='#{anchor}'>{html.escape(title)}</a>{sub}</li>")
    return f"<nav class='toc'><b>Contents</b><ol>{''.join(items)}</ol></nav>"


def render_report(scenario: Scenario, metrics: dict[str, Metrics], figures: dict[str, Path], *,
                  elapsed: float | None = None, notes=(), captions: dict[str, str] | None = None,
                  timings: dict | None = None, results=None) -> str:
    """The report page as a string; ``figures`` maps a name to a PNG file to embed (``captions``
    a name to its caption, default :func:`figure_caption`); ``notes`` are paragraphs shown above
    the figures.  A diverged controller's last finite estimates come from ``results`` (name to
    :class:`~dualadapt.result.SimulationResult`) where given."""
    diverged = [m for m in metrics.values() if m.status != "ok"]
    warn = "".join(
        f"<p class='warn'>{html.escape(m.controller)}: {html.escape(m.status)}"
        f"{'' if m.diverged_at is None else f' at t = {m.diverged_at:.4g} s'}; its metrics are not shown "
        "(its last finite estimates are in the parameter table).</p>"
        for m in diverged
    )
    captions = captions or {}
    anchors, figs = [], []
    for i, (name, path) in enumerate(figures.items(), 1):
        anchor = _anchor(name)
        while anchor in (a for _, a in anchors):
            anchor += "-"
        anchors.append((name, anchor))
        caption = captions.get(name) or figure_caption(name, scenario, metrics)
        figs.append(figure_html(name, path, caption, number=i, anchor=anchor))
    params = _params_table(metrics, results)
    sections = [("scenario", "Scenario as run"), ("metrics", "Metrics")]
    sections += [("parameters", "Model parameters at t = T")] if params else []
    sections += [("figures", "Figures")]
    noted = "".join(f"<p class='note'>{html.escape(n)}</p>" for n in notes)
    took = "" if elapsed is None else f", the simulations took {elapsed:.2f} s"
    if elapsed is not None and timings:
        took = (f", simulating took {sum(t['simulate_s'] for t in timings.values()):.2f} s after "
                f"{sum(t['prepare_s'] for t in timings.values()):.2f} s compiling or loading the closed loops (summed "
                f"over the controllers; {elapsed:.2f} s on the clock)")
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>dualadapt: {html.escape(scenario.name)}</title>
<style>{CSS}</style></head><body>
<h1>dualadapt run: scenario <code>{html.escape(scenario.name)}</code></h1>
<p>dualadapt {__version__}, Python {platform.python_version()}, written {time.strftime('%Y-%m-%d %H:%M:%S')}{took}.</p>
{warn}
{_toc(sections, [(_title(name, scenario, metrics), a) for name, a in anchors])}
<h2 id='scenario'>Scenario as run (plant, reference, gains)</h2>
<pre>{html.escape(scenario.describe())}</pre>
<h2 id='metrics'>Metrics</h2>
{_metrics_table(metrics)}
{params}
<h2 id='figures'>Figures</h2>
{noted}
{''.join(figs)}
</body></html>
"""


def write_report(path, scenario: Scenario, metrics: dict[str, Metrics], figures: dict[str, Path], *,
                 elapsed: float | None = None, notes=(), captions: dict[str, str] | None = None,
                 timings: dict | None = None, results=None) -> Path:
    """Write :func:`render_report` to ``path``."""
    path = Path(path)
    path.write_text(render_report(scenario, metrics, figures, elapsed=elapsed, notes=notes, captions=captions,
                                  timings=timings, results=results), encoding="utf-8")
    return path
