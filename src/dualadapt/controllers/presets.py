"""The paper's controllers and its baselines, as compositions of terms.

=================  ============================================================================
name               terms
=================  ============================================================================
``dual``           the paper's dual adaptive law: adaptive model compensation + adaptive fuzzy
                   friction + ``-K_D s`` + ``-W tanh(s/phi)``
``slotine_li``     adaptive model compensation + ``-K_D s`` (Slotine and Li, 1987)
``fuzzy``          fixed nominal model + adaptive fuzzy friction + ``-K_D s`` + robust term
``composite``      composite adaptive model compensation (the tracking and a filtered torque
                   prediction error drive ``a^``) + ``-K_D s`` (Slotine and Li, 1989)
``ctc``            computed torque with the fixed nominal model, no friction compensation
                   (the paper's comparison, Figs 7-10)
=================  ============================================================================

Every preset takes the controller's own nominal model (its parameters are ``a_hat(0)``) and
the gains; :data:`DEFAULT_GAINS` are the project's defaults, stated here once (the paper gives
none, NOTES.md).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

from ..friction import Friction
from ..fuzzy import FuzzyBasis
from ..models.base import RobotModel
from .controller import Controller
from .terms import (
    CompositeAdaptation,
    ComputedTorque,
    FrictionFeedforward,
    FuzzyFriction,
    ModelCompensation,
    RobustTanh,
    SlidingFeedback,
)

__all__ = [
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


@dataclass(frozen=True)
class Gains:
    """Gains of the built-in controllers (scalars mean ``k I``; vectors and matrices allowed).

    ``lam``: Lambda of ``s = de + Lambda e``; ``kd``: K_D; ``gamma``: Gamma of
    ``da^/dt = -Gamma Y^T s``; ``fuzzy_rate``: 1/lambda_i of eq. 5; ``w``, ``phi``: robust term
    ``W tanh(s/phi)``; ``kp``, ``kv``: computed torque (Kp = Lambda^2, Kv = 2 Lambda gives the
    same error bandwidth, a double pole at -5).
    """

    lam: Any = 5.0
    kd: Any = 50.0
    gamma: Any = 2.0
    fuzzy_rate: Any = 20.0
    w: Any = 0.5
    phi: Any = 0.05
    kp: Any = 25.0
    kv: Any = 10.0


DEFAULT_GAINS = Gains()


@dataclass(frozen=True)
class Safeguards:
    """Opt-in protections of the adaptive laws (docs/safeguards.md); the defaults are the
    paper's plain laws.

    ``sigma``, ``dead_zone``, ``bounds``: of the a^ law (see :class:`ModelCompensation`);
    ``fuzzy_sigma``, ``fuzzy_dead_zone``: of the Theta law (see :class:`FuzzyFriction`);
    ``anti_windup``: hold both while the actuator saturates (each adaptive term's own option).
    """

    sigma: float = 0.0
    dead_zone: float = 0.0
    bounds: Any = None
    fuzzy_sigma: float = 0.0
    fuzzy_dead_zone: float = 0.0
    anti_windup: bool = False


NO_SAFEGUARDS = Safeguards()


def _model_term(gains: Gains, sg: Safeguards) -> ModelCompensation:
    return ModelCompensation(gamma=gains.gamma, sigma=sg.sigma, dead_zone=sg.dead_zone, bounds=sg.bounds,
                             anti_windup=sg.anti_windup)


def _fuzzy_term(gains: Gains, sg: Safeguards, basis, theta0) -> FuzzyFriction:
    return FuzzyFriction(basis=basis, rate=gains.fuzzy_rate, theta0=theta0, sigma=sg.fuzzy_sigma,
                         dead_zone=sg.fuzzy_dead_zone, anti_windup=sg.anti_windup)


def dual_adaptive(model: RobotModel, gains: Gains = DEFAULT_GAINS, *, basis: FuzzyBasis | None = None,
                  theta0=None, safeguards: Safeguards = NO_SAFEGUARDS, name: str = "dual") -> Controller:
    """The paper's dual adaptive controller (section V, final law):
    ``tau = Y a^ + y0 + F^(dq | Theta) - K_D s - W tanh(s/phi)`` with eqs. 5 and 12."""
    return Controller(
        model,
        (
            _model_term(gains, safeguards),
            _fuzzy_term(gains, safeguards, basis, theta0),
            SlidingFeedback(kd=gains.kd),
            RobustTanh(w=gains.w, phi=gains.phi),
        ),
        lam=gains.lam,
        name=name,
    )


def slotine_li(model: RobotModel, gains: Gains = DEFAULT_GAINS, *, safeguards: Safeguards = NO_SAFEGUARDS,
               name: str = "slotine_li") -> Controller:
    """Slotine-Li adaptive control: ``tau = Y a^ + y0 - K_D s``, ``da^/dt = -Gamma Y^T s``."""
    if safeguards.fuzzy_sigma or safeguards.fuzzy_dead_zone:
        raise ValueError("slotine_li has no fuzzy term: fuzzy_sigma and fuzzy_dead_zone do not apply")
    return Controller(model, (_model_term(gains, safeguards), SlidingFeedback(kd=gains.kd)),
                      lam=gains.lam, name=name)


def adaptive_fuzzy(model: RobotModel, gains: Gains = DEFAULT_GAINS, *, basis: FuzzyBasis | None = None,
                   theta0=None, safeguards: Safeguards = NO_SAFEGUARDS, name: str = "fuzzy") -> Controller:
    """Adaptive fuzzy control on a fixed nominal model:
    ``tau = Y a_nom + y0 + F^(dq | Theta) - K_D s - W tanh(s/phi)``, eq. 5 only."""
    if safeguards.sigma or safeguards.dead_zone or safeguards.bounds is not None:
        raise ValueError("fuzzy keeps a fixed model: sigma, dead_zone and bounds (of the a^ law) do not apply")
    return Controller(
        model,
        (
            ModelCompensation(gamma=None),
            _fuzzy_term(gains, safeguards, basis, theta0),
            SlidingFeedback(kd=gains.kd),
            RobustTanh(w=gains.w, phi=gains.phi),
        ),
        lam=gains.lam,
        name=name,
    )


def composite(model: RobotModel, gains: Gains = DEFAULT_GAINS, *, safeguards: Safeguards = NO_SAFEGUARDS,
              name: str = "composite") -> Controller:
    """Composite adaptive control: ``tau = Y a^ + y0 - K_D s`` with
    ``da^/dt = -Gamma (Y^T s + W^T eps)``, ``eps`` the filtered torque prediction error
    (:class:`CompositeAdaptation` with its default filter and a constant gain)."""
    if safeguards.sigma or safeguards.dead_zone or safeguards.fuzzy_sigma or safeguards.fuzzy_dead_zone:
        raise ValueError("composite takes bounds and anti_windup; sigma and dead zones do not apply")
    return Controller(model, (CompositeAdaptation(gamma=gains.gamma, bounds=safeguards.bounds,
                                                  anti_windup=safeguards.anti_windup),
                              SlidingFeedback(kd=gains.kd)), lam=gains.lam, name=name)


def computed_torque(model: RobotModel, gains: Gains = DEFAULT_GAINS, *, friction: Friction | None = None,
                    safeguards: Safeguards = NO_SAFEGUARDS, name: str = "ctc") -> Controller:
    """Computed torque ``tau = D^(ddq_d - Kv de - Kp e) + C^ dq + G^`` with the fixed nominal
    model; ``friction`` adds a known friction feedforward (none in the paper's baseline).  It has
    no state, so anti-windup changes nothing."""
    if safeguards != NO_SAFEGUARDS and safeguards != Safeguards(anti_windup=safeguards.anti_windup):
        raise ValueError("computed torque does not adapt: adaptation safeguards do not apply")
    terms = (ComputedTorque(kp=gains.kp, kv=gains.kv),)
    if friction is not None:
        terms += (FrictionFeedforward(friction),)
    return Controller(model, terms, lam=gains.lam, name=name)


#: The built-in controllers by name.
CONTROLLERS: dict[str, Callable[..., Controller]] = {
    "dual": dual_adaptive,
    "slotine_li": slotine_li,
    "fuzzy": adaptive_fuzzy,
    "composite": composite,
    "ctc": computed_torque,
}
