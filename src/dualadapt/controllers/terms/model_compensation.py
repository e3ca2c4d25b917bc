r"""Regressor model compensation, adapted by the Slotine-Li law (paper, eq. 12).

.. math::

    \tau_{\text{model}} = Y(q, \dot q, \dot q_r, \ddot q_r)\,\hat a + y_0
    = \hat D\ddot q_r + \hat C\dot q_r + \hat G,
    \qquad
    \dot{\hat a} = -\Gamma\bigl(Y^T s + \sigma\hat a\bigr)

with the opt-in safeguards of ``docs/safeguards.md``: sigma-modification (leakage
:math:`\sigma`, 0 is the paper's plain law), a dead zone (no adaptation while
:math:`\max_i |s_i| < \delta`), projection onto a box (no component of :math:`\dot{\hat a}`
pointing out of it at its faces, and the estimate clamped into it after each step) and
anti-windup (the estimate holds while the actuator saturates).  Without ``gamma`` the estimate
stays at the controller model's parameters: a fixed nominal model with no state.

With ``geometry = "natural"`` or ``"log_cholesky"`` (a URDF robot) the same tracking gradient
:math:`g = Y^T s` moves the estimate by the natural law
:math:`\dot{\hat J}_b = -\gamma_b\hat J_b S_b(g)\hat J_b` of Lee, Wensing and Park, or by the
Euclidean law in each body's log-Cholesky parameters :math:`\dot\theta = -\Gamma_\theta
\mathcal J^T g` (Rucker and Wensing), and every body stays physical at every sample
(:mod:`~dualadapt.controllers.terms.geometry`).  The state is then ``log_cholesky``
(:math:`\theta`, ten a body) and a result reports ``a_hat`` :math:`= \pi(\theta)` beside it.

References
----------
Slotine, J.-J. E. and Li, W., "On the adaptive control of robot manipulators", IJRR 6(3), 1987.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Annotated, Any, ClassVar, Literal

import numpy as np
from pydantic import BaseModel, Field

from ..._jit import bound_template, higher_order, unbound
from ..._linalg import matvec_add, max_abs
from ..._schema import Gain, strict_config
from ..._validate import as_gain_matrix, as_nonnegative, is_diagonal
from ...layout import StateSpec
from ..term import LoweredTerm, Term, format_gain, register_term
from .geometry import (
    BODY_PARAMETERS,
    body_params,
    consistent_gain,
    consistent_rate,
    consistent_scratch,
    consistent_state,
    geometry_code,
    physical_estimates,
)

__all__ = ["ModelCompensation"]

REGRESSOR = unbound("REGRESSOR")
N_JOINTS = unbound("N_JOINTS")
N_PARAMS = unbound("N_PARAMS")
#: bound per term: 1 for the natural law, 0 for the log-Cholesky one (:func:`_consistent_model`)
NATURAL_LAW = unbound("NATURAL_LAW")


@higher_order
def _fixed_model(S, d, z, dz, w, tau, fhat):
    """``tau += Y a + y0`` with the model's fixed parameters ``d.a``."""
    n, p = N_JOINTS, N_PARAMS
    Y, y0 = w.Y, w.y0
    REGRESSOR(S.q, S.dq, S.dq_r, S.ddq_r, S.constants, Y, y0)
    for i in range(n):
        tau[i] += y0[i]
    matvec_add(Y, d.a, 1.0, tau, n, p)


