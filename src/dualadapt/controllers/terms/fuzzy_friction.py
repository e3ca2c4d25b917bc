r"""Adaptive fuzzy friction compensation (paper, section IV and eq. 5).

.. math::

    \hat F_i(\dot q_i \mid \Theta_i) = \Theta_i^T\xi(\dot q_i),\qquad
    \tau_{\text{fuzzy},i} = \hat F_i,\qquad
    \dot\Theta_i = -\lambda_i^{-1}\bigl(s_i\,\xi(\dot q_i) + \sigma\Theta_i\bigr),

with the Gaussian basis :math:`\xi` of :mod:`dualadapt.fuzzy` on each joint's velocity;
sigma-modification (:math:`\sigma`, 0 is the paper's law), a dead zone (no adaptation while
:math:`\max_i |s_i| < \delta`) and anti-windup are opt-in (``docs/safeguards.md``).  Without a
learning ``rate`` the weights stay at ``theta0``: a fixed compensator with no state.  Its state is
``theta``, the ``(n, m)`` weights (labels ``<joint>_<set>``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated, Any, ClassVar, Literal

import numpy as np
from pydantic import BaseModel, Field

from ..._jit import higher_order, unbound
from ..._schema import PerJoint, strict_config
from ..._validate import as_nonnegative, as_positive_vector
from ...fuzzy import PAPER_CENTRES, PAPER_WIDTH, FuzzyBasis, basis_weights
from ...layout import StateSpec
from ..term import LoweredTerm, Term, format_gain, register_term

__all__ = ["FuzzyFriction"]

N_JOINTS = unbound("N_JOINTS")

# data: rate (n), sigma, dead_zone and the basis (centres, widths, grid steps: n x m; grid: n x 6);
# the fixed compensator's theta (n x m) and the basis


@higher_order
def _adaptive_fuzzy(S, d, z, dz, w, tau, fhat):
    n = N_JOINTS
    centres, widths, grid, step = d.centres, d.widths, d.grid, d.step
    m = centres.shape[1]
    rate, sigma = d.rate, d.sigma
    theta, dtheta = z.theta, dz.theta
    xi = w.xi
    s = S.s
    s_max = 0.0
    for i in range(n):
        if abs(s[i]) > s_max:
            s_max = abs(s[i])
    adapt = s_max >= d.dead_zone
    for i in range(n):
        # xi = mu / total: one division, overlapping the sums below
        inv = 1.0 / basis_weights(S.dq[i], i, centres, widths, grid, step, xi)
        acc = 0.0
        for k in range(m):
            acc += theta[i, k] * xi[k]
        f = acc * inv
        fhat[i] += f
        tau[i] += f
        if adapt:
            gi = -rate[i] * s[i] * inv
            gs = -rate[i] * sigma
            for k in range(m):
                dtheta[i, k] = gi * xi[k] + gs * theta[i, k]
    if not adapt:
        for i in range(n):
            for k in range(m):
                dtheta[i, k] = 0.0


@higher_order
def _fixed_fuzzy(S, d, z, dz, w, tau, fhat):
    n = N_JOINTS
    centres, widths, grid, step = d.centres, d.widths, d.grid, d.step
    m = centres.shape[1]
    theta = d.theta
    xi = w.xi
    for i in range(n):
        inv = 1.0 / basis_weights(S.dq[i], i, centres, widths, grid, step, xi)
        acc = 0.0
        for k in range(m):
            acc += theta[i, k] * xi[k]
        f = acc * inv
        fhat[i] += f
        tau[i] += f


class FuzzyFrictionSpec(BaseModel):
    model_config = strict_config()
    #: the sets' centres (rad/s, the same on every joint) and width (one, or one per set)
    centres: list[float] = Field(default_factory=lambda: list(PAPER_CENTRES))
    width: PerJoint = PAPER_WIDTH
    #: "fitted": spread over the velocities the reference visits (FuzzyBasis.fitted)
    sets: Literal["fitted"] | None = None
    n_sets: Annotated[int, Field(ge=2, le=50)] | None = None
    margin: Annotated[float, Field(ge=0, allow_inf_nan=False)] | None = None
    rate: PerJoint | None = None
    theta0: list[list[float]] | None = None
    sigma: Annotated[float, Field(ge=0, allow_inf_nan=False)] = 0.0
    dead_zone: Annotated[float, Field(ge=0, allow_inf_nan=False)] = 0.0
    anti_windup: bool = False


@register_term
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
    anti_windup : bool
        Hold :math:`\\Theta` while the actuator clips any joint's torque.
    """

    basis: FuzzyBasis | None = None
    rate: Any = None
    theta0: Any = None
    sigma: float = 0.0
    dead_zone: float = 0.0
    anti_windup: bool = False
    kind: ClassVar[str] = "fuzzy_friction"
    schema: ClassVar[type] = FuzzyFrictionSpec
    tunable: ClassVar[tuple[str, ...]] = ("rate",)

    def resolved_basis(self, n: int) -> FuzzyBasis:
        basis = FuzzyBasis.paper(n) if self.basis is None else self.basis
        if not isinstance(basis, FuzzyBasis):
            raise TypeError(f"FuzzyFriction.basis must be a FuzzyBasis, got {type(basis).__name__}")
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

    def lower(self, model) -> LoweredTerm:
        n = model.n_joints
        basis = self.resolved_basis(n)
        m = basis.n_sets
        theta0 = self.initial_theta(n)
        sets = {"centres": basis.centres, "widths": basis.widths, "grid": basis.grid, "step": basis.grid_step}
        values = {"basis": basis}
        if self.rate is None:
            if self.sigma or self.dead_zone or self.anti_windup:
                raise ValueError("FuzzyFriction: sigma, dead_zone and anti_windup need a learning rate")
            return LoweredTerm(_fixed_fuzzy, {"theta": theta0, **sets}, scratch={"xi": (m,)},
                               values={**values, "theta": theta0})
        rate = as_positive_vector("rate (fuzzy learning rate 1/lambda_i)", self.rate, n)
        sigma = as_nonnegative("sigma (leakage of the Theta law)", self.sigma)
        dead = as_nonnegative("dead_zone (of the Theta law)", self.dead_zone)
        data = {"rate": rate, "sigma": sigma, "dead_zone": dead, **sets}
        state = StateSpec("theta", theta0, freeze_when_saturated=self.anti_windup)
        return LoweredTerm(_adaptive_fuzzy, data, state, scratch={"xi": (m,)},
                           values={**values, "rate": rate, "sigma": sigma, "dead_zone": dead})

    def describe(self, lowered: LoweredTerm) -> str:
        v = lowered.values
        r = "fixed" if self.rate is None else f"1/lambda = {format_gain(v['rate'])}"
        if self.sigma:
            r += f"; sigma = {self.sigma:g}"
        if self.dead_zone:
            r += f"; dead zone |s| < {self.dead_zone:g}"
        if self.anti_windup:
            r += "; anti-windup"
        c = v["basis"].centres[0]
        return f"fuzzy friction, {c.shape[0]} Gaussian sets per joint on [{c.min():.3g}, {c.max():.3g}] rad/s ({r})"

    @classmethod
    def from_spec(cls, spec: dict, context) -> "FuzzyFriction":
        n = context.model.n_joints
        centres, width = spec.pop("centres"), spec.pop("width")
        sets, n_sets, margin = spec.pop("sets"), spec.pop("n_sets"), spec.pop("margin")
        if sets == "fitted":
            if centres != list(PAPER_CENTRES) or width != PAPER_WIDTH:
                raise ValueError('sets = "fitted" places the sets itself; drop centres and width')
            basis = FuzzyBasis.fitted(context.reference, context.t_final, n_sets or 5,
                                      0.2 if margin is None else margin)
        else:
            if n_sets is not None or margin is not None:
                raise ValueError('n_sets and margin apply to sets = "fitted" only')
            basis = FuzzyBasis.uniform(n, centres, width)
        return cls(basis=basis, **spec)
