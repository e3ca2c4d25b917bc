r"""The control law as a sum of terms, compiled once for every controller.

With :math:`e = q - q_d`, :math:`\dot q_r = \dot q_d - \Lambda e`,
:math:`\ddot q_r = \ddot q_d - \Lambda \dot e` and :math:`s = \dot e + \Lambda e` (section III),

.. math::

    \tau = \underbrace{Y(q, \dot q, \dot q_r, \ddot q_r)\hat a + y_0}_{\text{model compensation}}
         + \underbrace{\hat F(\dot q \mid \Theta)}_{\text{fuzzy friction}}
         - \underbrace{K_D s}_{\text{feedback}}
         - \underbrace{W \tanh(s / \phi)}_{\text{robust}}
    \qquad\text{(section V, final law)}

    \dot{\hat a} = -\Gamma Y^T s \quad\text{(eq. 12)},\qquad
    \dot\Theta_i = -\lambda_i^{-1} s_i\, \xi(\dot q_i) \quad\text{(eq. 5)}.

Opt-in safeguards (the paper's plain laws are the default), see ``docs/safeguards.md``:
sigma-modification :math:`\dot{\hat a} = -\Gamma(Y^T s + \sigma_a \hat a)`,
:math:`\dot\Theta_i = -\lambda_i^{-1}(s_i \xi + \sigma_\Theta \Theta_i)`; a dead zone (no
adaptation while :math:`\max_i |s_i| < \delta`); projection of :math:`\hat a` onto a box
(no component of :math:`\dot{\hat a}` pointing out of it at its faces).

Each term is switched on by the controller that uses it (see :mod:`dualadapt.controllers.terms`).
Computed torque replaces the model term by
:math:`\hat D(\ddot q_d - K_v\dot e - K_p e) + \hat C\dot q + \hat G = Y(q, \dot q, \dot q, \ddot q_d - K_v\dot e - K_p e)\hat a + y_0`
and a known friction model may be fed forward.  The same function runs inside the compiled
closed loop and behind :meth:`Controller.output`.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .._jit import helper, higher_order, unbound
from .._linalg import matvec_add, tanh
from ..friction import stribeck_friction
from ..fuzzy import basis_weights

#: bound by instantiate(): the controller model's regressor kernel, and the model's joint and
#: parameter counts as compile-time constants (see size_bindings)
REGRESSOR = unbound("REGRESSOR")
N_JOINTS = unbound("N_JOINTS")
N_PARAMS = unbound("N_PARAMS")


def size_bindings(model) -> tuple:
    """``instantiate`` bindings of a model's sizes: with the counts known when compiling, the
    compiler unrolls every loop over joints and parameters (measured: computed torque on the
    paper's arm 20 -> 17 ms)."""
    return (("N_JOINTS", int(model.n_joints)), ("N_PARAMS", int(model.n_params)))


__all__ = ["LawData", "LawWork", "control_law", "controller_step", "saturate", "project", "size_bindings",
           "pack_law", "law_views", "work_views",
           "MODEL_NONE", "MODEL_SLIDING", "MODEL_COMPUTED_TORQUE"]

MODEL_NONE = 0
MODEL_SLIDING = 1
MODEL_COMPUTED_TORQUE = 2

# indices into LawData.flags
F_MODEL, F_ADAPT_A, F_FUZZY, F_ADAPT_THETA, F_FRICTION, F_FEEDBACK, F_ROBUST, F_ANTI_WINDUP, F_GAMMA_DIAGONAL = range(9)
N_FLAGS = 9


class LawData(NamedTuple):
    """Everything the law needs besides the state: flags, gains and known constants."""

    flags: np.ndarray  # int64 (N_FLAGS,)
    lam: np.ndarray  # (n, n)
    kd: np.ndarray  # (n, n)
    kp: np.ndarray  # (n, n)
    kv: np.ndarray  # (n, n)
    gamma: np.ndarray  # (p, p)
    centres: np.ndarray  # (n, m)
    widths: np.ndarray  # (n, m)
    grid: np.ndarray  # (n, 6) see FuzzyBasis.grid
    grid_step: np.ndarray  # (n, m)
    rate: np.ndarray  # (n,)  1 / lambda_i
    w: np.ndarray  # (n,)
    phi: np.ndarray  # (n,)
    friction: np.ndarray  # (n, 4) known friction fed forward
    constants: np.ndarray  # the controller model's known constants c
    a_lo: np.ndarray  # (p,) projection bounds of a^ (-inf / +inf: none)
    a_hi: np.ndarray  # (p,)
    leak: np.ndarray  # (2,) sigma-modification of the a^ law and of the Theta law (0: none)
    dead_zone: np.ndarray  # (2,) no adaptation of a^ / Theta while max_i |s_i| < this (0: none)


class LawWork(NamedTuple):
    """Scratch arrays, allocated once per simulation."""

    e: np.ndarray
    de: np.ndarray
    dq_r: np.ndarray
    ddq_r: np.ndarray
    Y: np.ndarray
    y0: np.ndarray
    xi: np.ndarray
    fc: np.ndarray
    g: np.ndarray  # (p,) Y^T s + sigma a^

    @staticmethod
    def allocate(n: int, p: int, m: int) -> "LawWork":
        return LawWork(
            np.empty(n), np.empty(n), np.empty(n), np.empty(n), np.empty((n, p)), np.empty(n),
            np.empty(m), np.empty(n), np.empty(p),
        )

    @staticmethod
    def size(n: int, p: int, m: int) -> int:
        """Entries of one buffer holding every array (see :func:`work_views`)."""
        return 6 * n + n * p + m + p


# -- the law across the Python / compiled boundary in two arrays ----------------------------
# A compiled function called from Python unboxes every array it is passed (~0.15 us each on a
# 2 GHz core): the law's 19 arrays and the work's 9 were half of a real-time step's cost.  The
# step API passes them packed instead, and the compiled side takes views.

#: LawData's float fields, in order, with the number of dimensions law_views gives each
_LAW_FLOAT_NDIM = (("lam", 2), ("kd", 2), ("kp", 2), ("kv", 2), ("gamma", 2), ("centres", 2), ("widths", 2),
                   ("grid", 2), ("grid_step", 2), ("rate", 1), ("w", 1), ("phi", 1), ("friction", 2),
                   ("constants", 1), ("a_lo", 1), ("a_hi", 1), ("leak", 1), ("dead_zone", 1))


def pack_law(L: LawData) -> tuple[np.ndarray, np.ndarray]:
    """``(F, I)``: every float array of ``L`` in one float64 buffer ``F``, and ``I = [flags,
    then (start, rows, cols) of each float field]`` (int64); :func:`law_views` undoes it.

    The buffer is a copy (valid while this process lives: a Pinocchio model's constants are
    callback addresses)."""
    if tuple(LawData._fields) != ("flags",) + tuple(f for f, _ in _LAW_FLOAT_NDIM):
        raise AssertionError("LawData's fields changed: update _LAW_FLOAT_NDIM and law_views")
    parts, layout, start = [], [], 0
    for name, ndim in _LAW_FLOAT_NDIM:
        a = np.asarray(getattr(L, name), dtype=np.float64)
        if a.ndim != ndim:
            raise ValueError(f"LawData.{name} has {a.ndim} dimensions, law_views expects {ndim}")
        layout += [start, a.shape[0], a.shape[1] if ndim == 2 else 0]
        parts.append(a.ravel())
        start += a.size
    I = np.concatenate([np.asarray(L.flags, dtype=np.int64), np.array(layout, dtype=np.int64)])
    return np.ascontiguousarray(np.concatenate(parts)), I


@helper(inline=True)
def _view1(F, I, k):
    o = N_FLAGS + 3 * k
    return F[I[o]:I[o] + I[o + 1]]


@helper(inline=True)
def _view2(F, I, k):
    o = N_FLAGS + 3 * k
    rows, cols = I[o + 1], I[o + 2]
    return F[I[o]:I[o] + rows * cols].reshape((rows, cols))


@helper(inline=True)
def law_views(F, I):
    """The :class:`LawData` that :func:`pack_law` packed, as views of ``F`` and ``I``."""
    return LawData(I[:N_FLAGS], _view2(F, I, 0), _view2(F, I, 1), _view2(F, I, 2), _view2(F, I, 3),
                   _view2(F, I, 4), _view2(F, I, 5), _view2(F, I, 6), _view2(F, I, 7), _view2(F, I, 8),
                   _view1(F, I, 9), _view1(F, I, 10), _view1(F, I, 11), _view2(F, I, 12), _view1(F, I, 13),
                   _view1(F, I, 14), _view1(F, I, 15), _view1(F, I, 16), _view1(F, I, 17))


@helper(inline=True)
def work_views(S, n, p, m):
    """A :class:`LawWork` as views of the first :meth:`LawWork.size` entries of ``S``."""
    return LawWork(S[0:n], S[n:2 * n], S[2 * n:3 * n], S[3 * n:4 * n], S[4 * n:4 * n + n * p].reshape((n, p)),
                   S[4 * n + n * p:5 * n + n * p], S[5 * n + n * p:5 * n + n * p + m],
                   S[5 * n + n * p + m:6 * n + n * p + m], S[6 * n + n * p + m:6 * n + n * p + m + p])


@higher_order
def control_law(q, dq, a_hat, theta, q_d, dq_d, ddq_d, L, W, tau, da, dtheta, s, fhat):
    """Evaluate the law: fills ``tau``, ``da`` (= d a_hat/dt), ``dtheta``, ``s`` and ``fhat``.

    ``theta`` and ``dtheta`` are the fuzzy weights flattened row by row (``theta[i*m + k]``)."""
    # (named-tuple fields are read once into locals: each read in a loop costs a refcount pair)
    n = N_JOINTS
    p = N_PARAMS
    m = L.centres.shape[1]
    fl = L.flags
    lam, gamma = L.lam, L.gamma
    e, de, dq_r, ddq_r, Y, y0 = W.e, W.de, W.dq_r, W.ddq_r, W.Y, W.y0
    for i in range(n):
        e[i] = q[i] - q_d[i]
        de[i] = dq[i] - dq_d[i]
        dq_r[i] = dq_d[i]
        ddq_r[i] = ddq_d[i]
        tau[i] = 0.0
        fhat[i] = 0.0
    matvec_add(lam, e, -1.0, dq_r, n, n)
    matvec_add(lam, de, -1.0, ddq_r, n, n)
    s_max = 0.0
    for i in range(n):
        s[i] = dq[i] - dq_r[i]
        if abs(s[i]) > s_max:
            s_max = abs(s[i])
    # (da and dtheta are written once, where they are known: no zeroing pass, which the compiler
    # turns into a memset call costing more than these few entries)
    adapt_a = fl[F_ADAPT_A] != 0 and s_max >= L.dead_zone[0]

    # model compensation (Slotine-Li / dual) or computed torque
    mode = fl[F_MODEL]
    if mode == MODEL_SLIDING:
        REGRESSOR(q, dq, dq_r, ddq_r, L.constants, Y, y0)
    elif mode == MODEL_COMPUTED_TORQUE:
        # v = ddq_d - Kv de - Kp e, reusing ddq_r as storage
        for i in range(n):
            ddq_r[i] = ddq_d[i]
        matvec_add(L.kv, de, -1.0, ddq_r, n, n)
        matvec_add(L.kp, e, -1.0, ddq_r, n, n)
        REGRESSOR(q, dq, dq, ddq_r, L.constants, Y, y0)
    if mode != MODEL_NONE:
        for i in range(n):
            tau[i] += y0[i]
        matvec_add(Y, a_hat, 1.0, tau, n, p)
    if mode != MODEL_NONE and adapt_a:
        # da = -Gamma (Y^T s + sigma a^)
        sigma = L.leak[0]
        g = W.g
        for j in range(p):
            acc = sigma * a_hat[j]
            for i in range(n):
                acc += Y[i, j] * s[i]
            g[j] = acc
        a_lo, a_hi = L.a_lo, L.a_hi
        diagonal = fl[F_GAMMA_DIAGONAL] != 0
        for k in range(p):
            if diagonal:  # the usual case: p products, not p^2 (4900 for a 7-joint arm)
                acc = -gamma[k, k] * g[k]
            else:
                acc = 0.0
                for j in range(p):
                    acc -= gamma[k, j] * g[j]
            # projection: no motion out of the box [a_lo, a_hi]
            if (a_hat[k] >= a_hi[k] and acc > 0.0) or (a_hat[k] <= a_lo[k] and acc < 0.0):
                acc = 0.0
            da[k] = acc
    else:
        for j in range(p):
            da[j] = 0.0

    # adaptive fuzzy friction compensation
    fuzzy = fl[F_FUZZY] != 0
    adapt = fuzzy and fl[F_ADAPT_THETA] != 0 and s_max >= L.dead_zone[1]
    if fuzzy:
        xi, rate = W.xi, L.rate
        centres, widths, grid, step = L.centres, L.widths, L.grid, L.grid_step
        sigma_t = L.leak[1]
        for i in range(n):
            # xi = mu / total: one division, overlapping the sums below
            inv = 1.0 / basis_weights(dq[i], i, centres, widths, grid, step, xi)
            acc = 0.0
            for k in range(m):
                acc += theta[i * m + k] * xi[k]
            fhat[i] += acc * inv
            if adapt:
                gi = -rate[i] * s[i] * inv
                gs = -rate[i] * sigma_t
                for k in range(m):
                    dtheta[i * m + k] = gi * xi[k] + gs * theta[i * m + k]
    if not adapt:
        for k in range(dtheta.shape[0]):
            dtheta[k] = 0.0

    # known friction fed forward
    if fl[F_FRICTION] != 0:
        fc = W.fc
        stribeck_friction(dq, L.friction, fc, n)
        for i in range(n):
            fhat[i] += fc[i]

    for i in range(n):
        tau[i] += fhat[i]
    if fl[F_FEEDBACK] != 0:
        matvec_add(L.kd, s, -1.0, tau, n, n)
    if fl[F_ROBUST] != 0:
        w, phi = L.w, L.phi
        for i in range(n):
            tau[i] -= w[i] * tanh(s[i] / phi[i])


@helper
def saturate(tau, limit, n=-1):
    """Clip ``tau`` to ``[-limit, limit]`` in place; True if any joint was clipped."""
    hit = False
    for i in range(tau.shape[0] if n < 0 else n):
        if tau[i] > limit[i]:
            tau[i] = limit[i]
            hit = True
        elif tau[i] < -limit[i]:
            tau[i] = -limit[i]
            hit = True
    return hit


@helper
def project(a, lo, hi, p=-1):
    """Clamp ``a`` into the box ``[lo, hi]`` in place (NaN stays NaN, to be reported)."""
    for j in range(a.shape[0] if p < 0 else p):
        if a[j] < lo[j]:
            a[j] = lo[j]
        elif a[j] > hi[j]:
            a[j] = hi[j]


@higher_order
def controller_step(q, dq, z, q_d, dq_d, ddq_d, L, W, period, limit, tau, z_next, s, fhat, dz):
    """One sample of the digital controller (sampled-data mode and the real-time step API).

    ``z = [a^, vec Theta]`` is the controller state at this sample.  Fills the torque ``tau``
    (clipped to ``limit``), and ``z_next = z + period * dz/dt`` (forward Euler of eqs. 5 and 12;
    frozen while saturated when the controller has anti-windup; ``a^`` projected onto its box).
    Returns True if the torque was clipped.
    """
    p = N_PARAMS
    control_law(q, dq, z[:p], z[p:], q_d, dq_d, ddq_d, L, W, tau, dz[:p], dz[p:], s, fhat)
    hit = saturate(tau, limit, N_JOINTS)
    freeze = hit and L.flags[F_ANTI_WINDUP] != 0
    for j in range(z.shape[0]):
        z_next[j] = z[j] if freeze else z[j] + period * dz[j]
    project(z_next[:p], L.a_lo, L.a_hi, p)
    return hit
