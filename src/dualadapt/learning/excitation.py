r"""How well a reference excites a model's parameters, and references chosen to excite them.

Along a reference :math:`q_d(t)` tracked exactly, the torque is linear in the parameters,
:math:`\tau(t) = Y(q_d, \dot q_d, \dot q_d, \ddot q_d)\,a + y_0`; stacking the regressor at
:math:`N` instants of one period gives :math:`\Phi` (:math:`nN \times p`), and its condition
number :math:`\kappa(\Phi) = \sigma_{\max}/\sigma_{\min}` says how evenly the reference excites
the parameters: infinite where a combination is never seen (not persistently exciting), near 1
where every direction is seen alike.  A law learns its slowest direction at a rate set by
:math:`\sigma_{\min}^2` while the fastest must stay stable, so a large :math:`\kappa` means slow
convergence (gradient laws) or a poorly conditioned estimate (least squares).  With ``friction``
the viscous and smooth-Coulomb columns of :class:`~dualadapt.FrictionRegressor` join :math:`\Phi`.

:func:`exciting_reference` is the finite Fourier series of Swevers, Ganseman, Tukel, De Schutter and
Van Brussel (1997), per joint

.. math::

    q_i(t) = q_{0,i} + \sum_{l=1}^{L} \frac{a_{il}}{\omega_f l}\sin(\omega_f l t)
             - \frac{b_{il}}{\omega_f l}\cos(\omega_f l t),

periodic in :math:`2\pi/\omega_f`, with the coefficients chosen by SciPy (SLSQP, several
starts) to minimise :math:`\kappa(\Phi)` within position, velocity and acceleration limits
(bounded by :math:`\sum_l |c_{il}|`, :math:`\sum_l \omega_f l |c_{il}|` and
:math:`\sum_l (\omega_f l)^2 |c_{il}|`, :math:`|c_{il}|` the amplitude of harmonic :math:`l`).
It is returned as a :class:`~dualadapt.SumOfSines` (each harmonic's sine and cosine as one sine
with a phase), which a scenario file states as ``kind = "sum_of_sines"``.

References
----------
Swevers, J. et al., "Optimal robot excitation and identification", IEEE Transactions on Robotics
and Automation 13(5), 1997.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .._jit import higher_order, instantiate, jit_enabled, unbound
from .._validate import as_positive, as_positive_vector, as_vector
from ..controllers.law import size_bindings
from ..controllers.terms.friction_regressor import friction_columns
from ..trajectories import SumOfSines, Trajectory

__all__ = ["stacked_regressor", "condition_number", "structural_rank", "exciting_reference", "fourier_reference",
           "ExcitationLimits"]

#: a reference whose condition number is above this excites nothing worth the name (its weakest
#: direction a millionth of its strongest): a start scaled back into the limits is kept only below it
UNEXCITING = 1e6

REGRESSOR = unbound("REGRESSOR")
N_JOINTS = unbound("N_JOINTS")
N_PARAMS = unbound("N_PARAMS")


@higher_order
def _stack(Q, DQ, DDQ, c, vc, k, Y, y0, cols, out):
    """Row block ``j`` of ``out`` = ``[Y(q_j, dq_j, dq_j, ddq_j) | friction columns]``."""
    n, p = N_JOINTS, N_PARAMS
    for j in range(Q.shape[0]):
        REGRESSOR(Q[j], DQ[j], DQ[j], DDQ[j], c, Y, y0)
        for i in range(n):
            for m in range(p):
                out[j * n + i, m] = Y[i, m]
            for m in range(k * n):
                out[j * n + i, p + m] = 0.0
            if k > 0:
                friction_columns(DQ[j, i], vc, 1.0, k, 0.0, 1.0, 0.0, cols, 0)
                for m in range(k):
                    out[j * n + i, p + k * i + m] = cols[m]


def stacked_regressor(model, reference: Trajectory, *, period: float, samples: int = 200,
                      friction: bool = False, smoothing: float = 0.01) -> np.ndarray:
    """:math:`\\Phi`: the regressor along ``reference`` at ``samples`` instants of ``[0, period)``,
    ``(n samples, p)`` (``p + 2n`` with the ``friction`` columns, smooth sign ``tanh(dq / smoothing)``)."""
    period = as_positive("period", period)
    if not (isinstance(samples, (int, np.integer)) and samples >= 2):
        raise ValueError(f"samples must be an integer >= 2, got {samples!r}")
    n, p = model.n_joints, model.n_params
    if reference.n_joints != n:
        raise ValueError(f"the reference has {reference.n_joints} joints, the model {n}")
    t = np.arange(samples) * (period / samples)
    Q, DQ, DDQ = (np.ascontiguousarray(x) for x in reference.sample(t))
    k = 2 if friction else 0
    out = np.empty((samples * n, p + k * n))
    fn = instantiate(_stack, (("REGRESSOR", model.kernels.regressor),) + size_bindings(model),
                     model.compiled and jit_enabled())
    fn(Q, DQ, DDQ, np.require(model.constants, np.float64, "C"), float(as_positive("smoothing", smoothing)), k,
       np.empty((n, p)), np.empty(n), np.empty(2), out)
    model.raise_kernel_error()
    return out


def structural_rank(model, *, friction: bool = False, seed: int = 0) -> int:
    """The rank of the regressor over random states: how many combinations of the parameters any
    motion can excite (the robot's base parameters; 43 of the Panda's 70, all 4 of the paper's
    arm), the friction columns included with ``friction``."""
    n, p = model.n_joints, model.n_params
    k = 2 if friction else 0
    m = 4 * (p + k * n) // n + 20
    rng = np.random.default_rng(seed)
    Q, DQ, DDQ = (np.ascontiguousarray(rng.uniform(-np.pi, np.pi, (m, n)) if j == 0 else rng.normal(size=(m, n)))
                  for j in range(3))
    out = np.empty((m * n, p + k * n))
    fn = instantiate(_stack, (("REGRESSOR", model.kernels.regressor),) + size_bindings(model),
                     model.compiled and jit_enabled())
    fn(Q, DQ, DDQ, np.require(model.constants, np.float64, "C"), 0.01, k, np.empty((n, p)), np.empty(n),
       np.empty(2), out)
    model.raise_kernel_error()
    # columns scaled to unit norm (parameters of very different units), but a column of round-off
    # (a parameter no motion moves, computed as 1e-17s) is a zero column, not a direction
    scale = np.linalg.norm(out, axis=0)
    live = scale > 1e-9 * scale.max()
    sv = np.linalg.svd(out[:, live] / scale[live], compute_uv=False)
    return int(np.sum(sv > 1e-9 * sv[0]))


def condition_number(model, reference: Trajectory, *, period: float, samples: int = 200,
                     friction: bool = False, rank: int | None = None) -> float:
    """:math:`\\kappa(\\Phi)` of :func:`stacked_regressor` over the directions a motion can excite:
    :math:`\\sigma_1/\\sigma_r` with :math:`r` the :func:`structural_rank` (all of them where every
    parameter is identifiable; ``inf`` where one of those directions is not excited); ``rank``: that
    rank where known."""
    sv = np.linalg.svd(stacked_regressor(model, reference, period=period, samples=samples, friction=friction),
                       compute_uv=False)
    r = structural_rank(model, friction=friction) if rank is None else rank
    low = sv[min(r, sv.shape[0]) - 1]
    return float(sv[0] / low) if low > sv[0] * 1e-14 else math.inf


@dataclass(frozen=True)
class ExcitationLimits:
    """Bounds an exciting reference keeps on every joint: ``|q - centre| <= q_range``,
    ``|dq| <= dq_max``, ``|ddq| <= ddq_max`` (scalars or one per joint)."""

    centre: object = 0.0
    q_range: object = 1.0
    dq_max: object = 1.5
    ddq_max: object = 3.0

    def arrays(self, n: int):
        return (as_vector("centre", self.centre, n), as_positive_vector("q_range", self.q_range, n),
                as_positive_vector("dq_max", self.dq_max, n), as_positive_vector("ddq_max", self.ddq_max, n))


def _coefficient_sums(x, n, harmonics, l, smooth: float = 0.0):
    """Per joint the bounds of ``|q - centre|``, ``|dq|`` and ``|ddq|`` of the coefficients ``x``:
    the sums of each harmonic's amplitude, times ``l``, times ``l^2`` (module docstring)."""
    a, b = x[:n * harmonics].reshape(n, harmonics), x[n * harmonics:].reshape(n, harmonics)
    c = np.sqrt(a * a + b * b + smooth) / l
    return c.sum(axis=1), (c * l).sum(axis=1), (c * l * l).sum(axis=1)