@higher_order
def _adaptive_model(S, d, z, dz, w, tau, fhat):
    """``tau += Y a^ + y0`` and ``dz.a_hat = d a^/dt``; ``d``: ``sigma``, ``dead_zone``,
    ``diagonal`` (1 where Gamma is), ``gamma`` (p x p), ``lower`` and ``upper`` (p)."""
    n, p = N_JOINTS, N_PARAMS
    Y, y0, g = w.Y, w.y0, w.g
    a, da = z.a_hat, dz.a_hat
    s = S.s
    REGRESSOR(S.q, S.dq, S.dq_r, S.ddq_r, S.constants, Y, y0)
    for i in range(n):
        tau[i] += y0[i]
    matvec_add(Y, a, 1.0, tau, n, p)
    if max_abs(s, n) >= d.dead_zone:
        # g = Y^T s + sigma a^;  da = -Gamma g
        sigma = d.sigma
        for j in range(p):
            acc = sigma * a[j]
            for i in range(n):
                acc += Y[i, j] * s[i]
            g[j] = acc
        gamma, lo, hi = d.gamma, d.lower, d.upper
        diagonal = d.diagonal != 0.0
        for k in range(p):
            if diagonal:  # the usual case: p products, not p^2 (4900 for a 7-joint arm)
                acc = -gamma[k, k] * g[k]
            else:
                acc = 0.0
                for j in range(p):
                    acc -= gamma[k, j] * g[j]
            # projection: no motion out of the box [lo, hi]
            if (a[k] >= hi[k] and acc > 0.0) or (a[k] <= lo[k] and acc < 0.0):
                acc = 0.0
            da[k] = acc
    else:
        for j in range(p):
            da[j] = 0.0


@higher_order
def _plain_adaptive_model(S, d, z, dz, w, tau, fhat):
    """The paper's law with none of the safeguards and a diagonal Gamma (the usual case):
    ``tau += Y a^ + y0`` and ``da^/dt = -Gamma Y^T s``; ``d.gamma = diag(Gamma)``."""
    n, p = N_JOINTS, N_PARAMS
    Y, y0 = w.Y, w.y0
    gamma, da = d.gamma, dz.a_hat
    s = S.s
    REGRESSOR(S.q, S.dq, S.dq_r, S.ddq_r, S.constants, Y, y0)
    for i in range(n):
        tau[i] += y0[i]
    matvec_add(Y, z.a_hat, 1.0, tau, n, p)
    for j in range(p):
        acc = 0.0
        for i in range(n):
            acc += Y[i, j] * s[i]
        da[j] = -gamma[j] * acc


@higher_order
def _consistent_model(S, d, z, dz, w, tau, fhat):
    """``tau += Y pi(theta) + y0`` and ``dz.log_cholesky``: the natural or the log-Cholesky law
    driven by ``Y^T s`` (``d``: ``dead_zone``, ``diagonal``, ``gamma``)."""
    n, p = N_JOINTS, N_PARAMS
    Y, y0, a, g = w.Y, w.y0, w.a, w.g
    th, dth = z.log_cholesky, dz.log_cholesky
    U, J, V = w.U, w.J, w.V
    s = S.s
    for o in range(0, p, BODY_PARAMETERS):
        body_params(th, a, o, U, J)
    REGRESSOR(S.q, S.dq, S.dq_r, S.ddq_r, S.constants, Y, y0)
    for i in range(n):
        tau[i] += y0[i]
    matvec_add(Y, a, 1.0, tau, n, p)
    if max_abs(s, n) >= d.dead_zone:
        for j in range(p):
            acc = 0.0
            for i in range(n):
                acc += Y[i, j] * s[i]
            g[j] = acc
        consistent_rate(NATURAL_LAW, th, g, d.gamma, d.diagonal != 0.0, dth, w.jac, w.gt, U, J, V, p)
    else:
        for j in range(p):
            dth[j] = 0.0


def _bounds(bounds, p: int):
    try:
        lo, hi = bounds
    except (TypeError, ValueError):
        raise ValueError(f"bounds must be a pair (lower, upper) of length-{p} arrays, got {bounds!r}") from None
    try:
        lo = np.broadcast_to(np.asarray(lo, dtype=np.float64), (p,)).copy()
        hi = np.broadcast_to(np.asarray(hi, dtype=np.float64), (p,)).copy()
    except ValueError:
        raise ValueError(f"bounds must be a pair (lower, upper) of length-{p} arrays, got {bounds!r}") from None
    if np.any(np.isnan(lo)) or np.any(np.isnan(hi)) or np.any(lo > hi):
        raise ValueError(f"bounds need lower <= upper in every component, got {lo.tolist()}, {hi.tolist()}")
    return lo, hi


