r"""How an inertial estimate moves: the Euclidean laws, the natural law and the log-Cholesky law.

The Euclidean laws move :math:`\hat a` along :math:`-\Gamma g` (:math:`g = Y^T s` for Slotine-Li,
:math:`g = \bar Y^T s + \kappa W^T\varepsilon` for composite adaptation); nothing keeps a body
physical, and on a 7-joint arm most bodies leave the physical set.  The two other geometries keep
every body's pseudo-inertia :math:`J_b` (:mod:`dualadapt.models.physical`) positive definite at
every sample, the discrete update included: their state is each body's log-Cholesky parameters
:math:`\theta_b` (:math:`J_b = U_b U_b^T`, Rucker and Wensing 2022, eq. 9), and every
:math:`\theta \in \mathbb R^{10}` is a physical body, so whatever step the integrator takes, the
estimate :math:`\hat a = \pi(\theta)` is one.

A body's part of the gradient is a symmetric 4x4 matrix: :math:`S_b(g)` with
:math:`\operatorname{tr}(J S_b) = g_b^T\pi(J)` for every :math:`J`,

.. math::

    S_b = \begin{bmatrix} \operatorname{tr}(A)\mathbf 1 - A & g_h/2 \\ g_h^T/2 & g_m \end{bmatrix},
    \qquad A = \begin{bmatrix} g_{xx} & g_{xy}/2 & g_{xz}/2 \\ & g_{yy} & g_{yz}/2 \\
    & & g_{zz}\end{bmatrix},

(:math:`g_m, g_h, g_{xx}, \dots` its entries in the order of :math:`\pi`).

**Natural** (Lee, Wensing and Park, "Natural adaptive control for robots with physically
consistent parameters", 2020, eq. 22; the Bregman divergence of :math:`-\log\det`):

.. math::

    \dot{\hat J}_b = -\gamma_b \hat J_b S_b \hat J_b ,\qquad
    V = \tfrac12 s^T D s + \sum_b \frac1{\gamma_b}\Bigl(\log\frac{\det\hat J_b}{\det J_b}
        + \operatorname{tr}(\hat J_b^{-1} J_b) - 4\Bigr),

so that :math:`\frac{d}{dt}\sum_b \gamma_b^{-1} D_b = -\sum_b\operatorname{tr}(\tilde J_b S_b)
= -g^T\tilde a` cancels :math:`s^T Y\tilde a` exactly as the Euclidean quadratic does:
:math:`\dot V = -s^T K_D s` on a plant the model describes.  Written in :math:`\theta`,
:math:`X = U^{-1}\dot J U^{-T} = -\gamma_b U^T S_b U`, :math:`\dot U = U M` with :math:`M` the
upper triangle of :math:`X` (its diagonal halved), and
:math:`\dot\alpha = M_{33}`, :math:`\dot d_i = M_{ii} - M_{33}`, the others
:math:`(\dot U_{ij} - \dot\alpha U_{ij}) e^{-\alpha}`: the same flow, integrated where it
cannot leave the set.

**Log-Cholesky** (Rucker and Wensing, RA-L 2022, section V): the Euclidean law in
:math:`\theta`, with :math:`\mathcal J(\theta) = \partial\pi/\partial\theta` (block diagonal,
10 x 10 a body),

.. math::

    \dot\theta = -\Gamma_\theta\, \mathcal J^T g ,\qquad
    \text{least squares: } \dot\theta = -P_\theta \mathcal J^T g,\quad
    \dot P_\theta = \lambda P_\theta - \kappa P_\theta (W\mathcal J)^T (W\mathcal J) P_\theta .

It has no quadratic Lyapunov function (the error is not linear in :math:`\theta`); its
least-squares form is the Gauss-Newton step of the prediction error.  A column of
:math:`\mathcal J` is :math:`\pi(\dot U_k U^T + U\dot U_k^T)`, :math:`\dot U_k = \partial U/\partial
\theta_k`.

Both need a controller model whose parameters are ten a body (a URDF robot) and whose bodies are
physical at the start.
"""

from __future__ import annotations

import math

import numpy as np

from ..._jit import helper
from ..._validate import as_gain_matrix
from ...layout import StateSpec
from ...models.physical import BODY_PARAMETERS, from_log_cholesky, pseudo_inertia, to_log_cholesky

__all__ = ["GEOMETRIES", "EUCLIDEAN", "NATURAL", "LOG_CHOLESKY", "geometry_code", "check_body_model",
           "initial_log_cholesky", "log_cholesky_labels", "physical_estimates", "body_factor", "body_params",
           "gradient_matrix", "natural_rate", "log_cholesky_jacobian", "log_cholesky_rate", "consistent_rate",
           "consistent_gain", "consistent_state", "consistent_scratch"]

