"""``report.html``: one self-contained page (figures embedded as data URIs, no scripts, no
network) with the scenario as run, the gains, the metrics table, the figures, the package
version and the time the run took."""

from __future__ import annotations

import base64
import html
import platform
import time
from pathlib import Path

from . import __version__
from .metrics import METRIC_NAMES, Metrics
from .scenario import Scenario

__all__ = ["render_report", "write_report", "figure_html", "CSS"]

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
figure { margin: 1em 0; } figure img { max-width: 100%; border: 1px solid #ddd; }
figcaption { font-size: 0.85em; color: #555; }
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


def _params_table(metrics: dict[str, Metrics]) -> str:
    rows = []
    for name, m in metrics.items():
        if m.final_params and m.true_params:
            cells = "".join(f"<td>{k} = {v:.4g} (true {m.true_params[k]:.4g})</td>" for k, v in m.final_params.items())
            rows.append(f"<tr><td class='name'>{html.escape(name)}</td>{cells}</tr>")
    if not rows:
        return ""
    return ("<h2>Model parameters at t = T (a^(T) for adaptive controllers, the fixed model otherwise)</h2><table>"
            + "".join(rows) + "</table>")


def figure_html(name: str, path, caption: str | None = None) -> str:
    """A ``<figure>`` with the PNG at ``path`` embedded as a data URI."""
    data = base64.b64encode(Path(path).read_bytes()).decode("ascii")
    return (f"<figure><img alt='{html.escape(name)}' src='data:image/png;base64,{data}'>"
            f"<figcaption>{html.escape(caption or name)}</figcaption></figure>")


def render_report(scenario: Scenario, metrics: dict[str, Metrics], figures: dict[str, Path], *,
                  elapsed: float | None = None, notes=(), captions: dict[str, str] | None = None,
                  timings: dict | None = None) -> str:
    """The report page as a string; ``figures`` maps a name to a PNG file to embed (``captions``
    a name to its caption, default the name); ``notes`` are paragraphs shown above the figures."""
    diverged = [m for m in metrics.values() if m.status != "ok"]
    warn = "".join(
        f"<p class='warn'>{html.escape(m.controller)}: {html.escape(m.status)}"
        f"{'' if m.diverged_at is None else f' at t = {m.diverged_at:.4g} s'}; its metrics are not shown.</p>"
        for m in diverged
    )
    figs = [figure_html(name, path, (captions or {}).get(name)) for name, path in figures.items()]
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
<h2>Scenario as run (plant, reference, gains)</h2>
<pre>{html.escape(scenario.describe())}</pre>
<h2>Metrics</h2>
{_metrics_table(metrics)}
{_params_table(metrics)}
<h2>Figures</h2>
{noted}
{''.join(figs)}
</body></html>
"""


def write_report(path, scenario: Scenario, metrics: dict[str, Metrics], figures: dict[str, Path], *,
                 elapsed: float | None = None, notes=(), captions: dict[str, str] | None = None,
                 timings: dict | None = None) -> Path:
    path = Path(path)
    path.write_text(render_report(scenario, metrics, figures, elapsed=elapsed, notes=notes, captions=captions,
                                  timings=timings), encoding="utf-8")
    return path
