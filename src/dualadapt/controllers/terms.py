r"""The terms a controller is built from.  A controller is the sum of its terms (see
:mod:`dualadapt.controllers.law` for the equations); each term validates its own gains.

==========================  ======================================================================
term                        torque contribution (and adaptive law)
==========================  ======================================================================
:class:`ModelCompensation`  :math:`Y(q,\dot q,\dot q_r,\ddot q_r)\hat a + y_0`; with ``gamma``:
                            :math:`\dot{\hat a} = -\Gamma Y^T s` (eq. 12)
:class:`ComputedTorque`     :math:`\hat D(\ddot q_d - K_v\dot e - K_p e) + \hat C\dot q + \hat G`
:class:`FuzzyFriction`      :math:`\hat F_i = \Theta_i^T\xi(\dot q_i)`; with ``rate``:
                            :math:`\dot\Theta_i = -\lambda_i^{-1} s_i\,\xi(\dot q_i)` (eq. 5)
:class:`FrictionFeedforward` a known friction model :math:`F(\dot q)`
:class:`SlidingFeedback`    :math:`-K_D s` (eq. 4)
:class:`RobustTanh`         :math:`-W\tanh(s/\phi)` (section V; :math:`\phi = 1` is the paper's)
==========================  ======================================================================
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .._validate import as_gain_matrix, as_nonnegative, as_positive_vector, is_diagonal
from ..friction import Friction
from ..fuzzy import FuzzyBasis
from .law import F_ADAPT_A, F_ADAPT_THETA, F_FEEDBACK, F_FRICTION, F_FUZZY, F_GAMMA_DIAGONAL, F_MODEL, F_ROBUST
from .law import MODEL_COMPUTED_TORQUE, MODEL_SLIDING

__all__ = [
    "format_gain",
    "Term",
    "ModelCompensation",
    "ComputedTorque",
    "FuzzyFriction",
    "FrictionFeedforward",
    "SlidingFeedback",
    "RobustTanh",
]


def format_gain(x: np.ndarray) -> str:
    """Short form of a gain for reports: ``5 I``, ``diag(1, 2)`` or the full matrix."""
    x = np.asarray(x)
    if x.ndim == 2 and np.allclose(x, np.diag(np.diag(x))):
        d = np.diag(x)
        return f"{d[0]:g} I" if np.allclose(d, d[0]) else "diag(" + ", ".join(f"{v:g}" for v in d) + ")"
    if x.ndim == 1:
        return f"{x[0]:g}" if np.allclose(x, x[0]) else "[" + ", ".join(f"{v:g}" for v in x) + "]"
    return np.array2string(x, precision=4)


class Term:
    """Base of controller terms: ``lower`` writes the term's validated data for the law."""

    slot: str = ""

    def lower(self, n: int, p: int, data: dict[str, Any]) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def describe(self, data: dict[str, Any]) -> str:  # pragma: no cover - abstract
        raise NotImplementedError


