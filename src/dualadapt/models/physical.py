r"""Physical consistency of a rigid body's ten inertial parameters: the pseudo-inertia and the
log-Cholesky parametrisation.

A body's parameters in Pinocchio's order :math:`\pi = [m, h_x, h_y, h_z, I_{xx}, I_{xy}, I_{yy},
I_{xz}, I_{yz}, I_{zz}]` (mass, first moment :math:`h = m c`, rotational inertia about the body
frame's origin) are those of a physical body exactly when its pseudo-inertia

.. math::

    J(\pi) = \begin{bmatrix} \Sigma & h \\ h^T & m \end{bmatrix},\qquad
    \Sigma = \tfrac12 \operatorname{tr}(I)\,\mathbf 1 - I = \int x x^T \,\mathrm d\rho(x) ,

is positive semi-definite (Wensing, Kim and Slotine, RA-L 2018, eq. 9): :math:`J` is the second
moment of the body's mass distribution.  It is linear in :math:`\pi`, so the constraint is one
4x4 linear matrix inequality per body.

The log-Cholesky parametrisation (Rucker and Wensing, RA-L 2022, eq. 9) writes
:math:`J = U U^T` with

.. math::

    U = e^{\alpha}\begin{bmatrix} e^{d_1} & s_{12} & s_{13} & t_1 \\ 0 & e^{d_2} & s_{23} & t_2 \\
        0 & 0 & e^{d_3} & t_3 \\ 0 & 0 & 0 & 1 \end{bmatrix},\qquad
    \theta = [\alpha, d_1, d_2, d_3, s_{12}, s_{23}, s_{13}, t_1, t_2, t_3] ,

Pinocchio's order (``pinocchio.LogCholeskyParameters``): every :math:`\theta \in \mathbb R^{10}`
is a body with a positive definite pseudo-inertia, and every such body has exactly one
:math:`\theta`, so an unconstrained search over :math:`\theta` never leaves the physical set.
"""

from __future__ import annotations

import numpy as np

__all__ = ["pseudo_inertia", "params_from_pseudo_inertia", "min_pseudo_inertia_eigenvalues",
           "nonphysical_bodies", "made_definite", "from_log_cholesky", "to_log_cholesky", "BODY_PARAMETERS"]

#: entries of one body's parameter vector
BODY_PARAMETERS = 10


def _bodies(params) -> np.ndarray:
    p = np.asarray(params, dtype=np.float64)
    if p.shape[-1:] != (BODY_PARAMETERS,) and (p.ndim != 1 or p.size % BODY_PARAMETERS):
        raise ValueError(f"inertial parameters come in tens (one row of 10 a body), got shape {p.shape}")
    return p.reshape(-1, BODY_PARAMETERS) if p.ndim == 1 else p


def pseudo_inertia(params) -> np.ndarray:
    """:math:`J(\\pi)` of every body: ``params`` of shape ``(10,)``, ``(10 k,)`` or ``(k, 10)``;
    returns ``(k, 4, 4)``."""
    p = _bodies(params)
    m, h = p[:, 0], p[:, 1:4]
    ixx, ixy, iyy, ixz, iyz, izz = (p[:, j] for j in range(4, 10))
    I = np.stack([np.stack([ixx, ixy, ixz], -1), np.stack([ixy, iyy, iyz], -1), np.stack([ixz, iyz, izz], -1)], -2)
    tr = ixx + iyy + izz
    J = np.zeros((p.shape[0], 4, 4))
    J[:, :3, :3] = 0.5 * tr[:, None, None] * np.eye(3) - I
    J[:, :3, 3] = h
    J[:, 3, :3] = h
    J[:, 3, 3] = m
    return J


def params_from_pseudo_inertia(J) -> np.ndarray:
    """The inverse of :func:`pseudo_inertia`: ``(k, 4, 4)`` (or one ``(4, 4)``) to ``(k, 10)``."""
    J = np.asarray(J, dtype=np.float64).reshape(-1, 4, 4)
    s00, s11, s22 = J[:, 0, 0], J[:, 1, 1], J[:, 2, 2]
    return np.stack([J[:, 3, 3], 0.5 * (J[:, 0, 3] + J[:, 3, 0]), 0.5 * (J[:, 1, 3] + J[:, 3, 1]),
                     0.5 * (J[:, 2, 3] + J[:, 3, 2]), s11 + s22, -0.5 * (J[:, 0, 1] + J[:, 1, 0]), s00 + s22,
                     -0.5 * (J[:, 0, 2] + J[:, 2, 0]), -0.5 * (J[:, 1, 2] + J[:, 2, 1]), s00 + s11], axis=1)