GEOMETRIES = ("euclidean", "natural", "log_cholesky")
EUCLIDEAN, NATURAL, LOG_CHOLESKY = 0, 1, 2
#: the names of a body's log-Cholesky parameters (Pinocchio's order)
THETA_NAMES = ("alpha", "d1", "d2", "d3", "s12", "s23", "s13", "t1", "t2", "t3")
_BODY_NAMES = ("m", "mcx", "mcy", "mcz", "Ixx", "Ixy", "Iyy", "Ixz", "Iyz", "Izz")


def geometry_code(geometry: str, who: str) -> int:
    """0, 1 or 2 for ``"euclidean"``, ``"natural"``, ``"log_cholesky"``; ValueError otherwise."""
    if geometry not in GEOMETRIES:
        raise ValueError(f"{who}.geometry must be one of {list(GEOMETRIES)}, got {geometry!r}")
    return GEOMETRIES.index(geometry)


def check_body_model(model, geometry: str) -> int:
    """The number of bodies of ``model``, whose parameters must be ten a body in Pinocchio's order
    (a URDF robot) for the ``geometry``; ValueError naming what is wrong."""
    names = tuple(model.param_names)
    p = len(names)
    tens = p % BODY_PARAMETERS == 0 and all(
        n.rsplit(".", 1)[-1] == _BODY_NAMES[j % BODY_PARAMETERS] for j, n in enumerate(names))
    if not tens:
        raise ValueError(f"geometry = {geometry!r} keeps rigid bodies physical: it needs a model whose parameters "
                         f"are ten a body (m, mcx, mcy, mcz, Ixx, Ixy, Iyy, Ixz, Iyz, Izz: a URDF robot); "
                         f"{type(model).__name__} has {list(names[:6])}{' ...' if p > 6 else ''}; use "
                         f"geometry = 'euclidean'")
    return p // BODY_PARAMETERS


def initial_log_cholesky(model, geometry: str) -> np.ndarray:
    """The log-Cholesky parameters ``(p,)`` of the model's bodies (the start of the estimate)."""
    check_body_model(model, geometry)
    params = np.asarray(model.params, dtype=np.float64).reshape(-1, BODY_PARAMETERS)
    bodies = [n.rsplit(".", 1)[0] for n in model.param_names[::BODY_PARAMETERS]]
    for name, body in zip(bodies, params):
        try:
            to_log_cholesky(body)
        except ValueError:
            lowest = float(np.linalg.eigvalsh(pseudo_inertia(body)[0])[0])
            raise ValueError(f"geometry = {geometry!r} starts from bodies with a positive definite pseudo-inertia; "
                             f"the controller model's body {name} has none (smallest eigenvalue {lowest:.3g}: a "
                             f"massless or degenerate body); give it a mass and inertia, or use geometry = "
                             f"'euclidean'") from None
    return to_log_cholesky(params).reshape(-1)


def log_cholesky_labels(model) -> tuple[str, ...]:
    """``<body>.alpha, <body>.d1, ...``: the labels of the state ``log_cholesky``."""
    bodies = [n.rsplit(".", 1)[0] for n in model.param_names[::BODY_PARAMETERS]]
    return tuple(f"{b}.{k}" for b in bodies for k in THETA_NAMES)


def physical_estimates(model):
    """``reports(states)`` for a term whose state is ``log_cholesky``: the estimate ``a_hat``
    :math:`= \\pi(\\theta)` at every recorded row, labelled by the model's parameter names."""
    names = tuple(model.param_names)

    def reports(states: dict) -> dict:
        theta = np.asarray(states["log_cholesky"])
        rows = theta.shape[0]
        a = from_log_cholesky(theta.reshape(-1, BODY_PARAMETERS)).reshape(rows, -1)
        return {"a_hat": (a, names)}

    return reports


def consistent_gain(geometry: str, gamma, model) -> np.ndarray:
    r"""The gain of a physically consistent law as a matrix: ``(bodies, 1)`` of the natural law's
    :math:`\gamma_b` (a scalar or one per body), the ``(p, p)`` :math:`\Gamma_\theta` of the
    log-Cholesky law."""
    bodies = check_body_model(model, geometry)
    if geometry == "natural":
        g = _positive_per_body("gamma (the natural law's gain, one per body)", gamma, bodies)
        return g.reshape(bodies, 1)
    return as_gain_matrix("gamma (Gamma_theta of the log-Cholesky law)", gamma, model.n_params)