class ModelCompensationSpec(BaseModel):
    model_config = strict_config()
    gamma: Gain | None = None
    sigma: Annotated[float, Field(ge=0, allow_inf_nan=False)] = 0.0
    dead_zone: Annotated[float, Field(ge=0, allow_inf_nan=False)] = 0.0
    #: projection bounds by the model's parameter names (others free)
    lower: dict[str, float] | None = None
    upper: dict[str, float] | None = None
    anti_windup: bool = False
    geometry: Literal["euclidean", "natural", "log_cholesky"] = "euclidean"


def bounds_by_name(lower: dict | None, upper: dict | None, names) -> tuple | None:
    """``(lower, upper)`` arrays from bounds given by parameter name (unnamed: free)."""
    if lower is None and upper is None:
        return None
    names = tuple(names)
    for label, given in (("lower", lower), ("upper", upper)):
        unknown = sorted(set(given or {}) - set(names))
        if unknown:
            shown = ", ".join(names[:8]) + (f", ... ({len(names)} in all)" if len(names) > 8 else "")
            raise ValueError(f"{label}: {unknown} are not parameters of the controller's model; it has {shown}")
    lo = [(lower or {}).get(k, -math.inf) for k in names]
    hi = [(upper or {}).get(k, math.inf) for k in names]
    return lo, hi


