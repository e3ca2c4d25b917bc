"""Learning the arm: which adaptive law learns its parameters and its friction
(:mod:`~dualadapt.learning.study`, ``dualadapt study learning``; its table, figures and page in
:mod:`~dualadapt.learning.report`), and the exciting references that let them be learnt
(:mod:`~dualadapt.learning.excitation`, ``dualadapt excite``)."""

from .excitation import ExcitationLimits, condition_number, exciting_reference, fourier_reference, stacked_regressor
from .report import format_table, verdicts
from .study import CASES, CONTROLLERS, Case, run_learning_study

__all__ = ["run_learning_study", "CASES", "CONTROLLERS", "Case", "format_table", "verdicts", "exciting_reference",
           "fourier_reference", "condition_number", "stacked_regressor", "ExcitationLimits"]
