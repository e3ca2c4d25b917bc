"""The paper's controllers and its baselines, as compositions of terms.

=================  ============================================================================
name               terms
=================  ============================================================================
``dual``           the paper's dual adaptive law: adaptive model compensation + adaptive fuzzy
                   friction + ``-K_D s`` + ``-W tanh(s/phi)``
``slotine_li``     adaptive model compensation + ``-K_D s`` (Slotine and Li, 1987)
``fuzzy``          fixed nominal model + adaptive fuzzy friction + ``-K_D s`` + robust term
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
from .terms import ComputedTorque, FrictionFeedforward, FuzzyFriction, ModelCompensation, RobustTanh, SlidingFeedback

__all__ = [
    "Gains",
    "DEFAULT_GAINS",
    "dual_adaptive",
    "slotine_li",
    "adaptive_fuzzy",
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


def dual_adaptive(model: RobotModel, gains: Gains = DEFAULT_GAINS, *, basis: FuzzyBasis | None = None,
                  theta0=None, name: str = "dual") -> Controller:
    """The paper's dual adaptive controller (section V, final law):
    ``tau = Y a^ + y0 + F^(dq | Theta) - K_D s - W tanh(s/phi)`` with eqs. 5 and 12."""
    return Controller(
        model,
        (
            ModelCompensation(gamma=gains.gamma),
            FuzzyFriction(basis=basis, rate=gains.fuzzy_rate, theta0=theta0),
            SlidingFeedback(kd=gains.kd),
            RobustTanh(w=gains.w, phi=gains.phi),
        ),
        lam=gains.lam,
        name=name,
    )


def slotine_li(model: RobotModel, gains: Gains = DEFAULT_GAINS, *, name: str = "slotine_li") -> Controller:
    """Slotine-Li adaptive control: ``tau = Y a^ + y0 - K_D s``, ``da^/dt = -Gamma Y^T s``."""
    return Controller(model, (ModelCompensation(gamma=gains.gamma), SlidingFeedback(kd=gains.kd)),
                      lam=gains.lam, name=name)


def adaptive_fuzzy(model: RobotModel, gains: Gains = DEFAULT_GAINS, *, basis: FuzzyBasis | None = None,
                   theta0=None, name: str = "fuzzy") -> Controller:
    """Adaptive fuzzy control on a fixed nominal model:
    ``tau = Y a_nom + y0 + F^(dq | Theta) - K_D s - W tanh(s/phi)``, eq. 5 only."""
    return Controller(
        model,
        (
            ModelCompensation(gamma=None),
            FuzzyFriction(basis=basis, rate=gains.fuzzy_rate, theta0=theta0),
            SlidingFeedback(kd=gains.kd),
            RobustTanh(w=gains.w, phi=gains.phi),
        ),
        lam=gains.lam,
        name=name,
    )


def computed_torque(model: RobotModel, gains: Gains = DEFAULT_GAINS, *, friction: Friction | None = None,
                    name: str = "ctc") -> Controller:
    """Computed torque ``tau = D^(ddq_d - Kv de - Kp e) + C^ dq + G^`` with the fixed nominal
    model; ``friction`` adds a known friction feedforward (none in the paper's baseline)."""
    terms = (ComputedTorque(kp=gains.kp, kv=gains.kv),)
    if friction is not None:
        terms += (FrictionFeedforward(friction),)
    return Controller(model, terms, lam=gains.lam, name=name)


#: The built-in controllers by name.
CONTROLLERS: dict[str, Callable[..., Controller]] = {
    "dual": dual_adaptive,
    "slotine_li": slotine_li,
    "fuzzy": adaptive_fuzzy,
    "ctc": computed_torque,
}
