"""What a run leaves behind: its folder, written all or nothing (:mod:`~dualadapt.report.output`:
``scenario.toml``, the metrics, the time series), its figures (:mod:`~dualadapt.report.figures`,
matplotlib), the filmstrip of a MuJoCo run (:mod:`~dualadapt.report.filmstrip`) and the
self-contained ``report.html`` (:mod:`~dualadapt.report.page`).

The face hands on the folder and the page; the figures and the filmstrip need the ``plot`` and
``mujoco`` extras and are imported where they are drawn."""

from .output import RunSummary, staged_folder, write_run
from .page import render_report, write_report

__all__ = ["write_run", "RunSummary", "staged_folder", "render_report", "write_report"]
