"""Controllers: a nominal model, Lambda and a sum of terms that each own their piece of the law."""

from .controller import Controller, ControllerState, ControlOutput
from .presets import (
    CONTROLLERS,
    DEFAULT_GAINS,
    Gains,
    Safeguards,
    adaptive_fuzzy,
    composite,
    computed_torque,
    dual_adaptive,
    slotine_li,
)
from .term import BuildContext, LoweredTerm, Term, register_term, term_class, term_kinds
from .terms import (
    CompositeAdaptation,
    ComputedTorque,
    FrictionFeedforward,
    FrictionRegressor,
    FuzzyFriction,
    ModelCompensation,
    RobustTanh,
    SlidingFeedback,
)

__all__ = [
    "Controller",
    "ControllerState",
    "ControlOutput",
    "Term",
    "LoweredTerm",
    "BuildContext",
    "register_term",
    "term_kinds",
    "term_class",
    "ModelCompensation",
    "CompositeAdaptation",
    "FrictionRegressor",
    "ComputedTorque",
    "FuzzyFriction",
    "FrictionFeedforward",
    "SlidingFeedback",
    "RobustTanh",
    "Gains",
    "DEFAULT_GAINS",
    "Safeguards",
    "dual_adaptive",
    "slotine_li",
    "adaptive_fuzzy",
    "composite",
    "computed_torque",
    "CONTROLLERS",
]
