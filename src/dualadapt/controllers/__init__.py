"""Controllers: a nominal model, Lambda and a sum of terms."""

from .controller import Controller, ControllerState, ControlOutput
from .presets import (
    CONTROLLERS,
    DEFAULT_GAINS,
    Gains,
    Safeguards,
    adaptive_fuzzy,
    computed_torque,
    dual_adaptive,
    slotine_li,
)
from .terms import (
    ComputedTorque,
    FrictionFeedforward,
    FuzzyFriction,
    ModelCompensation,
    RobustTanh,
    SlidingFeedback,
    Term,
)

__all__ = [
    "Controller",
    "ControllerState",
    "ControlOutput",
    "Term",
    "ModelCompensation",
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
    "computed_torque",
    "CONTROLLERS",
]
