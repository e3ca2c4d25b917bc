"""dualadapt: dual adaptive control of robot manipulators.

The paper's dual adaptive controller (Slotine-Li regressor adaptation + adaptive fuzzy
friction compensation + a tanh robust term), its baselines, a compiled closed-loop simulator
and the metrics to compare them.

>>> import dualadapt as da
>>> scenario = da.paper_scenario()
>>> result = scenario.simulate("dual")
>>> print(da.compute_metrics(result).table())  # doctest: +SKIP
"""

from ._version import __version__
from .controllers import (
    CONTROLLERS,
    DEFAULT_GAINS,
    CompositeAdaptation,
    ComputedTorque,
    Controller,
    ControllerState,
    ControlOutput,
    FrictionFeedforward,
    FrictionRegressor,
    FuzzyFriction,
    Gains,
    LoweredTerm,
    ModelCompensation,
    RobustTanh,
    Safeguards,
    SlidingFeedback,
    Term,
    adaptive_fuzzy,
    composite,
    computed_torque,
    dual_adaptive,
    register_term,
    slotine_li,
)
from .friction import (
    Friction,
    FrictionModel,
    LuGre,
    NoFriction,
    SigmoidFriction,
    Stribeck,
    ViscousCoulomb,
    register_friction,
)
from .fuzzy import FuzzyBasis
from .layout import StateSpec
from .metrics import JointMetrics, Metrics, compute_metrics
from .models import RobotModel, TwoLinkArm, VendorGravity, register_robot
from .paper import paper_scenario
from .plant import Plant
from .plant_parts import Actuator, PlantEvent
from .realtime import MeasurementError, RealTimeController
from .result import DivergedError, SimulationResult, Status
from .scenario import Scenario
from .sensors import Sensor
from .simulate import simulate
from .trajectories import Quintic, Sinusoid, SumOfSines, Trajectory, register_reference

__all__ = [
    "__version__",
    "RobotModel", "TwoLinkArm", "VendorGravity", "register_robot",
    "FrictionModel", "register_friction", "Friction", "ViscousCoulomb", "Stribeck", "NoFriction", "LuGre",
    "SigmoidFriction",
    "FuzzyBasis",
    "Trajectory", "SumOfSines", "Sinusoid", "Quintic", "register_reference",
    "Controller", "ControllerState", "ControlOutput", "Term", "LoweredTerm", "StateSpec", "register_term",
    "ModelCompensation", "CompositeAdaptation", "FrictionRegressor", "ComputedTorque", "FuzzyFriction",
    "FrictionFeedforward", "SlidingFeedback", "RobustTanh",
    "Gains", "DEFAULT_GAINS", "Safeguards", "CONTROLLERS",
    "dual_adaptive", "slotine_li", "adaptive_fuzzy", "composite", "computed_torque",
    "Plant", "simulate", "SimulationResult", "Status", "DivergedError",
    "Metrics", "JointMetrics", "compute_metrics", "Actuator", "PlantEvent", "Sensor",
    "Scenario", "paper_scenario", "RealTimeController", "MeasurementError",
]