def min_pseudo_inertia_eigenvalues(params) -> np.ndarray:
    """The smallest eigenvalue of every body's pseudo-inertia (kg m^2 or kg; < 0: not physical)."""
    return np.linalg.eigvalsh(pseudo_inertia(params))[:, 0]


def nonphysical_bodies(params, rtol: float = 1e-9, floor: float = 0.0) -> np.ndarray:
    """Indices of the bodies whose pseudo-inertia has an eigenvalue below ``-rtol`` times its
    largest entry (or ``floor``, where that is larger); a point mass or a rod is semi-definite:
    physical."""
    J = pseudo_inertia(params)
    scale = np.maximum(np.abs(J).reshape(J.shape[0], -1).max(axis=1), max(floor, 1e-300))
    return np.flatnonzero(np.linalg.eigvalsh(J)[:, 0] < -rtol * scale)


def made_definite(J, floor: float = 1e-6) -> np.ndarray:
    """Pseudo-inertias ``(k, 4, 4)`` with every one whose smallest eigenvalue is at most a
    thousandth of ``floor`` times its trace (a degenerate or impossible body) shifted by a multiple
    of the identity up to ``floor`` times its trace; the others as they are."""
    J = np.array(J, dtype=np.float64).reshape(-1, 4, 4)
    for k, Jk in enumerate(J):
        lo, tr = np.linalg.eigvalsh(Jk)[0], np.trace(Jk)
        if lo <= 1e-3 * floor * tr:
            J[k] = Jk + (floor * tr - min(lo, 0.0)) * np.eye(4)
    return J


def _upper_factor(theta) -> np.ndarray:
    t = np.asarray(theta, dtype=np.float64).reshape(-1, BODY_PARAMETERS)
    alpha, d1, d2, d3, s12, s23, s13, t1, t2, t3 = t.T
    U = np.zeros((t.shape[0], 4, 4))
    U[:, 0, 0], U[:, 1, 1], U[:, 2, 2], U[:, 3, 3] = np.exp(d1), np.exp(d2), np.exp(d3), 1.0
    U[:, 0, 1], U[:, 1, 2], U[:, 0, 2] = s12, s23, s13
    U[:, 0, 3], U[:, 1, 3], U[:, 2, 3] = t1, t2, t3
    return np.exp(alpha)[:, None, None] * U


def from_log_cholesky(theta) -> np.ndarray:
    """Body parameters ``(k, 10)`` of log-Cholesky parameters ``theta`` (``(10 k,)`` or ``(k, 10)``)."""
    U = _upper_factor(theta)
    return params_from_pseudo_inertia(U @ np.swapaxes(U, 1, 2))


def to_log_cholesky(params) -> np.ndarray:
    """The log-Cholesky parameters ``(k, 10)`` of physical bodies (pseudo-inertia positive definite;
    raises ``ValueError`` naming the first body that is not)."""
    J = pseudo_inertia(params)
    flip = np.eye(4)[::-1]
    out = np.empty((J.shape[0], BODY_PARAMETERS))
    for b, Jb in enumerate(J):
        try:
            L = np.linalg.cholesky(flip @ Jb @ flip)  # J = U U^T with U = flip L flip upper triangular
        except np.linalg.LinAlgError:
            raise ValueError(f"body {b + 1}: its pseudo-inertia is not positive definite, so it has no "
                             f"log-Cholesky parameters (smallest eigenvalue "
                             f"{np.linalg.eigvalsh(Jb)[0]:.3g})") from None
        U = flip @ L @ flip
        a = U[3, 3]
        V = U / a
        out[b] = [np.log(a), np.log(V[0, 0]), np.log(V[1, 1]), np.log(V[2, 2]), V[0, 1], V[1, 2], V[0, 2],
                  V[0, 3], V[1, 3], V[2, 3]]
    return out