def _as_sines(x, centre, n, harmonics, w):
    a, b = x[:n * harmonics].reshape(n, harmonics), x[n * harmonics:].reshape(n, harmonics)
    l = w * np.arange(1, harmonics + 1)
    amp = np.hypot(a, b) / l
    phase = np.arctan2(-b, a)
    return SumOfSines(amplitudes=amp, frequencies=np.broadcast_to(l, (n, harmonics)).copy(), phases=phase,
                      offset=centre)


def fourier_reference(n: int, *, limits: ExcitationLimits = ExcitationLimits(), harmonics: int = 5,
                      period: float = 10.0, seed: int = 0, fill: float = 0.9) -> SumOfSines:
    """A Fourier-series reference of the same form with random coefficients (normal, seeded),
    scaled so that the tightest of ``limits`` is used to the fraction ``fill``: an exciting motion
    without the search :func:`exciting_reference` makes (seconds instead of minutes on a 7-joint
    arm), for logs and tests."""
    if not (isinstance(harmonics, (int, np.integer)) and 1 <= harmonics <= 20):
        raise ValueError(f"harmonics must be an integer from 1 to 20, got {harmonics!r}")
    if not 0 < fill <= 1:
        raise ValueError(f"fill must be in (0, 1], got {fill}")
    period = as_positive("period", period)
    centre, q_range, dq_max, ddq_max = limits.arrays(n)
    w = 2 * math.pi / period
    l = w * np.arange(1, harmonics + 1)
    x = np.random.default_rng(seed).normal(size=2 * n * harmonics)
    qs, vs, acs = _coefficient_sums(x, n, harmonics, l)
    use = np.max(np.column_stack([qs / q_range, vs / dq_max, acs / ddq_max]), axis=1)
    x = (x.reshape(2, n, harmonics) * (fill / use)[None, :, None]).ravel()
    return _as_sines(x, centre, n, harmonics, w)


