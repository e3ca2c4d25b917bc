"""Identification of a robot from its own logs: reading and checking a log (:mod:`.log`), the
signals a fit uses (:mod:`.signals`: resampling, zero-phase filtering, derivatives), the stacked
regressor with friction columns (:mod:`.regressor`), the batch fits (:mod:`.fit`: identifiable
parameters, unconstrained and physically consistent least squares), the composite law's online
estimator replayed on a log (:mod:`.replay`), logs the package simulates (:mod:`.simulated`) and
what ``dualadapt identify`` and ``replay`` write (:mod:`.output`)."""

from .fit import FITS, Fit, Identification, identify
from .log import FORMATS, LogError, RobotLog, load_log
from .regressor import FRICTION_MODELS, FrictionColumns, stacked
from .signals import Signals, choose_cutoff, prepare
from .simulated import simulated_log

__all__ = ["identify", "Identification", "Fit", "FITS", "load_log", "RobotLog", "LogError", "FORMATS",
           "FrictionColumns", "FRICTION_MODELS", "stacked", "Signals", "prepare", "choose_cutoff", "simulated_log"]
