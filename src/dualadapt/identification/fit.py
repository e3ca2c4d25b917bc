r"""Batch identification of a robot from its log: the identifiable parameters, an unconstrained
least-squares fit, and a physically consistent fit.

With the stacked regressor :math:`\bar W x = \bar\tau` of :mod:`.regressor` over the first part of
the log (the rest is held out to judge the fits):

- **Identifiable parameters.** :math:`\bar W` has rank :math:`r` below its column count: some
  combinations of parameters never move the torque (Gautier and Khalil 1990).  A QR
  decomposition with column pivoting of :math:`\bar W` (columns scaled to unit norm) gives
  :math:`r` and a set of :math:`r` base columns, whose condition number is that of their singular
  values (the columns scaled to unit norm).  The robot's structural
  rank (the same on random states) tells a log that does not excite the arm enough from one whose
  regressor is rank-deficient by construction: a log below it is refused, naming the parameters
  it leaves unexcited.
- **Unconstrained fit.** Weighted least squares (each joint's rows divided by its residual RMS
  of an ordinary fit first), the minimum-norm solution: the lowest residual, but nothing keeps its
  bodies physical.
- **Physically consistent fit** (Wensing, Kim and Slotine, RA-L 2018; Lee, Wensing and Park,
  T-RO 2020):

  .. math::

      \min_{J_b \succ 0,\ \phi \ge \phi_{lo}}\
      \tfrac12 \lVert D(\bar W x - \bar\tau)\rVert^2
      + \gamma \sum_b \bigl(-\log\det J_b + \operatorname{tr}(J_{0,b}^{-1} J_b)\bigr) ,

  each body's parameters the linear image of its pseudo-inertia :math:`J_b`
  (:mod:`dualadapt.models.physical`), :math:`D` the same joint weights, and the log-det
  (entropic) prior pulling the directions the log does not determine toward the robot's own
  parameters :math:`J_{0,b}` (the Bregman divergence of :math:`-\log\det`, up to a constant).  Its
  weight :math:`\gamma` is in units of one weighted sample, so it decides only what the data
  leave free.  Convex; solved by cvxpy with Clarabel (SCS if Clarabel fails), the data term
  compressed to the triangular factor of :math:`D\bar W`.  Friction coefficients are kept
  dissipative (:attr:`~.FrictionColumns.lower`).
- **The robot's own parameters** (``urdf``): the model's inertial parameters with the plant's
  friction where it is of the fitted family, else friction fitted with the inertials held.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import numpy as np

from ..models.physical import (
    BODY_PARAMETERS,
    made_definite,
    min_pseudo_inertia_eigenvalues,
    nonphysical_bodies,
    pseudo_inertia,
)
from ..models.pinocchio_model import PARAMETER_NAMES
from .log import LogError, RobotLog
from .regressor import FrictionColumns, stacked
from .signals import Signals, prepare

__all__ = ["Fit", "Identification", "identify", "FITS"]

#: the fits an identification reports, in order
FITS = ("urdf", "unconstrained", "consistent")
#: the log-det prior's default weight, in weighted samples: on the real Panda log it keeps every
#: body's mass near the URDF's at 1.15x the unconstrained fit's held-out residual (1.08x at 1,
#: where the masses wander: 7.8 kg for the URDF's 0.65)
PRIOR_WEIGHT = 100.0
#: relative tolerance of the numerical rank (of the unit-norm columns' triangular factor)
RANK_TOL = 1e-9


@dataclass(frozen=True, eq=False)
class Fit:
    """One fit: its stacked vector ``x`` (inertial then friction), the residual RMS per joint on
    the fitted and the held-out part, the smallest pseudo-inertia eigenvalue per body."""

    name: str
    x: np.ndarray
    n_inertial: int
    friction: dict
    residual_fitted: np.ndarray
    residual_held_out: np.ndarray
    min_eigenvalues: np.ndarray

    @property
    def inertial(self) -> np.ndarray:
        return self.x[:self.n_inertial]

    @property
    def nonphysical(self) -> np.ndarray:
        """The bodies that are not physical (:func:`~dualadapt.models.physical.nonphysical_bodies`)."""
        return nonphysical_bodies(self.inertial)

    @property
    def physical(self) -> bool:
        return self.nonphysical.size == 0

    def as_json(self) -> dict:
        return {"inertial": self.inertial.tolist(), "friction": self.friction,
                "residual_rms": {"fitted": self.residual_fitted.tolist(), "held_out": self.residual_held_out.tolist()},
                "min_pseudo_inertia_eigenvalue": self.min_eigenvalues.tolist(),
                "nonphysical_bodies": [int(b) + 1 for b in self.nonphysical]}


@dataclass(frozen=True, eq=False)
class Identification:
    """What :func:`identify` found; :meth:`as_json` is ``identified.json``."""

    robot: str
    joints: tuple[str, ...]
    param_names: tuple[str, ...]
    signals: Signals
    n_fitted: int
    n_held_out: int
    held_out_fraction: float
    rank: int
    structural_rank: int
    condition_number: float
    columns: FrictionColumns
    fits: dict
    prior_weight: float
    solver: str
    #: the triangular factor of the whole log's unweighted stacked regressor (``||W v|| = ||R v||``)
    R: np.ndarray = field(repr=False)
    #: the predicted torque of every fit at every sample, ``(N, n)``
    predictions: dict = field(repr=False)

    def identifiable_error(self, x, x_true) -> float:
        """:math:`\\lVert \\bar W (x - x^*)\\rVert / \\lVert \\bar W x^*\\rVert` over the whole log: the
        relative error in the directions the log identifies."""
        x, x_true = np.asarray(x, float), np.asarray(x_true, float)
        return float(np.linalg.norm(self.R @ (x - x_true)) / np.linalg.norm(self.R @ x_true))

    def as_json(self) -> dict:
        return {"robot": self.robot, "joints": list(self.joints),
                "samples": {"fitted": self.n_fitted, "held_out": self.n_held_out},
                "held_out_fraction": self.held_out_fraction, "rank": self.rank,
                "structural_rank": self.structural_rank, "condition_number": self.condition_number,
                "parameters": list(self.param_names),
                "filter": {"cutoff_hz": self.signals.cutoff, "chosen_from_data": self.signals.cutoff_chosen,
                           "rate_hz": self.signals.rate, "resampled": self.signals.resampled,
                           "velocity": "measured" if self.signals.velocity_measured else "differentiated"},
                "prior_weight": self.prior_weight, "solver": self.solver,
                "fits": {k: f.as_json() for k, f in self.fits.items()}}


def _structural_rank(model, columns: FrictionColumns, seed: int = 0) -> tuple[int, np.ndarray]:
    rng = np.random.default_rng(seed)
    n = model.n_joints
    m = 4 * (model.n_params + columns.size) // n + 20
    q = rng.uniform(-np.pi, np.pi, (m, n))
    W, _ = stacked(model, q, rng.normal(size=(m, n)), rng.normal(size=(m, n)), columns)
    return _rank(W)


def _rank(W) -> tuple[int, np.ndarray]:
    from scipy.linalg import qr

    scale = np.linalg.norm(W, axis=0)
    scale[scale == 0] = 1.0
    R, piv = qr(W / scale, mode="r", pivoting=True)
    d = np.abs(np.diag(R))
    r = int(np.sum(d > RANK_TOL * d[0])) if d.size and d[0] > 0 else 0
    return r, piv


def _residuals(W, b, x, n, n_fit):
    r = (W @ x - b).reshape(-1, n)
    return np.sqrt(np.mean(r[:n_fit] ** 2, axis=0)), np.sqrt(np.mean(r[n_fit:] ** 2, axis=0)) if r.shape[0] > n_fit \
        else np.full(n, np.nan)


def _consistent(Rw, cw, prior, lower, n_bodies, n_x, gamma, n_fit):
    import cvxpy as cp

    Js = [cp.Variable((4, 4), PSD=True) for _ in range(n_bodies)]
    phi = cp.Variable(n_x - BODY_PARAMETERS * n_bodies)
    parts = []
    for J in Js:
        S = J[:3, :3]
        parts += [J[3, 3], J[0, 3], J[1, 3], J[2, 3], S[1, 1] + S[2, 2], -S[0, 1], S[0, 0] + S[2, 2], -S[0, 2],
                  -S[1, 2], S[0, 0] + S[1, 1]]
    x = cp.hstack(parts + [phi])
    J0inv = [np.linalg.inv(J0) for J0 in prior]
    data = 0.5 * cp.sum_squares(Rw @ x - cw) / n_fit
    reg = sum(-cp.log_det(J) + cp.trace(Ji @ J) for J, Ji in zip(Js, J0inv)) * (gamma / n_fit)
    finite = np.isfinite(lower)
    cons = [phi[np.flatnonzero(finite)] >= lower[finite]] if finite.any() else []
    problem = cp.Problem(cp.Minimize(data + reg), cons)
    used = None
    for solver in ("CLARABEL", "SCS"):
        try:
            with warnings.catch_warnings():  # (an inaccurate solution is said in the solver's name)
                warnings.simplefilter("ignore")
                problem.solve(solver=solver)
        except cp.error.SolverError:
            continue
        if problem.status in ("optimal", "optimal_inaccurate") and x.value is not None:
            used = solver if problem.status == "optimal" else f"{solver} (inaccurate)"
            break
    if used is None:
        raise RuntimeError(f"the consistent fit did not converge (status {problem.status})")
    return np.asarray(x.value, dtype=np.float64), used


def identify(model, log: RobotLog, *, friction: str = "viscous_coulomb", plant_friction=None,
             held_out: float = 0.3, cutoff: float | None = None, prior_weight: float = PRIOR_WEIGHT,
             robot: str = "robot") -> Identification:
    """Identify ``model``'s robot from ``log`` (module docstring).

    ``friction``: the friction columns (:data:`~.regressor.FRICTION_MODELS`); ``sigmoid`` takes
    its curves' steepness and offset from ``plant_friction`` (a
    :class:`~dualadapt.SigmoidFriction`), which is also the ``urdf`` row's friction where it is
    of the fitted family.  ``held_out``: the fraction at the end of the log kept out of the fits.
    """
    p = model.n_params
    names = tuple(model.param_names)
    if p % BODY_PARAMETERS or not all(nm.endswith("." + k) for nm, k in
                                      zip(names, PARAMETER_NAMES * (p // BODY_PARAMETERS))):
        raise ValueError(f"identification needs a robot of rigid bodies (10 inertial parameters each, a URDF "
                         f"robot); {robot}'s model has {p} parameters ({', '.join(names[:4])}...)")
    if not 0 < held_out < 0.9:
        raise ValueError(f"the held-out fraction must be in (0, 0.9), got {held_out}")
    if not prior_weight > 0:
        raise ValueError(f"the prior weight must be > 0, got {prior_weight}")
    n = model.n_joints
    if friction == "sigmoid":
        from ..friction import SigmoidFriction

        if not isinstance(plant_friction, SigmoidFriction):
            raise ValueError("the sigmoid friction columns need each curve's steepness and offset: give a scenario "
                             "whose [friction] is model = 'sigmoid' (or 'panda_gaz'), or fit 'viscous_coulomb'")
        columns = FrictionColumns("sigmoid", n, plant_friction.steepness, plant_friction.offset)
    else:
        columns = FrictionColumns(friction, n)

    sig = prepare(log, cutoff)
    N = sig.n_samples
    n_fit = int(round((1.0 - held_out) * N))
    W, y0 = stacked(model, sig.q, sig.dq, sig.ddq, columns)
    b = sig.tau.reshape(-1) - y0
    rows = n_fit * n
    Wf, bf = W[:rows], b[:rows]

    rank_struct, piv_struct = _structural_rank(model, columns)
    rank, _ = _rank(Wf)
    base = np.sort(piv_struct[:rank_struct])
    if rank < rank_struct:
        r_base, piv = _rank(Wf[:, base])
        weak = [(names + tuple(f"{c}_{j}" for j in log.joints for c in columns.per_joint))[i]
                for i in base[piv[r_base:]]]
        raise LogError(f"{log.source or 'log'}: the log does not excite the robot enough to identify it: the "
                       f"regressor of its fitted part has rank {rank}, the robot's is {rank_struct}; "
                       f"{rank_struct - rank} directions are not excited, along {', '.join(weak[:8])}"
                       + (" and more" if len(weak) > 8 else "") + ": record a longer or richer motion "
                       "(dualadapt excite)")
    sv = np.linalg.svd(Wf[:, base] / np.maximum(np.linalg.norm(Wf[:, base], axis=0), 1e-300), compute_uv=False)
    cond = float(sv[0] / sv[-1])

    x_ols = np.linalg.lstsq(Wf, bf, rcond=None)[0]
    sigma = np.sqrt(np.mean((Wf @ x_ols - bf).reshape(-1, n) ** 2, axis=0))
    sigma = np.maximum(sigma, 1e-9 * max(1.0, float(np.max(sigma))))
    w = np.tile(1.0 / sigma, n_fit)
    Ww, bw = Wf * w[:, None], bf * w
    x_ls = np.linalg.lstsq(Ww, bw, rcond=None)[0]

    a0 = np.asarray(model.params, dtype=np.float64)
    phi0 = columns.vector(plant_friction)
    if phi0 is None:  # the friction alone, the inertials held
        phi0 = np.linalg.lstsq(Ww[:, p:], bw - Ww[:, :p] @ a0, rcond=None)[0]
        source = "fitted with the robot's inertials held"
    else:
        source = "the scenario's"
    x_urdf = np.concatenate([a0, phi0])

    Q, Rw = np.linalg.qr(Ww)
    cw = Q.T @ bw
    prior = made_definite(pseudo_inertia(a0))  # (a degenerate body of the URDF: its prior made definite)
    x_con, solver = _consistent(Rw, cw, prior, columns.lower, p // BODY_PARAMETERS, W.shape[1], prior_weight, n_fit)

    fits, predictions = {}, {}
    for name, x in (("urdf", x_urdf), ("unconstrained", x_ls), ("consistent", x_con)):
        fitted, held = _residuals(W, b, x, n, n_fit)
        fr = columns.coefficients(x[p:])
        if name == "urdf":
            fr["source"] = source
        fits[name] = Fit(name, x, p, fr, fitted, held, min_pseudo_inertia_eigenvalues(x[:p]))
        predictions[name] = (W @ x + y0).reshape(N, n)
    R = np.linalg.qr(W, mode="r")
    return Identification(robot, tuple(log.joints), names, sig, n_fit, N - n_fit, float(held_out), rank, rank_struct,
                          cond, columns, fits, float(prior_weight), solver, R, predictions)