def exciting_reference(model, *, limits: ExcitationLimits = ExcitationLimits(), harmonics: int = 5,
                       period: float = 10.0, friction: bool = False, starts: int = 6, seed: int = 0,
                       samples: int = 200) -> tuple[SumOfSines, float]:
    """The Fourier-series reference (module docstring) of fundamental ``period`` with
    ``harmonics`` harmonics that minimises :math:`\\kappa(\\Phi)` within ``limits``; returns it and
    its condition number.  Deterministic for a ``seed``."""
    from scipy.optimize import minimize

    n = model.n_joints
    if not (isinstance(harmonics, (int, np.integer)) and 1 <= harmonics <= 20):
        raise ValueError(f"harmonics must be an integer from 1 to 20, got {harmonics!r}")
    period = as_positive("period", period)
    centre, q_range, dq_max, ddq_max = limits.arrays(n)
    w = 2 * math.pi / period
    l = w * np.arange(1, harmonics + 1)

    def coefficient_sums(x):
        return _coefficient_sums(x, n, harmonics, l, smooth=1e-12)  # (smooth at 0 for SLSQP)

    def margins(x):  # >= 0 where the limits hold
        qs, vs, acs = coefficient_sums(x)
        return np.concatenate([1 - qs / q_range, 1 - vs / dq_max, 1 - acs / ddq_max])

    rank = structural_rank(model, friction=friction)

    def cost(x):
        ref = _as_sines(x, centre, n, harmonics, w)
        k = condition_number(model, ref, period=period, samples=samples, friction=friction, rank=rank)
        return math.log(k) if math.isfinite(k) else 50.0

    rng = np.random.default_rng(seed)
    best = fallback = None
    for _ in range(max(1, int(starts))):
        x0 = rng.normal(size=2 * n * harmonics)
        x0 *= 0.5 / max(1e-9, np.max(1 - margins(x0) + 1e-9))  # start well inside the limits
        res = minimize(cost, x0, method="SLSQP", constraints=[{"type": "ineq", "fun": margins}],
                       options={"maxiter": 200, "ftol": 1e-6})
        x = res.x
        if np.min(margins(x)) < -1e-6:
            # SLSQP ended outside the limits (on a 7-joint arm it may): scaled back inside (the
            # limits are linear in the scale), a fallback should no start end inside
            qs, vs, acs = coefficient_sums(x)
            use = np.max(np.concatenate([qs / q_range, vs / dq_max, acs / ddq_max]))
            if np.isfinite(use) and use > 0:
                x = x * ((1 - 1e-9) / use)
                value = cost(x)
                if value < math.log(UNEXCITING) and (fallback is None or value < fallback[0]):
                    fallback = (value, x)
            continue
        value = cost(x)
        if best is None or value < best[0]:
            best = (value, x)
    best = best or fallback
    if best is None:
        shown = lambda x: f"{x[0]:g}" if np.all(x == x[0]) else "[" + ", ".join(f"{v:g}" for v in x) + "]"  # noqa: E731
        raise ValueError(f"no exciting reference found within the limits (|q - centre| <= {shown(q_range)} rad, "
                         f"|dq| <= {shown(dq_max)} rad/s, |ddq| <= {shown(ddq_max)} rad/s^2 over a {period:g} s "
                         "period): widen them, or lengthen the period")
    ref = _as_sines(best[1], centre, n, harmonics, w)
    return ref, condition_number(model, ref, period=period, samples=samples, friction=friction, rank=rank)