def _positive_per_body(name: str, value, n: int) -> np.ndarray:
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number or a list of {n} numbers, got {value!r}") from None
    if arr.ndim > 1 or (arr.ndim == 1 and arr.shape[0] != n):
        raise ValueError(f"{name} must be a number or a list of {n} numbers, got shape {arr.shape}")
    arr = np.broadcast_to(arr, (n,)).copy()
    if not np.all(np.isfinite(arr) & (arr > 0)):
        raise ValueError(f"{name} must be finite and > 0, got {arr.tolist()}")
    return arr


def consistent_state(model, geometry: str, freeze: bool) -> StateSpec:
    """The state ``log_cholesky`` of a physically consistent estimate started at the model."""
    return StateSpec("log_cholesky", initial_log_cholesky(model, geometry), log_cholesky_labels(model),
                     freeze_when_saturated=freeze)


def consistent_scratch(p: int) -> dict:
    return {"a": (p,), "U": (4, 4), "J": (4, 4), "V": (4, 4), "jac": (p, BODY_PARAMETERS), "gt": (p,)}


# -- compiled, one body at a time (its 10 entries from offset o) -----------------------------------
@helper
def body_factor(th, o, U):
    """``U`` (4 x 4, upper triangular) of the body whose :math:`\\theta` starts at ``th[o]``."""
    e = math.exp(th[o])
    for i in range(4):
        for j in range(4):
            U[i, j] = 0.0
    U[0, 0] = e * math.exp(th[o + 1])
    U[1, 1] = e * math.exp(th[o + 2])
    U[2, 2] = e * math.exp(th[o + 3])
    U[3, 3] = e
    U[0, 1] = e * th[o + 4]
    U[1, 2] = e * th[o + 5]
    U[0, 2] = e * th[o + 6]
    U[0, 3] = e * th[o + 7]
    U[1, 3] = e * th[o + 8]
    U[2, 3] = e * th[o + 9]


@helper
def _pi_of(J, a, o):
    """``a[o:o+10] = pi(J)`` of a symmetric 4 x 4 ``J`` (the inverse of the pseudo-inertia)."""
    a[o] = J[3, 3]
    a[o + 1] = J[0, 3]
    a[o + 2] = J[1, 3]
    a[o + 3] = J[2, 3]
    a[o + 4] = J[1, 1] + J[2, 2]
    a[o + 5] = -J[0, 1]
    a[o + 6] = J[0, 0] + J[2, 2]
    a[o + 7] = -J[0, 2]
    a[o + 8] = -J[1, 2]
    a[o + 9] = J[0, 0] + J[1, 1]


@helper
def body_params(th, a, o, U, J):
    """``a[o:o+10] = pi(U U^T)``: the body's parameters of its log-Cholesky ones (``U``, ``J``:
    4 x 4 work; ``U`` is left holding the factor)."""
    body_factor(th, o, U)
    for i in range(4):
        for j in range(i, 4):
            acc = 0.0
            for k in range(j, 4):  # U upper triangular: U[i, k] U[j, k], k >= max(i, j)
                acc += U[i, k] * U[j, k]
            J[i, j] = acc
            J[j, i] = acc
    _pi_of(J, a, o)


@helper
def gradient_matrix(g, o, S):
    """``S`` (4 x 4) with ``tr(J S) = g[o:o+10] . pi(J)`` for every symmetric ``J``."""
    gxx, gyy, gzz = g[o + 4], g[o + 6], g[o + 9]
    tr = gxx + gyy + gzz
    S[0, 0] = tr - gxx
    S[1, 1] = tr - gyy
    S[2, 2] = tr - gzz
    S[0, 1] = -0.5 * g[o + 5]
    S[0, 2] = -0.5 * g[o + 7]
    S[1, 2] = -0.5 * g[o + 8]
    for i in range(3):
        S[i, 3] = 0.5 * g[o + 1 + i]
    for i in range(4):
        for j in range(i):
            S[i, j] = S[j, i]
    S[3, 3] = g[o]


