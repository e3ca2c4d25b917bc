r"""A log streamed through the composite law's online estimator, sample by sample, as if it ran
live: online learning and batch identification compared on the same data.

The estimator is the prediction-error side of composite adaptation
(:class:`~dualadapt.CompositeAdaptation`; Slotine and Li 1989): with the momentum regressor
:math:`P(q,\dot q)\,a = D(q)\dot q` and :math:`H(q,\dot q)\,a = G(q) - C(q,\dot q)^T\dot q`, both
sides of the equation of motion pass the filter :math:`\lambda_f/(p+\lambda_f)`, which takes the
derivative so that no acceleration is needed:

.. math::

    W\theta + w_0 = \tau_f,\qquad [W \mid w_0] = \lambda_f [P \mid 0 \mid p_0] - Z,\qquad
    \dot Z = \lambda_f\bigl(\lambda_f [P \mid 0 \mid p_0] - [H \mid Y_f \mid 0] - Z\bigr),\qquad
    \dot\tau_f = \lambda_f(\tau - \tau_f),

from :math:`Z(0) = \lambda_f[P(q_0,\dot q_0) \mid 0 \mid p_0]`, :math:`\tau_f(0) = 0` (exact for a
log that starts in motion), discretised by the trapezoid rule at the log's step :math:`T`, the
same on both sides.  Only
the past enters: the velocity is the log's own or, where it has none, the package's causal Kalman
estimate (:class:`~dualadapt.Sensor`, ``velocity="kalman"``).

The gain is the composite law's least squares, :math:`\dot P = \lambda P - \kappa P W^T W P`,
kept in information form (:math:`A = P^{-1}`, exact in discrete time):

.. math::

    A_k = e^{-\lambda T} A_{k-1} + \kappa T\, W_k^T W_k,\qquad
    r_k = e^{-\lambda T} r_{k-1} + \kappa T\, W_k^T (\tau_{f,k} - w_{0,k}),

from :math:`A_0 = I/\gamma_0`, :math:`r_0 = A_0 x_0` (the robot's own parameters or a
controller's model), :math:`\lambda = \lambda_0(1 - \lVert P\rVert_F / k_0)` (bounded-gain
forgetting; none by default).  Its minimiser :math:`A_k^{-1} r_k` is the unconstrained
least-squares estimate so far, physical or not.  The estimate the replay reports is kept
physically consistent by construction: each body's parameters are those of its log-Cholesky
coordinates :math:`\theta_b` (:mod:`dualadapt.models.physical`; Rucker and Wensing 2022), every
value of which is a physical body, and each sample takes one Gauss-Newton step (backtracking, its
length carried from sample to sample) on

.. math::

    \tfrac12 x^T A_k x - r_k^T x
    + \mu\kappa T \sum_b \bigl(-\log\det J_b(\theta_b) + \operatorname{tr}(J_{0,b}^{-1} J_b(\theta_b))\bigr),
    \qquad x = [\pi(\theta); \phi],

the least-squares cost so far plus the batch fit's log-det prior toward the robot's own parameters
(:mod:`.fit`; whatever the start), with
:math:`\partial\pi/\partial\theta` from Pinocchio (``LogCholeskyParameters.calculateJacobian``)
and :math:`-\log\det J_b = -8\alpha_b - 2(d_1 + d_2 + d_3)` linear in :math:`\theta_b`; the friction
coefficients are clipped to their dissipative bounds.  So the estimate follows the batch
consistent fit of the data seen so far, one step a sample, and is a physical body at every
sample: a retraction, not a check after the fact.  The estimate at the end of the fitted part is
judged on the held-out part exactly as the batch fits are (:mod:`.fit`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from ..models.physical import (
    BODY_PARAMETERS,
    from_log_cholesky,
    min_pseudo_inertia_eigenvalues,
    to_log_cholesky,
)
from .fit import PRIOR_WEIGHT, Identification, _residuals, identify
from .log import RobotLog
from .regressor import FrictionColumns, regressor_batch, stacked
from .signals import uniform

__all__ = ["OnlineSettings", "Replay", "replay"]
#: the largest change of a log-Cholesky coordinate in one step
MAX_STEP = 0.5


@dataclass(frozen=True)
class OnlineSettings:
    """The online estimator's settings (module docstring): ``filter`` :math:`\\lambda_f` (rad/s),
    ``weight`` :math:`\\kappa`, ``forgetting`` :math:`\\lambda_0` (1/s, 0: none), ``gain_bound``
    :math:`k_0`, ``initial_gain`` :math:`\\gamma_0`, ``prior`` :math:`\\mu` (the log-det prior's
    weight, N^2 m^2: the residual variance one sample of the prior is worth), and the Kalman
    velocity's ``bandwidth`` (rad/s) for a log without velocities; the retraction's step every
    ``retraction_every`` samples (the estimate is physical at every sample whatever it is: it lies
    in log-Cholesky coordinates)."""

    filter: float = 10.0
    weight: float = 1.0
    forgetting: float = 0.0
    gain_bound: float | None = None
    initial_gain: float | tuple = 1.0
    prior: float = 0.01
    bandwidth: float = 50.0
    retraction_every: int = 1

    def __post_init__(self):
        g = np.asarray(self.initial_gain, dtype=np.float64)
        if g.ndim > 1 or g.size == 0 or not np.all(np.isfinite(g)) or np.any(g <= 0):
            raise ValueError(f"initial_gain must be a finite number > 0 or one per parameter, got "
                             f"{self.initial_gain!r}")
        if g.ndim == 1:
            object.__setattr__(self, "initial_gain", tuple(float(v) for v in g))
        for name in ("filter", "weight", "prior", "bandwidth"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {v!r}")
        if not (math.isfinite(self.forgetting) and self.forgetting >= 0):
            raise ValueError(f"forgetting must be a finite number >= 0, got {self.forgetting!r}")
        if not (isinstance(self.retraction_every, int) and self.retraction_every >= 1):
            raise ValueError(f"retraction_every must be an integer >= 1, got {self.retraction_every!r}")
        if self.gain_bound is not None and not (math.isfinite(self.gain_bound) and self.gain_bound > 0):
            raise ValueError(f"gain_bound must be a finite number > 0, got {self.gain_bound!r}")


@dataclass(frozen=True, eq=False)
class Replay:
    """What :func:`replay` found: the times ``t`` of the record (every ``every`` samples), the
    prediction error's RMS over the joints there (N m), the estimates ``x`` there, the estimate at
    the end of the fitted part and its residual per joint, and the batch identification of the
    same log beside it."""

    t: np.ndarray
    prediction_error: np.ndarray
    x: np.ndarray
    boundary: float
    final: np.ndarray
    residual_fitted: np.ndarray
    residual_held_out: np.ndarray
    min_eigenvalues: np.ndarray
    nonphysical_samples: int
    batch: Identification = field(repr=False)
    settings: OnlineSettings = OnlineSettings()

    def as_json(self) -> dict:
        b = self.batch.fits["consistent"]
        return {"robot": self.batch.robot, "joints": list(self.batch.joints),
                "settings": dataclasses.asdict(self.settings),
                "boundary_s": self.boundary, "t": self.t.tolist(),
                "prediction_error_rms": self.prediction_error.tolist(),
                "online": {"inertial": self.final[:b.n_inertial].tolist(),
                           "friction": self.batch.columns.coefficients(self.final[b.n_inertial:]),
                           "residual_rms": {"fitted": self.residual_fitted.tolist(),
                                            "held_out": self.residual_held_out.tolist()},
                           "min_pseudo_inertia_eigenvalue": self.min_eigenvalues.tolist(),
                           "nonphysical_samples": self.nonphysical_samples},
                "batch_consistent": b.as_json()}


def _physical(a: np.ndarray) -> np.ndarray:
    """``a`` with every body that is not positive definite (not physical, or a degenerate one, which
    has no log-Cholesky coordinates) made so, as the batch fit's prior is
    (:func:`~dualadapt.models.physical.made_definite`)."""
    from ..models.physical import made_definite, params_from_pseudo_inertia, pseudo_inertia

    J = pseudo_inertia(a)
    definite = made_definite(J)
    return a if np.array_equal(J, definite) else params_from_pseudo_inertia(definite).reshape(-1)


def _prior_terms(a0, nb):
    r"""``(c, d)``: the log-det prior's :math:`\operatorname{tr}(J_0^{-1} J(\pi)) = c^T \pi` and
    :math:`-\log\det J = d^T \theta` per body (module docstring)."""
    from ..models.physical import made_definite, pseudo_inertia

    J0 = made_definite(pseudo_inertia(a0))  # (the batch fit's prior)
    unit = pseudo_inertia(np.eye(BODY_PARAMETERS))
    c = np.concatenate([np.einsum("ij,lji->l", np.linalg.inv(J0[b]), unit) for b in range(nb)])
    d = np.tile([-8.0, -2.0, -2.0, -2.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], nb)
    return c, d


def _retract(theta, phi, A, rhs, lower, p, nb, pin, prior, frac):
    """One Gauss-Newton step of the cost of the module docstring over the log-Cholesky
    coordinates, the friction clipped to its bounds, backtracking from the step fraction ``frac``
    the last sample took (halved until the cost falls, doubled after a success, at most 1);
    returns ``(theta, phi, frac)``."""
    gamma, c, d = prior
    pi = from_log_cholesky(theta).reshape(-1)
    x = np.concatenate([pi, phi])
    g = A @ x - rhs
    g[:p] += gamma * c
    m = x.size
    J = np.zeros((m, m))
    for b in range(nb):
        s = slice(BODY_PARAMETERS * b, BODY_PARAMETERS * (b + 1))
        J[s, s] = pin.LogCholeskyParameters(theta[b]).calculateJacobian()
    J[p:, p:] = np.eye(m - p)
    H = J.T @ A @ J
    H[np.diag_indices(m)] += 1e-9 * max(float(np.trace(H)) / m, 1e-300)
    grad = J.T @ g
    grad[:p] += gamma * d
    step = np.linalg.solve(H, grad)
    big = float(np.max(np.abs(step[:p])))
    if big > MAX_STEP:  # (a trust region: log-Cholesky coordinates are exponential in places)
        step *= MAX_STEP / big

    def cost(th, x):
        return 0.5 * x @ (A @ x) - rhs @ x + gamma * (c @ x[:p] + d @ th.reshape(-1))

    before = cost(theta, x)
    for _ in range(12):
        th, ph = theta - frac * step[:p].reshape(nb, BODY_PARAMETERS), np.maximum(phi - frac * step[p:], lower)
        if cost(th, np.concatenate([from_log_cholesky(th).reshape(-1), ph])) <= before:
            return th, ph, min(1.0, 2.0 * frac)
        frac *= 0.5
    return theta, phi, 1.0  # (at the optimum already: nothing lowers the cost)


def _velocity(q, T, bandwidth):
    from ..sensors import Sensor

    steps = np.abs(np.diff(q, axis=0))
    steps = steps[steps > 0]
    resolution = max(float(steps.min()) if steps.size else 1e-6, 1e-9)  # the log's own quantisation
    K = Sensor(velocity="kalman", bandwidth=bandwidth, resolution=resolution).kalman_gain(T, q.shape[1])
    est = np.zeros((q.shape[1], 3))
    est[:, 0] = q[0]
    out = np.empty_like(q)
    out[0] = 0.0  # (the log's first velocity is unknown: a start at rest)
    F = np.array([[1.0, T, T * T / 2], [0.0, 1.0, T], [0.0, 0.0, 1.0]])
    for k in range(1, q.shape[0]):
        pred = est @ F.T
        r = q[k] - pred[:, 0]
        est = pred + K * r[:, None]
        out[k] = est[:, 1]
    return out


def _filtered_regressor(model, q, dq, tau, columns: FrictionColumns, lamf, T):
    """``(W (N, n, m), w0 (N, n), tau_f (N, n))`` of the module docstring."""
    from scipy.signal import lfilter

    N, n = q.shape
    p = model.n_params
    zero = np.zeros_like(q)
    Yg, y0g = regressor_batch(model, q, zero, zero, zero)
    Ym, y0m = regressor_batch(model, q, zero, zero, dq)
    Pm, p0 = Ym - Yg, y0m - y0g
    Hm = Yg.copy()
    for j in range(n):
        e = np.zeros_like(q)
        e[:, j] = 1.0
        Yc, _ = regressor_batch(model, q, dq, e, zero)
        Hm[:, j, :] -= np.einsum("ki,kip->kp", dq, Yc - Yg)
    m = p + columns.size
    k = len(columns.per_joint)
    M = np.zeros((N, n, m + 1))
    M[:, :, :p] = Pm
    M[:, :, m] = p0
    U = lamf * M
    U[:, :, :p] -= Hm
    cols = columns.columns(dq)
    for i in range(n):
        U[:, i, p + i * k:p + (i + 1) * k] -= cols[:, i, :]
    # both filters by the trapezoid rule on the same samples (a filter that took the input a sample
    # late on one side only would leave lambda_f T / 2 of the momentum's rate between them):
    # Z_k = beta Z_{k-1} + (1 - beta) (U_k + U_{k-1}) / 2, from Z_0 = lambda_f M_0 and tau_f,0 = 0
    beta = math.exp(-lamf * T)
    half = 0.5 * (1.0 - beta)
    b, a = [half, half], [1.0, -beta]
    flat = U.reshape(N, -1)
    Z0 = (lamf * M[0]).reshape(-1)
    Z = lfilter(b, a, flat, axis=0, zi=(Z0 - half * flat[0]).reshape(1, -1))[0].reshape(N, n, m + 1)
    W = lamf * M - Z
    tf = lfilter(b, a, tau, axis=0, zi=(-half * tau[0]).reshape(1, -1))[0]
    return np.ascontiguousarray(W[:, :, :m]), np.ascontiguousarray(W[:, :, m]), tf


def replay(model, log: RobotLog, *, friction: str = "viscous_coulomb", plant_friction=None, held_out: float = 0.3,
           settings: OnlineSettings = OnlineSettings(), initial=None, cutoff: float | None = None,
           prior_weight: float = PRIOR_WEIGHT, robot: str = "robot", every: int = 10) -> Replay:
    """Stream ``log`` through the online estimator (module docstring) from ``initial`` (inertial
    parameters, default the model's; a body that is not physical made so) and the plant's
    friction where it is of the fitted family (else none), and identify it in batch with the same
    friction columns, held-out part, cut-off and prior weight (:func:`~.fit.identify`)."""
    import pinocchio as pin

    batch = identify(model, log, friction=friction, plant_friction=plant_friction, held_out=held_out, cutoff=cutoff,
                     prior_weight=prior_weight, robot=robot)
    columns = batch.columns
    p = model.n_params
    nb = p // BODY_PARAMETERS
    t, q, dq, tau, _ = uniform(log)
    T = float(np.median(np.diff(t)))
    start = 0
    if dq is None:  # (the estimate's own start-up transient is not data: five time constants)
        dq = _velocity(q, T, settings.bandwidth)
        start = int(math.ceil(5.0 / (settings.bandwidth * T)))
    W, w0, tf = _filtered_regressor(model, q, dq, tau, columns, settings.filter, T)
    N, n, m = W.shape
    a0 = _physical(np.asarray(model.params if initial is None else initial, dtype=np.float64))
    known = columns.vector(plant_friction)  # (the plant's friction where it is of this family; else none)
    phi = np.maximum(np.zeros(columns.size) if known is None else known, np.where(np.isfinite(columns.lower),
                                                                                  columns.lower, -np.inf))
    theta = to_log_cholesky(a0)
    lower = columns.lower
    boundary = float(batch.signals.t[batch.n_fitted - 1])
    k_stop = int(np.searchsorted(t, boundary))
    rec_t, rec_e, rec_x = [], [], []
    final = None
    nonphysical = 0
    g0 = np.asarray(settings.initial_gain, dtype=np.float64)
    if g0.ndim == 1 and g0.size != m:
        raise ValueError(f"initial_gain has {g0.size} entries; this estimator has {m} parameters")
    A = np.diag(1.0 / np.broadcast_to(g0, (m,)))  # the information (P^-1) and its right-hand side
    x0 = np.concatenate([a0, phi])
    rhs = A @ x0
    gain = settings.weight * T
    decay = math.exp(-settings.forgetting * T) if settings.forgetting else 1.0
    window = []
    x = x0.copy()
    prior = (settings.prior * gain,) + _prior_terms(np.asarray(model.params, dtype=np.float64), nb)
    frac = 1.0
    for k in range(N):
        Wk = W[k]
        y = tf[k] - w0[k]
        e = y - Wk @ x
        window.append(float(np.mean(e * e)))
        if k < start:
            continue
        if decay != 1.0:
            lam = 1.0
            if settings.gain_bound is not None:  # forget only while the gain is below its bound
                lam = max(0.0, 1.0 - np.linalg.norm(np.linalg.inv(A)) / settings.gain_bound)
            f = decay ** lam
            A *= f
            rhs *= f
        A += gain * (Wk.T @ Wk)
        rhs += gain * (Wk.T @ y)
        if k % settings.retraction_every == 0:
            theta, phi, frac = _retract(theta, phi, A, rhs, lower, p, nb, pin, prior, frac)
            x = np.concatenate([from_log_cholesky(theta).reshape(-1), phi])
        if k == k_stop:
            final = x.copy()
        if k % every == 0 or k == N - 1:
            rec_t.append(t[k])
            rec_e.append(math.sqrt(sum(window) / len(window)))
            window = []
            rec_x.append(x.copy())
            if min_pseudo_inertia_eigenvalues(x[:p]).min() <= 0:
                nonphysical += 1
    if final is None:
        final = rec_x[-1]
    sig = batch.signals
    Wb, yb = stacked(model, sig.q, sig.dq, sig.ddq, columns)
    fitted, held = _residuals(Wb, sig.tau.reshape(-1) - yb, final, n, batch.n_fitted)
    return Replay(np.array(rec_t), np.array(rec_e), np.array(rec_x), boundary, final, fitted, held,
                  min_pseudo_inertia_eigenvalues(final[:p]), nonphysical, batch, settings)