@dataclass(frozen=True)
class ModelCompensation(Term):
    """Regressor model compensation :math:`Y\\hat a + y_0`, adapted when ``gamma`` is given.

    Parameters
    ----------
    gamma : float, vector or (p, p) matrix, optional
        Adaptation gain :math:`\\Gamma` (symmetric positive definite).  ``None``: the estimate
        stays at the controller model's parameters (a fixed nominal model).
    sigma : float
        Sigma-modification (leakage) :math:`\\dot{\\hat a} = -\\Gamma(Y^T s + \\sigma \\hat a)`;
        0 (default) is the paper's plain law.
    dead_zone : float
        No adaptation while :math:`\\max_i |s_i| <` ``dead_zone`` (0: none).
    bounds : (lower, upper), optional
        Projection of :math:`\\hat a` onto the box ``lower <= a^ <= upper`` (arrays of length p;
        ``-inf``/``inf`` leave a component free).  The estimate never leaves the box.
    """

    gamma: Any = None
    sigma: float = 0.0
    dead_zone: float = 0.0
    bounds: Any = None
    slot = "model"

    def lower(self, n, p, data):
        data["flags"][F_MODEL] = MODEL_SLIDING
        if self.gamma is not None:
            gamma = as_gain_matrix("gamma (adaptation gain Gamma)", self.gamma, p)
            data["gamma"] = gamma
            data["flags"][F_ADAPT_A] = 1
            data["flags"][F_GAMMA_DIAGONAL] = int(is_diagonal(gamma))
        elif self.sigma or self.dead_zone or self.bounds is not None:
            raise ValueError("ModelCompensation: sigma, dead_zone and bounds need an adaptation gain gamma")
        data["leak"][0] = as_nonnegative("sigma (leakage of the a^ law)", self.sigma)
        data["dead_zone"][0] = as_nonnegative("dead_zone (of the a^ law)", self.dead_zone)
        if self.bounds is not None:
            try:
                lo, hi = self.bounds
            except (TypeError, ValueError):
                raise ValueError(f"bounds must be a pair (lower, upper) of length-{p} arrays, got {self.bounds!r}") from None
            lo = np.broadcast_to(np.asarray(lo, dtype=np.float64), (p,)).copy()
            hi = np.broadcast_to(np.asarray(hi, dtype=np.float64), (p,)).copy()
            if np.any(np.isnan(lo)) or np.any(np.isnan(hi)) or np.any(lo > hi):
                raise ValueError(f"bounds need lower <= upper in every component, got {lo.tolist()}, {hi.tolist()}")
            data["a_lo"], data["a_hi"] = lo, hi

    def describe(self, data):
        g = "fixed nominal model" if self.gamma is None else f"Gamma = {format_gain(data['gamma'])}"
        extra = []
        if self.sigma:
            extra.append(f"sigma = {self.sigma:g}")
        if self.dead_zone:
            extra.append(f"dead zone |s| < {self.dead_zone:g}")
        if self.bounds is not None:
            extra.append("projection onto [" + ", ".join(f"{lo:g}..{hi:g}" for lo, hi in zip(data["a_lo"], data["a_hi"])) + "]")
        return f"model compensation Y a^ + y0 ({g}{''.join('; ' + e for e in extra)})"


@dataclass(frozen=True)
class ComputedTorque(Term):
    """Computed torque :math:`\\hat D(\\ddot q_d - K_v\\dot e - K_p e) + \\hat C\\dot q + \\hat G`
    with the controller's (fixed) nominal model; no friction compensation unless a
    :class:`FrictionFeedforward` term is added."""

    kp: Any = 25.0
    kv: Any = 10.0
    slot = "model"

    def lower(self, n, p, data):
        data["flags"][F_MODEL] = MODEL_COMPUTED_TORQUE
        data["kp"] = as_gain_matrix("kp (computed-torque stiffness Kp)", self.kp, n)
        data["kv"] = as_gain_matrix("kv (computed-torque damping Kv)", self.kv, n)

    def describe(self, data):
        return f"computed torque with fixed nominal model (Kp = {format_gain(data['kp'])}, Kv = {format_gain(data['kv'])})"


