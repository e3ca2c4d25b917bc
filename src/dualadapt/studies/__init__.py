"""Studies of many runs: Monte-Carlo studies and sweeps of a scenario (the engine,
:mod:`~dualadapt.studies.montecarlo`; the ``KEY=DIST:SPREAD`` and ``KEY=V1,V2`` grammar,
:mod:`~dualadapt.studies.perturbations`; a sweep's rows, :mod:`~dualadapt.studies.sweeps`), the
SQLite table their rows stream into (:mod:`~dualadapt.studies.table`), the pools they run on
(:mod:`~dualadapt.studies.pools`: local processes or Dask), their figures and page
(:mod:`~dualadapt.studies.figures`, matplotlib; :mod:`~dualadapt.studies.report`), and the
long-horizon drift study (:mod:`~dualadapt.studies.drift`).

The face hands on what a study is run with from Python; the figures need the ``plot`` extra and
are imported where they are drawn."""

from .drift import run_drift_study
from .montecarlo import StudySpec, format_summary, make_spec, run_study, summarize
from .perturbations import Perturbation, StudyError, parse_perturbation, parse_sweep
from .pools import DaskPool, LocalPool, PoolError
from .sweeps import format_sweep, sweep_rows
from .table import StudyTable, count_rows

__all__ = ["StudySpec", "make_spec", "run_study", "summarize", "format_summary", "StudyError", "Perturbation",
           "parse_perturbation", "parse_sweep", "LocalPool", "DaskPool", "PoolError", "StudyTable", "count_rows",
           "sweep_rows", "format_sweep", "run_drift_study"]
