r"""Gains that are tuned, not guessed: a multi-objective Optuna study over one controller's gains
(``dualadapt tune``; ``pip install 'dualadapt[tune]'``).  What is searched and how a trial is
scored: :mod:`~dualadapt.tuning.setup`; the study: :mod:`~dualadapt.tuning.study`; the front
and the chosen point: :mod:`~dualadapt.tuning.front`; the files: :mod:`~dualadapt.tuning.report`.

Every gain of the controller is searched, log-uniformly from a tenth to ten times its value in the
scenario (a vector or matrix gain by a factor on it), unless the scenario's ``[tune]`` table gives a
range.  A trial runs the scenario with the trial's gains and scores each objective, a metric of
:mod:`dualadapt.metrics` taken on its worst joint (by default the second-half RMS error and the
RMS torque).  With ``robust = M`` it runs the scenario and ``M`` Monte-Carlo perturbations of its
arm (the scenario's ``[montecarlo]`` perturbations, fixed for the whole study) and scores each
objective by a quantile (90 %) of the ``M + 1`` runs.  A trial is infeasible (Optuna's constraints)
if a run diverges or its torque reaches the actuator's limit.

The study lives in ``DIR/study.db`` (Optuna's RDB storage on SQLite; ``optuna-dashboard
sqlite:///DIR/study.db`` opens it).  Running the same command again resumes it: a trial that a
killed run left unfinished is run again once, and the study stops at the asked number of finished
trials.  The default gains are the first trial, so the front can be read against them.

The chosen trade-off (``best.toml``): among the feasible points of the Pareto front that beat the
default gains on every joint of every objective, the one with the largest geometric-mean
improvement over them; where no point does, the front's point nearest the ideal one (the least sum
of the objectives' logarithms, each relative to its best on the front), and the outputs say so.
"""

from .front import best_document, choose, pareto_front
from .report import format_summary, write_outputs
from .setup import DEFAULT_OBJECTIVES, Gain, TuneError, TuneSetup, make_setup
from .study import run_tuning

__all__ = ["Gain", "TuneError", "TuneSetup", "make_setup", "run_tuning", "pareto_front", "choose", "best_document",
           "write_outputs", "format_summary", "DEFAULT_OBJECTIVES"]
