r"""Gaussian fuzzy basis on joint velocity (paper, section IV).

For joint :math:`i` with sets :math:`k = 1..m`, centres :math:`c_{ik}` and widths
:math:`\sigma_{ik}`:

.. math::

    \mu_{ik}(x) = \exp\!\left(-\left(\frac{x - c_{ik}}{\sigma_{ik}}\right)^2\right),\qquad
    \xi_{ik}(x) = \frac{\mu_{ik}(x)}{\sum_j \mu_{ij}(x)},\qquad
    \hat F_i(\dot q_i \mid \Theta_i) = \Theta_i^T \xi_i(\dot q_i).

The plain quotient is 0/0 once every :math:`\mu` underflows (:math:`|x| \gtrsim 5` rad/s for the
paper's sets).  Here the exponents are shifted by their maximum before exponentiating,

.. math:: \xi_{ik} = \frac{e^{-(z_k^2 - z_*^2)}}{\sum_j e^{-(z_j^2 - z_*^2)}},
          \quad z_* = \text{the } z \text{ of smallest } |z|,

computed as :math:`(z_k - z_*)(z_k + z_*)`, so the denominator is at least 1 and the basis is exact,
finite and sums to 1 for every finite velocity (velocities beyond :math:`\pm 10^{100}`, where the
basis is constant to the last digit, are clipped there to keep the squares finite).

The paper's five sets NB, NS, O, PS, PB have centres :math:`-\pi/6, -\pi/12, 0, \pi/12, \pi/6`
and width :math:`\pi/24`; they cover only :math:`|\dot q| \lesssim 0.6` rad/s (NOTES.md), so centres
and widths are configurable.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ._jit import helper
from ._validate import as_vector

__all__ = ["FuzzyBasis", "fuzzy_basis", "fuzzy_weights", "fuzzy_weights_grid", "basis_weights", "evaluate_basis",
           "PAPER_CENTRES", "PAPER_WIDTH"]

PAPER_CENTRES = (-math.pi / 6, -math.pi / 12, 0.0, math.pi / 12, math.pi / 6)
PAPER_WIDTH = math.pi / 24
_CLIP = 1e100


@helper
def fuzzy_weights(x, centres, widths, out):
    """Memberships of one joint relative to the largest, ``mu_k / mu_*`` (so in ``[0, 1]``, the
    nearest set's exactly 1), into ``out``; returns their sum (>= 1).  ``xi = out / sum``."""
    m = centres.shape[0]
    if x > _CLIP:
        x = _CLIP
    elif x < -_CLIP:
        x = -_CLIP
    best = 0
    zbest = abs((x - centres[0]) / widths[0])
    for k in range(1, m):
        z = abs((x - centres[k]) / widths[k])
        if z < zbest:
            zbest = z
            best = k
    total = 0.0
    for k in range(m):
        if k == best:
            v = 1.0
        else:
            z = abs((x - centres[k]) / widths[k])
            v = math.exp(-(z - zbest) * (z + zbest))
        out[k] = v
        total += v
    return total


@helper
def fuzzy_basis(x, centres, widths, out):
    """Normalised memberships ``xi(x)`` of one joint into ``out`` (length m)."""
    inv = 1.0 / fuzzy_weights(x, centres, widths, out)
    for k in range(out.shape[0]):
        out[k] *= inv


@helper
def fuzzy_weights_grid(x, c0, delta, inv_delta, k2, step, out):
    """:func:`fuzzy_weights` for evenly spaced centres ``c0 + k delta`` of equal width ``sigma``.

    With ``j`` the nearest centre, ``u = (x - c_j)/sigma`` and ``d = delta/sigma``,
    ``mu_{j+i}/mu_j = exp(2 i d u - i^2 d^2)``, so from the neighbour ratios
    ``r_i = r_{i-1} * exp(+-2 d u) * exp(-(2i - 1) d^2)`` (``step[i]`` holds the last factor) one
    exponential per side gives every set.  ``|u| <= d/2`` towards any existing neighbour, so every
    ratio lies in [0, 1]: nothing overflows.  ``inv_delta = 1/delta`` and
    ``k2 = 2 delta / sigma^2`` (so ``2 d u = k2 (x - c_j)``) are precomputed.
    """
    m = out.shape[0]
    if x > _CLIP:
        x = _CLIP
    elif x < -_CLIP:
        x = -_CLIP
    # clamp in floating point before converting: numba's floor returns int64, which wraps for
    # huge x
    # (written so that a NaN x gives j = 0: int(NaN) is undefined and would index out of bounds)
    f = (x - c0) * inv_delta + 0.5
    if f >= m - 1.0:
        j = m - 1
    elif f >= 1.0:
        j = int(f)
    else:
        j = 0
    a = k2 * (x - (c0 + j * delta))  # 2 d u
    out[j] = 1.0
    total = 1.0
    # one exponential serves both sides: exp(-2du) = 1/exp(2du), both finite when |u| <= d/2
    # (an interior j); at an end set only one side exists, and u may be far out there
    e_up = 1.0
    if j < m - 1:
        e_up = math.exp(a)
        r = 1.0
        for i in range(1, m - j):
            r *= e_up * step[i]
            out[j + i] = r
            total += r
    if j > 0:
        e_dn = 1.0 / e_up if j < m - 1 else math.exp(-a)
        r = 1.0
        for i in range(1, j + 1):
            r *= e_dn * step[i]
            out[j - i] = r
            total += r
    return total


@helper
def memberships(x, centres, widths, out):
    """Raw memberships ``mu(x)`` of one joint (for plots; they may all underflow)."""
    for k in range(centres.shape[0]):
        z = (x - centres[k]) / widths[k]
        out[k] = math.exp(-z * z)


@helper(inline=True)
def basis_weights(x, i, centres, widths, grid, step, out):
    """Relative memberships of joint ``i`` at velocity ``x`` into ``out`` and their sum (the basis
    is ``out / sum``): the grid path where it applies, else the general one."""
    if grid[i, 0] != 0.0:
        return fuzzy_weights_grid(x, grid[i, 1], grid[i, 2], grid[i, 4], grid[i, 5], step[i], out)
    return fuzzy_weights(x, centres[i], widths[i], out)


@helper(inline=True)
def evaluate_basis(x, i, centres, widths, grid, step, out):
    """Normalised basis ``xi`` of joint ``i`` at velocity ``x`` into ``out``."""
    inv = 1.0 / basis_weights(x, i, centres, widths, grid, step, out)
    for k in range(out.shape[0]):
        out[k] *= inv


def _as_grid(c: np.ndarray, w: np.ndarray):
    """``(c0, delta, sigma)`` if the centres are evenly spaced, increasing, of one width, and
    neighbours overlap enough (``delta/sigma <= 10``) for the one-exponential path; else None."""
    if c.shape[0] < 2:
        return None
    delta = (c[-1] - c[0]) / (c.shape[0] - 1)
    if not delta > 0:
        return None
    if not np.allclose(np.diff(c), delta, rtol=1e-12, atol=0.0) or not np.all(w == w[0]):
        return None
    if delta / w[0] > 10.0:
        return None
    return float(c[0]), float(delta), float(w[0])


@dataclass(frozen=True)
class FuzzyBasis:
    """Gaussian sets on each joint's velocity.

    Parameters
    ----------
    centres : array_like, shape (n, m)
        Centre of each set, per joint, in rad/s.
    widths : array_like, shape (n, m)
        Width :math:`\\sigma` of each set (> 0), per joint.

    Use :meth:`uniform` for the same sets on every joint and :meth:`paper` for the paper's five.
    """

    centres: np.ndarray
    widths: np.ndarray
    #: per joint ``[is_grid, c0, delta, sigma, 1/delta, 2 delta/sigma^2]``: evenly spaced centres
    #: of equal width take the one-exponential path of :func:`fuzzy_weights_grid`
    grid: np.ndarray = field(init=False, repr=False, compare=False)
    grid_step: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        c = np.array(self.centres, dtype=np.float64)
        w = np.array(self.widths, dtype=np.float64)
        if c.ndim != 2 or c.shape[1] < 1:
            raise ValueError(f"FuzzyBasis.centres must have shape (n_joints, n_sets), got {c.shape}")
        if w.shape != c.shape:
            raise ValueError(f"FuzzyBasis.widths must have the shape of centres {c.shape}, got {w.shape}")
        if not (np.all(np.isfinite(c)) and np.all(np.isfinite(w))):
            raise ValueError("FuzzyBasis centres and widths must be finite")
        if np.any(w < 1e-12):
            raise ValueError(f"FuzzyBasis.widths must be >= 1e-12 rad/s, got min {w.min():.3g}")
        for i in range(c.shape[0]):
            same = np.unique(c[i], return_counts=True)
            twice = same[0][same[1] > 1]
            if twice.size:
                raise ValueError(f"FuzzyBasis: joint {i + 1} has the centre {twice[0]:g} twice; two equal sets "
                                 f"make the weights unidentifiable (each set needs its own centre)")
        object.__setattr__(self, "centres", np.ascontiguousarray(c))
        object.__setattr__(self, "widths", np.ascontiguousarray(w))
        grid = np.zeros((c.shape[0], 6))
        step = np.zeros(c.shape)
        for i in range(c.shape[0]):
            g = _as_grid(c[i], w[i])
            if g is not None:
                c0, delta, sigma = g
                grid[i] = (1.0, c0, delta, sigma, 1.0 / delta, 2.0 * delta / (sigma * sigma))
                d2 = (delta / sigma) ** 2
                step[i, 1:] = np.exp(-(2.0 * np.arange(1, c.shape[1]) - 1.0) * d2)
        object.__setattr__(self, "grid", grid)
        object.__setattr__(self, "grid_step", step)

    @classmethod
    def uniform(cls, n_joints: int, centres, width) -> "FuzzyBasis":
        """The same sets on every joint; ``width`` is a scalar or one per set."""
        c = as_vector("centres", centres)
        w = np.broadcast_to(as_vector("width", width) if np.ndim(width) else np.array([float(width)]), c.shape)
        return cls(np.tile(c, (n_joints, 1)), np.tile(w, (n_joints, 1)))

    @classmethod
    def paper(cls, n_joints: int = 2) -> "FuzzyBasis":
        """The paper's five sets (NB, NS, O, PS, PB) on every joint."""
        return cls.uniform(n_joints, PAPER_CENTRES, PAPER_WIDTH)

    @classmethod
    def spread(cls, n_joints: int, n_sets: int, v_max: float) -> "FuzzyBasis":
        """``n_sets`` evenly spaced sets on ``[-v_max, v_max]`` with width equal to the spacing / 2
        (the paper's ratio), for trajectories faster than the paper's sets cover."""
        if n_sets < 2 or not v_max > 0:
            raise ValueError(f"spread needs n_sets >= 2 and v_max > 0, got {n_sets}, {v_max}")
        c = np.linspace(-v_max, v_max, n_sets)
        return cls.uniform(n_joints, c, (c[1] - c[0]) / 2.0)

    @classmethod
    def fitted(cls, reference, t_final: float, n_sets: int = 5, margin: float = 0.2,
               samples: int = 2001) -> "FuzzyBasis":
        """``n_sets`` evenly spaced sets per joint over the velocities ``reference`` visits on
        ``[0, t_final]``, widened by ``margin`` (a fraction of the range) on each side, with the
        paper's width-to-spacing ratio (1/2): the sets cover the motion the compensator must
        learn, where the paper's cover only ``|dq| < 0.6`` rad/s."""
        if not (isinstance(n_sets, (int, np.integer)) and n_sets >= 2):
            raise ValueError(f"fitted fuzzy sets need n_sets >= 2, got {n_sets!r}")
        if not (math.isfinite(margin) and margin >= 0):
            raise ValueError(f"fitted fuzzy sets need a margin >= 0, got {margin!r}")
        if not (math.isfinite(t_final) and t_final > 0):
            raise ValueError(f"fitted fuzzy sets need t_final > 0, got {t_final!r}")
        dq = reference.sample(np.linspace(0.0, t_final, samples))[1]
        lo, hi = dq.min(axis=0), dq.max(axis=0)
        span = np.maximum(hi - lo, 1e-3)  # (a joint at rest: a narrow set of sets about its velocity)
        lo, hi = lo - margin * span, hi + margin * span
        centres = np.linspace(lo, hi, n_sets, axis=1)
        widths = np.repeat(((hi - lo) / (n_sets - 1) / 2.0)[:, None], n_sets, axis=1)
        return cls(centres, widths)

    @property
    def n_joints(self) -> int:
        return int(self.centres.shape[0])

    @property
    def n_sets(self) -> int:
        return int(self.centres.shape[1])

    def __call__(self, joint: int, x) -> np.ndarray:
        """Normalised basis ``xi`` of ``joint`` at velocities ``x`` (scalar -> (m,), array -> (..., m))."""
        xs = np.asarray(x, dtype=np.float64)
        out = np.empty(xs.shape + (self.n_sets,))
        flat = out.reshape(-1, self.n_sets)
        for i, v in enumerate(xs.reshape(-1)):
            evaluate_basis(float(v), joint, self.centres, self.widths, self.grid, self.grid_step, flat[i])
        return out

    def memberships(self, joint: int, x) -> np.ndarray:
        """Raw (unnormalised) memberships ``mu`` of ``joint`` at ``x``, for plots."""
        xs = np.asarray(x, dtype=np.float64)
        out = np.empty(xs.shape + (self.n_sets,))
        flat = out.reshape(-1, self.n_sets)
        for i, v in enumerate(xs.reshape(-1)):
            memberships(float(v), self.centres[joint], self.widths[joint], flat[i])
        return out

    def evaluate(self, theta, dq) -> np.ndarray:
        """Fuzzy friction estimate ``F_i = theta_i^T xi_i(dq_i)`` for every joint."""
        theta = np.asarray(theta, dtype=np.float64)
        dq = as_vector("dq", dq, self.n_joints)
        if theta.shape != (self.n_joints, self.n_sets):
            raise ValueError(f"theta must have shape {(self.n_joints, self.n_sets)}, got {theta.shape}")
        return np.array([theta[i] @ self(i, dq[i]) for i in range(self.n_joints)])

    def __eq__(self, other):
        return (
            isinstance(other, FuzzyBasis)
            and np.array_equal(self.centres, other.centres)
            and np.array_equal(self.widths, other.widths)
        )

    def __hash__(self):
        return hash((self.centres.tobytes(), self.widths.tobytes()))