@helper
def natural_rate(th, g, o, gamma, dth, U, S, X):
    """``dth[o:o+10]``: the natural law :math:`\\dot J = -\\gamma J S(g) J` of one body in its
    log-Cholesky parameters (module docstring); ``U``, ``S``, ``X``: 4 x 4 work."""
    body_factor(th, o, U)
    gradient_matrix(g, o, S)
    # X = -gamma U^T S U, then M = its upper triangle with the diagonal halved (in X)
    for i in range(4):
        for j in range(4):
            acc = 0.0
            for k in range(j + 1):  # (S U)[k', j] needs U[k, j], nonzero for k <= j
                acc += S[i, k] * U[k, j]
            X[i, j] = acc  # X holds S U for now
    for i in range(4):
        for j in range(i, 4):
            acc = 0.0
            for k in range(i + 1):  # U^T[i, k] = U[k, i], nonzero for k <= i
                acc += U[k, i] * X[k, j]
            S[i, j] = -gamma * acc  # S now holds the upper triangle of -gamma U^T S U
    for i in range(4):
        S[i, i] *= 0.5
    # dU = U M (upper triangular), then the parameters' rates
    inv_e = math.exp(-th[o])  # (1 / U[3, 3], and no division: an overflow is a NaN the loop reports)
    da = S[3, 3]
    dth[o] = da
    for i in range(3):
        dth[o + 1 + i] = S[i, i] - da
    dth[o + 4] = (_upper_product(U, S, 0, 1) - da * U[0, 1]) * inv_e
    dth[o + 5] = (_upper_product(U, S, 1, 2) - da * U[1, 2]) * inv_e
    dth[o + 6] = (_upper_product(U, S, 0, 2) - da * U[0, 2]) * inv_e
    for i in range(3):
        dth[o + 7 + i] = (_upper_product(U, S, i, 3) - da * U[i, 3]) * inv_e


@helper(inline=True)
def _upper_product(U, M, i, j):
    """``(U M)[i, j]`` of two upper triangular matrices."""
    acc = 0.0
    for k in range(i, j + 1):
        acc += U[i, k] * M[k, j]
    return acc


@helper
def log_cholesky_jacobian(th, o, jac, r, U, J, V):
    """``jac[r + 0:10, 0:10]``: :math:`\\partial\\pi/\\partial\\theta` of one body (rows
    :math:`\\pi`, columns :math:`\\theta`); ``U``, ``J``, ``V``: 4 x 4 work."""
    body_factor(th, o, U)
    e = U[3, 3]
    for c in range(BODY_PARAMETERS):
        # V = dU/dtheta_c (upper triangular)
        for i in range(4):
            for j in range(4):
                V[i, j] = 0.0
        if c == 0:
            for i in range(4):
                for j in range(i, 4):
                    V[i, j] = U[i, j]
        elif c <= 3:
            V[c - 1, c - 1] = U[c - 1, c - 1]
        elif c == 4:
            V[0, 1] = e
        elif c == 5:
            V[1, 2] = e
        elif c == 6:
            V[0, 2] = e
        else:
            V[c - 7, 3] = e
        # J = V U^T + U V^T
        for i in range(4):
            for j in range(i, 4):
                acc = 0.0
                for k in range(4):
                    acc += V[i, k] * U[j, k] + U[i, k] * V[j, k]
                J[i, j] = acc
                J[j, i] = acc
        jac[r, c] = J[3, 3]
        jac[r + 1, c] = J[0, 3]
        jac[r + 2, c] = J[1, 3]
        jac[r + 3, c] = J[2, 3]
        jac[r + 4, c] = J[1, 1] + J[2, 2]
        jac[r + 5, c] = -J[0, 1]
        jac[r + 6, c] = J[0, 0] + J[2, 2]
        jac[r + 7, c] = -J[0, 2]
        jac[r + 8, c] = -J[1, 2]
        jac[r + 9, c] = J[0, 0] + J[1, 1]


@helper
def log_cholesky_rate(jac, g, o, gt):
    """``gt[o:o+10] = J^T g[o:o+10]``: a body's gradient in its log-Cholesky parameters
    (``jac`` rows ``o..o+9`` its Jacobian)."""
    for c in range(BODY_PARAMETERS):
        acc = 0.0
        for r_ in range(BODY_PARAMETERS):
            acc += jac[o + r_, c] * g[o + r_]
        gt[o + c] = acc


@helper
def consistent_rate(natural, th, g, gamma, diagonal, dth, jac, gt, U, J, V, p):
    r"""``dth``: a physically consistent law's rate of the log-Cholesky parameters ``th`` from the
    gradient ``g`` (p) of the body parameters; ``natural``: ``gamma`` one per body, else
    :math:`\dot\theta = -\Gamma_\theta\mathcal J^T g` with ``gamma`` p x p (``diagonal``: 1
    where it is); ``jac`` (p x 10) and ``gt`` (p) are left holding :math:`\mathcal J` and
    :math:`\mathcal J^T g` for the log-Cholesky law."""
    if natural:
        for b in range(p // BODY_PARAMETERS):
            natural_rate(th, g, BODY_PARAMETERS * b, gamma[b, 0], dth, U, J, V)
        return
    for o in range(0, p, BODY_PARAMETERS):
        log_cholesky_jacobian(th, o, jac, o, U, J, V)
        log_cholesky_rate(jac, g, o, gt)
    for k in range(p):
        if diagonal:
            dth[k] = -gamma[k, k] * gt[k]
        else:
            acc = 0.0
            for j in range(p):
                acc -= gamma[k, j] * gt[j]
            dth[k] = acc
