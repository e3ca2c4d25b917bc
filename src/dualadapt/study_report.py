"""``report.html`` of a Monte-Carlo study or a sweep: what varies, the summary table and the
figures, one self-contained page in the run report's style (:mod:`dualadapt.report`)."""

from __future__ import annotations

import html
import json
from pathlib import Path

from . import __version__
from .montecarlo import StudySpec
from .report import CSS, figure_html

__all__ = ["write_study_report"]


def write_study_report(out, spec: StudySpec, summary: list[dict], figures: dict[str, Path], n_joints: int,
                       elapsed: float | None) -> Path:
    """``report.html``: the study's definition, its summary table and figures, self-contained."""
    rows = []
    for e in summary:
        cells = []
        for j in range(n_joints):
            for m in ("rms_error_second_half", "max_error_after_5s", "peak_torque"):
                md, lo, hi = (e[f"{m}_{j + 1}_{s}"] for s in ("median", "p5", "p95"))
                cells.append("<td>-</td>" if md == ""
                             else f"<td>{float(md):.3g} [{float(lo):.3g}, {float(hi):.3g}]</td>")
        rows.append(f"<tr><td class='name'>{html.escape(e['controller'])}</td><td>{e['runs']}</td>"
                    f"<td>{e['diverged']}</td><td>{e['invalid']}</td>{''.join(cells)}</tr>")
    head = "".join(f"<th>{m}, joint {j + 1}<br>median [p5, p95]</th>" for j in range(n_joints)
                   for m in ("RMS e 2nd half [rad]", "max |e| t&gt;5 s [rad]", "peak |tau| [N m]"))
    figs = "".join(figure_html(k, p) for k, p in figures.items())
    kind = f"sweep over {', '.join(k for k, _ in spec.grid)}" if spec.grid else f"Monte-Carlo, seed {spec.seed}"
    what = "\n".join([p.text() for p in spec.perturbations] + [f"{k} = {list(v)}" for k, v in spec.grid])
    page = f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>dualadapt study: {html.escape(spec.document.get('name', ''))}</title>
<style>{CSS}</style></head><body>
<h1>dualadapt study: <code>{html.escape(spec.document.get('name', ''))}</code>, {spec.n_samples} samples \
({html.escape(kind)})</h1>
<p>dualadapt {__version__}{'' if elapsed is None else f', this invocation took {elapsed:.1f} s'}.</p>
<h2>What varies</h2><pre>{html.escape(what)}</pre>
<h2>Summary</h2><table><tr><th>controller</th><th>runs</th><th>diverged</th><th>invalid arm</th>\
{head}</tr>{''.join(rows)}</table>
<h2>Figures</h2>{figs}
<h2>Scenario (every controller keeps this model)</h2><pre>{html.escape(json.dumps(spec.document, indent=1))}</pre>
</body></html>
"""
    path = Path(out) / "report.html"
    tmp = path.with_name(".report.html.part")
    tmp.write_text(page, encoding="utf-8")
    tmp.replace(path)
    return path