@register_term
@dataclass(frozen=True)
class ModelCompensation(Term):
    """Regressor model compensation :math:`Y\\hat a + y_0`, adapted when ``gamma`` is given.

    Parameters
    ----------
    gamma : float, vector or (p, p) matrix, optional
        Adaptation gain :math:`\\Gamma` (symmetric positive definite).  ``None``: the estimate
        stays at the controller model's parameters (a fixed nominal model, no state).
    sigma : float
        Sigma-modification (leakage) :math:`\\dot{\\hat a} = -\\Gamma(Y^T s + \\sigma \\hat a)`;
        0 (default) is the paper's plain law.
    dead_zone : float
        No adaptation while :math:`\\max_i |s_i| <` ``dead_zone`` (0: none).
    bounds : (lower, upper), optional
        Projection of :math:`\\hat a` onto the box ``lower <= a^ <= upper`` (arrays of length p;
        ``-inf``/``inf`` leave a component free).  The estimate never leaves the box.
    anti_windup : bool
        Hold :math:`\\hat a` while the actuator clips any joint's torque.
    geometry : {"euclidean", "natural", "log_cholesky"}
        How the estimate moves (:mod:`~dualadapt.controllers.terms.geometry`): the paper's law
        (default); the natural law, ``gamma`` one :math:`\\gamma_b` per body (or one for all);
        the log-Cholesky law, ``gamma`` :math:`\\Gamma_\\theta` on each body's log-Cholesky
        parameters.  The last two keep every body physical and need a URDF robot's model, with
        neither ``sigma`` nor ``bounds``.

    Its state is ``a_hat`` (the model's parameters, labelled by their names), or
    ``log_cholesky`` with a consistent geometry (its results report ``a_hat`` beside it).
    """

    gamma: Any = None
    sigma: float = 0.0
    dead_zone: float = 0.0
    bounds: Any = None
    anti_windup: bool = False
    geometry: str = "euclidean"
    kind: ClassVar[str] = "model_compensation"
    schema: ClassVar[type] = ModelCompensationSpec
    tunable: ClassVar[tuple[str, ...]] = ("gamma",)

    def lower(self, model) -> LoweredTerm:
        n, p = model.n_joints, model.n_params
        a0 = np.asarray(model.params, dtype=np.float64)
        consistent = geometry_code(self.geometry, "ModelCompensation")
        if self.gamma is None:
            if self.sigma or self.dead_zone or self.bounds is not None or self.anti_windup or consistent:
                raise ValueError("ModelCompensation: sigma, dead_zone, bounds, anti_windup and geometry need an "
                                 "adaptation gain gamma")
            return LoweredTerm(_fixed_model, {"a": a0}, scratch={"Y": (n, p), "y0": (n,)}, values={"params": a0})
        dead = as_nonnegative("dead_zone (of the a^ law)", self.dead_zone)
        if consistent:
            return self._lower_consistent(model, dead)
        gamma = as_gain_matrix("gamma (adaptation gain Gamma)", self.gamma, p)
        sigma = as_nonnegative("sigma (leakage of the a^ law)", self.sigma)
        lo, hi = (np.full(p, -np.inf), np.full(p, np.inf)) if self.bounds is None else _bounds(self.bounds, p)
        outside = np.nonzero((a0 < lo) | (a0 > hi))[0]
        if outside.size:
            raise ValueError(f"the initial estimate (the model's parameters) lies outside the projection bounds in "
                             f"{[model.param_names[j] for j in outside]}; start inside the box")
        state = StateSpec("a_hat", a0, tuple(model.param_names), lo, hi, freeze_when_saturated=self.anti_windup)
        values = {"gamma": gamma, "sigma": sigma, "dead_zone": dead, "lower": lo, "upper": hi}
        if is_diagonal(gamma) and sigma == 0 and dead == 0 and self.bounds is None:
            # (the same numbers as the general kernel, without its branches)
            return LoweredTerm(_plain_adaptive_model, {"gamma": np.diag(gamma)}, state,
                               scratch={"Y": (n, p), "y0": (n,)}, values=values)
        data = {"sigma": sigma, "dead_zone": dead, "diagonal": float(is_diagonal(gamma)), "gamma": gamma,
                "lower": lo, "upper": hi}
        return LoweredTerm(_adaptive_model, data, state, scratch={"Y": (n, p), "y0": (n,), "g": (p,)}, values=values)

    def _lower_consistent(self, model, dead: float) -> LoweredTerm:
        if self.sigma or self.bounds is not None:
            raise ValueError(f"ModelCompensation: geometry = {self.geometry!r} keeps every body physical by itself; "
                             "sigma and bounds belong to the Euclidean law (leave them out)")
        n, p = model.n_joints, model.n_params
        gamma = consistent_gain(self.geometry, self.gamma, model)
        natural = self.geometry == "natural"
        data = {"dead_zone": dead, "diagonal": float(natural or is_diagonal(gamma)), "gamma": gamma}
        kernel = bound_template(_consistent_model, NATURAL_LAW=int(natural))
        return LoweredTerm(kernel, data, consistent_state(model, self.geometry, self.anti_windup),
                           scratch={"Y": (n, p), "y0": (n,), "g": (p,), **consistent_scratch(p)},
                           values={"gamma": gamma, "dead_zone": dead, "geometry": self.geometry},
                           reports=physical_estimates(model))

    def describe(self, lowered: LoweredTerm) -> str:
        v = lowered.values
        if self.gamma is None:
            return "model compensation Y a^ + y0 (fixed nominal model)"
        if self.geometry != "euclidean":
            law = ("natural law dJ/dt = -gamma J S J, gamma" if self.geometry == "natural"
                   else "log-Cholesky law dtheta/dt = -Gamma J^T Y^T s, Gamma")
            gain = format_gain(v["gamma"].ravel() if self.geometry == "natural" else v["gamma"])
            dead = f"; dead zone |s| < {self.dead_zone:g}" if self.dead_zone else ""
            return f"model compensation Y a^ + y0, physically consistent ({law} = {gain}{dead})"
        extra = []
        if self.sigma:
            extra.append(f"sigma = {self.sigma:g}")
        if self.dead_zone:
            extra.append(f"dead zone |s| < {self.dead_zone:g}")
        if self.bounds is not None:
            extra.append("projection onto [" + ", ".join(f"{lo:g}..{hi:g}" for lo, hi in zip(v["lower"], v["upper"]))
                         + "]")
        if self.anti_windup:
            extra.append("anti-windup")
        return f"model compensation Y a^ + y0 (Gamma = {format_gain(v['gamma'])}{''.join('; ' + e for e in extra)})"

    @classmethod
    def from_spec(cls, spec: dict, context) -> "ModelCompensation":
        bounds = bounds_by_name(spec.pop("lower"), spec.pop("upper"), context.model.param_names)
        return cls(bounds=bounds, **spec)
