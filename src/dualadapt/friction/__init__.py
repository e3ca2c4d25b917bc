"""Joint friction models: each one object with its kernel and, where it has one, its own state
(:mod:`dualadapt.friction.model`); the Stribeck family, the paper's viscous + Coulomb model
among them (:mod:`dualadapt.friction.stribeck`); LuGre (:mod:`dualadapt.friction.lugre`); the
sigmoid the Panda was identified with (:mod:`dualadapt.friction.sigmoid`)."""

from .lugre import LuGre, lugre_friction
from .model import FrictionModel, friction_builder, friction_kinds, register_friction
from .sigmoid import PANDA as PANDA_FRICTION
from .sigmoid import SigmoidFriction, sigmoid_column, sigmoid_friction
from .stribeck import Friction, NoFriction, Stribeck, ViscousCoulomb, stribeck_friction

__all__ = ["FrictionModel", "register_friction", "friction_kinds", "friction_builder",
           "Friction", "ViscousCoulomb", "Stribeck", "NoFriction", "stribeck_friction", "LuGre", "lugre_friction",
           "SigmoidFriction", "sigmoid_friction", "sigmoid_column", "PANDA_FRICTION"]
