"""``report.html`` of a Monte-Carlo study or a sweep: what varies, the summary table and the
figures, one self-contained page in the run report's style (:mod:`dualadapt.report.page`)."""

from __future__ import annotations

import html
import json
from pathlib import Path

from .._version import __version__
from ..report.page import CSS, figure_html
from .montecarlo import StudySpec
from .sweeps import short_keys, sweep_rows

__all__ = ["write_study_report"]


def write_study_report(out, spec: StudySpec, summary: list[dict], figures: dict[str, Path], n_joints: int,
                       elapsed: float | None, table: list[dict] | None = None) -> Path:
    """``report.html``: the study's definition, its summary table (for a sweep, ``table``'s rows
    by grid point and controller, best first) and figures, self-contained."""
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
    figs = "".join(figure_html(k, p, _caption(k, spec)) for k, p in figures.items())
    if spec.grid:
        summary_html = _sweep_tables(table, spec, n_joints)
    else:
        summary_html = (f"<table><tr><th>controller</th><th>runs</th><th>diverged</th><th>invalid arm</th>{head}</tr>"
                        f"{''.join(rows)}</table>")
    kind = f"sweep over {', '.join(k for k, _ in spec.grid)}" if spec.grid else f"Monte-Carlo, seed {spec.seed}"
    what = "\n".join([p.text() for p in spec.perturbations] + [f"{k} = {list(v)}" for k, v in spec.grid])
    page = f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>dualadapt study: {html.escape(spec.document.get('name', ''))}</title>
<style>{CSS}
tr.best td {{ background: #e3f5e1; font-weight: bold; }}</style></head><body>
<h1>dualadapt study: <code>{html.escape(spec.document.get('name', ''))}</code>, {spec.n_samples} \
{'grid points' if spec.grid else 'samples'} \
({html.escape(kind)})</h1>
<p>dualadapt {__version__}{'' if elapsed is None else f', this invocation took {elapsed:.1f} s'}.</p>
<h2>What varies</h2><pre>{html.escape(what)}</pre>
<h2>{'Results by grid point' if spec.grid else 'Summary'}</h2>{summary_html}
<h2>Figures</h2>{figs}
<h2>Scenario (every controller keeps this model)</h2><pre>{html.escape(json.dumps(spec.document, indent=1))}</pre>
</body></html>
"""
    path = Path(out) / "report.html"
    tmp = path.with_name(".report.html.part")
    tmp.write_text(page, encoding="utf-8")
    tmp.replace(path)
    return path


def _caption(name: str, spec: StudySpec) -> str:
    if name.startswith("distribution-"):
        return f"{name[13:]}: its distribution over the {spec.n_samples} samples, per controller (whiskers 5-95 %)"
    if name.startswith("against-"):
        return f"the second-half RMS error of every sample against {name[8:]}"
    if name.startswith("sweep-"):
        what = name[6:]
        return (f"{what} against the swept value, a line per controller (dashed: a controller the key does not change; "
                f"star: each controller's best point)" if what in ("rms_error_second_half", "max_error_after_5s",
                                                                   "peak_torque")
                else f"{what}: its second-half RMS error against the one swept key that changes it")
    if name.startswith("heatmap-"):
        return f"{name[8:]}: the second-half RMS error over the grid, per joint (boxed: the best point)"
    return name


def _sweep_tables(table, spec: StudySpec, n_joints: int, limit: int = 200) -> str:
    """A table per controller: one row per distinct run, best first (marked), at most ``limit``."""
    parts = []
    for cs in sweep_rows(table, spec, n_joints):
        labels = short_keys(cs.keys)
        if not cs.keys:
            r = cs.rows[0]
            parts.append(f"<p><b>{html.escape(cs.controller)}</b>: no swept key changes it, run once: second-half "
                         f"RMS error {', '.join('-' if v is None else f'{v:.3g}' for v in r.rms_second_half)} rad "
                         f"({html.escape(r.status)}).</p>")
            continue
        head = ("<tr><th></th>" + "".join(f"<th>{html.escape(labels[k])}</th>" for k in cs.keys)
                + "".join(f"<th>RMS e 2nd half, joint {j + 1} [rad]</th>" for j in range(n_joints))
                + "<th>max |e| t&gt;5 s, worst joint [rad]</th><th>peak |tau|, worst joint [N m]</th>"
                + "<th>status</th></tr>")
        body = []
        for n, r in enumerate(cs.rows[:limit]):
            best = n == 0 and r.ok
            cells = "".join(f"<td>{html.escape(json.dumps(r.values[k]))}</td>" for k in cs.keys)
            cells += "".join(f"<td>{'-' if v is None else f'{v:.3g}'}</td>" for v in r.rms_second_half)
            cells += "".join(f"<td>{'-' if v is None else f'{v:.3g}'}</td>" for v in (r.max_error_after_5s,
                                                                                    r.peak_torque))
            cls = "best" if best else ("diverged" if not r.ok else "ok")
            body.append(f"<tr class='{cls}'><td>{'best' if best else ''}</td>{cells}"
                        f"<td class='name'>{html.escape(r.status)}</td></tr>")
        more = (f"<p>... and {len(cs.rows) - limit} more rows in <code>table.csv</code>.</p>"
                if len(cs.rows) > limit else "")
        parts.append(f"<h3>{html.escape(cs.controller)}: {len(cs.rows)} runs over "
                     f"{html.escape(', '.join(cs.keys))}, sorted by the second-half RMS error averaged over the "
                     f"joints</h3><table>{head}{''.join(body)}</table>{more}")
    return "".join(parts)