@dataclass(frozen=True)
class FuzzyFriction(Term):
    """Fuzzy friction compensator :math:`\\Theta_i^T\\xi(\\dot q_i)`, adapted when ``rate`` is given.

    Parameters
    ----------
    basis : FuzzyBasis
        The Gaussian sets (default: the paper's five).
    rate : float or vector, optional
        Learning rate :math:`1/\\lambda_i` per joint (> 0).  ``None``: :math:`\\Theta` stays fixed.
    theta0 : array_like (n, m), optional
        Initial weights :math:`\\Theta(0)` (default zeros).
    sigma : float
        Sigma-modification :math:`\\dot\\Theta_i = -\\lambda_i^{-1}(s_i\\xi + \\sigma\\Theta_i)` (0: none).
    dead_zone : float
        No adaptation while :math:`\\max_i |s_i| <` ``dead_zone`` (0: none).
    """

    basis: FuzzyBasis | None = None
    rate: Any = None
    theta0: Any = None
    sigma: float = 0.0
    dead_zone: float = 0.0
    slot = "fuzzy"

    def resolved_basis(self, n: int) -> FuzzyBasis:
        basis = FuzzyBasis.paper(n) if self.basis is None else self.basis
        if basis.n_joints != n:
            raise ValueError(f"FuzzyFriction basis has {basis.n_joints} joints, the controller model has {n}")
        return basis

    def initial_theta(self, n: int) -> np.ndarray:
        basis = self.resolved_basis(n)
        if self.theta0 is None:
            return np.zeros((n, basis.n_sets))
        th = np.array(self.theta0, dtype=np.float64)
        if th.shape != (n, basis.n_sets) or not np.all(np.isfinite(th)):
            raise ValueError(f"FuzzyFriction.theta0 must be finite with shape {(n, basis.n_sets)}, got {th.shape}")
        return th

    def lower(self, n, p, data):
        basis = self.resolved_basis(n)
        data["flags"][F_FUZZY] = 1
        data["centres"] = basis.centres
        data["widths"] = basis.widths
        data["grid"] = basis.grid
        data["grid_step"] = basis.grid_step
        if self.rate is not None:
            data["rate"] = as_positive_vector("rate (fuzzy learning rate 1/lambda_i)", self.rate, n)
            data["flags"][F_ADAPT_THETA] = 1
        elif self.sigma or self.dead_zone:
            raise ValueError("FuzzyFriction: sigma and dead_zone need a learning rate")
        data["leak"][1] = as_nonnegative("sigma (leakage of the Theta law)", self.sigma)
        data["dead_zone"][1] = as_nonnegative("dead_zone (of the Theta law)", self.dead_zone)

    def describe(self, data):
        r = "fixed" if self.rate is None else f"1/lambda = {format_gain(data['rate'])}"
        if self.sigma:
            r += f"; sigma = {self.sigma:g}"
        if self.dead_zone:
            r += f"; dead zone |s| < {self.dead_zone:g}"
        c = data["centres"][0]
        return f"fuzzy friction, {c.shape[0]} Gaussian sets per joint on [{c.min():.3g}, {c.max():.3g}] rad/s ({r})"


@dataclass(frozen=True)
class FrictionFeedforward(Term):
    """Feed forward a known friction model :math:`F(\\dot q)` (for an exact-model check)."""

    friction: Friction
    slot = "friction"

    def lower(self, n, p, data):
        if self.friction.n_joints != n:
            raise ValueError(f"FrictionFeedforward friction has {self.friction.n_joints} joints, expected {n}")
        data["flags"][F_FRICTION] = 1
        data["friction"] = self.friction.table

    def describe(self, data):
        return "known friction feedforward"


@dataclass(frozen=True)
class SlidingFeedback(Term):
    """:math:`-K_D s` with :math:`K_D` symmetric positive definite (eq. 4)."""

    kd: Any = 50.0
    slot = "feedback"

    def lower(self, n, p, data):
        data["kd"] = as_gain_matrix("kd (feedback gain K_D)", self.kd, n)
        data["flags"][F_FEEDBACK] = 1

    def describe(self, data):
        return f"feedback -K_D s (K_D = {format_gain(data['kd'])})"


@dataclass(frozen=True)
class RobustTanh(Term):
    """Robust term :math:`-W\\tanh(s/\\phi)`, ``W`` and ``phi`` per joint (> 0)."""

    w: Any = 0.5
    phi: Any = 0.05
    slot = "robust"

    def lower(self, n, p, data):
        data["w"] = as_positive_vector("w (robust gain W)", self.w, n)
        data["phi"] = as_positive_vector("phi (boundary layer width)", self.phi, n)
        data["flags"][F_ROBUST] = 1

    def describe(self, data):
        return f"robust -W tanh(s/phi) (W = {format_gain(data['w'])}, phi = {format_gain(data['phi'])})"
