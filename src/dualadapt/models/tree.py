r"""Compiled rigid-body dynamics of a kinematic tree: the recursions, in numba, on arrays.

A tree of ``n`` one-degree-of-freedom joints (revolute or prismatic, about any axis; fixed
joints are merged into their parent body by the loader) is described by one float64 array, the
model's constants ``c`` (:func:`tree_constants` builds it from a Pinocchio model, checks what it
can take and says why not):

=============  ==============================================================================
``c[0]``       a tag the Python side checks (:data:`TREE_TAG`)
``c[1]``       ``n``
``c[2:5]``     gravity (linear, world frame), e.g. ``[0, 0, -9.81]``
then, per      ``parent`` (0: the fixed base), ``kind`` (0 revolute, 1 prismatic), the joint's
joint ``i``    velocity index, its unit axis ``u`` (3, in the joint frame), the joint placement
(19 each)      :math:`{}^{\lambda}M_{J_i}` in its parent: ``R0`` (9, row-major), ``p0`` (3), and the
               joint's armature (reflected rotor inertia, Pinocchio's ``model.armature``)
=============  ==============================================================================

so that :math:`{}^{\lambda}M_i(q) = {}^{\lambda}M_{J_i}\, M_J(q_i)`, with :math:`M_J` a rotation
by :math:`q_i` about ``u`` or a translation by :math:`q_i u`, and the motion subspace
:math:`S_i = (0, u)` or :math:`(u, 0)` (:mod:`.spatial` has the conventions).  Parents come before
their children (Pinocchio's depth-first order).  The inertial parameters are ten per body,
:math:`\pi_i` in Pinocchio's order (the model's parameter vector ``a``).

The armature adds to the diagonal of ``D`` (and ``armature_i w_i`` to the torque), as in
Pinocchio's ``rnea``, ``crba`` and ``aba``.  It is a known constant of the tree, not a parameter:
the regressor has no column for it (nor has Pinocchio's) and its torque is the known part,
:math:`y_0 = \operatorname{armature} \circ \ddot q_r`.

Every algorithm is one pass over the tree (Featherstone 2008, ch. 5-6) with its work on the
stack (:func:`~dualadapt._linalg.stack_array`): nothing allocated, no Python, no GIL, so the
compiled closed loop and the real-time step call them like the two-link arm's kernels.

**The two-velocity Newton-Euler recursion** (:func:`rnea2`).  With two velocities :math:`v_+,
v_-` and an acceleration :math:`w`, the forward pass

.. math::

    \nu_{\pm,i} = {}^{i}X_{\lambda}\nu_{\pm,\lambda} + S_i v_{\pm,i}, \qquad
    \alpha_i = {}^{i}X_{\lambda}\alpha_{\lambda} + S_i w_i + \nu_{+,i}\times S_i v_{+,i}
               - \nu_{-,i}\times S_i v_{-,i}, \qquad \alpha_0 = -g\ \text{(or 0)},

    f_i = \mathcal I_i \alpha_i + \nu_{+,i}\times^*\mathcal I_i\nu_{+,i} - \nu_{-,i}\times^*\mathcal I_i\nu_{-,i}

and the backward pass :math:`\tau_i = S_i^T f_i`, :math:`f_\lambda \mathrel{+}= {}^{\lambda}X^*_i f_i`
give :math:`\tau = D w + C(v_+)v_+ - C(v_-)v_- + G`, the Newton-Euler torque at :math:`v_+` less
the gravity-free one at :math:`v_-` (the quadratic terms of each pass are those of its own
velocity, so the two passes share the kinematics).  As :math:`C(v)v` is quadratic in :math:`v`
and its Christoffel form symmetric, :math:`v_\pm = (\dot q \pm \dot q_r)/2` gives
:math:`C(q, \dot q)\dot q_r` with ``C`` the Christoffel matrix (the package's model contract,
:mod:`.base`): the Slotine-Li reference torque

.. math::

    D(q)\ddot q_r + C(q, \dot q)\dot q_r + G(q) = Y(q, \dot q, \dot q_r, \ddot q_r)\, a,

whose regressor :func:`tree_regressor` (and ``y0``, the armature's torque) is the same recursion
with each body's force written as its 6 x 10 block
:math:`A(\alpha_i) + \nu_{+,i}\times^* A(\nu_{+,i}) - \nu_{-,i}\times^* A(\nu_{-,i})`
(``_body_block``; :math:`A` of :mod:`.spatial`) and projected on every joint axis between the
body and the base (Atkeson, An and Hollerbach 1986).  This is what Pinocchio's joint-torque regressor
gives in two calls, :math:`R(q, v_+, \ddot q_r) - R_0(q, v_-, 0)` (the package's callback path),
in one pass.

The mass matrix is the composite-rigid-body algorithm (:func:`tree_mass`), the forward dynamics
``D^-1 (f - C dq - G)`` a Cholesky solve of it against one Newton-Euler pass
(:func:`tree_forward`), and :func:`tree_coriolis` the Christoffel matrix column by column from
the same two-velocity pass.
"""

from __future__ import annotations

import math

import numpy as np

from .._jit import helper, kernel
from .._linalg import as_matrix, cholesky_solve, stack_array
from .base import ModelKernels
from .spatial import cross, force_act, force_cross, inertia_apply, inertia_to_parent, motion_cross, motion_inverse_act

__all__ = ["MAX_JOINTS", "TREE_TAG", "TREE_KERNELS", "tree_constants", "tree_unsupported", "rnea2",
           "placements", "tree_mass", "tree_coriolis", "tree_gravity", "tree_regressor", "tree_forward",
           "tree_inverse"]

#: the most joints the compiled path takes (its work lives on the stack); a larger robot runs
#: through Pinocchio's callbacks
MAX_JOINTS = 32
#: ``c[0]`` of a tree's constants
TREE_TAG = 161803398874989.0

_HEAD = 5  # tag, n, gravity (3)
_JS = 19  # per joint: parent, kind, index, axis (3), R0 (9), p0 (3), armature
_WS = 36  # per joint on the stack: R (9), p (3), nu+ (6), nu- (6), alpha (6), f (6)
_WORK = _WS * (MAX_JOINTS + 1)
_VEC = MAX_JOINTS
_AXIS = 6 * MAX_JOINTS  # per joint: the axes of its ancestors in its frame (tree_regressor)
_AXES = _AXIS * (MAX_JOINTS + 1)
_DEPTHS = MAX_JOINTS + 1
_MAT = MAX_JOINTS * MAX_JOINTS


# -- the tree's constants ----------------------------------------------------------------------
_REVOLUTE = {"JointModelRX": (1.0, 0.0, 0.0), "JointModelRY": (0.0, 1.0, 0.0), "JointModelRZ": (0.0, 0.0, 1.0)}
_PRISMATIC = {"JointModelPX": (1.0, 0.0, 0.0), "JointModelPY": (0.0, 1.0, 0.0), "JointModelPZ": (0.0, 0.0, 1.0)}


def _joint_axis(joint) -> tuple[int, np.ndarray] | str:
    name = joint.shortname()
    if name in _REVOLUTE:
        return 0, np.array(_REVOLUTE[name])
    if name in _PRISMATIC:
        return 1, np.array(_PRISMATIC[name])
    if name in ("JointModelRevoluteUnaligned", "JointModelPrismaticUnaligned"):
        return int(name.startswith("JointModelPrismatic")), np.asarray(joint.extract().axis, dtype=float)
    return name


def tree_unsupported(model) -> str | None:
    """Why the compiled path cannot take this ``pinocchio.Model`` (None: it can)."""
    n = model.njoints - 1
    if n > MAX_JOINTS:
        return f"{n} joints, more than the compiled dynamics' {MAX_JOINTS}"
    for i in range(1, model.njoints):
        j = model.joints[i]
        kind = _joint_axis(j)
        if isinstance(kind, str):
            return (f"joint {model.names[i]!r} is a {kind[len('JointModel'):]} joint; the compiled dynamics take "
                    f"revolute and prismatic joints (about any axis)")
        if j.nv != 1 or j.idx_v != i - 1:
            return f"joint {model.names[i]!r} is not a one-degree-of-freedom joint in tree order"
        if abs(float(np.linalg.norm(kind[1])) - 1.0) > 1e-12:
            return f"joint {model.names[i]!r} has an axis that is not a unit vector"
    return None


def tree_constants(model) -> np.ndarray:
    """The constants array of a ``pinocchio.Model`` (module docstring), read-only; raises
    ValueError naming what it cannot take (:func:`tree_unsupported`)."""
    why = tree_unsupported(model)
    if why is not None:
        raise ValueError(why)
    n = model.njoints - 1
    c = np.zeros(_HEAD + _JS * n)
    c[0], c[1] = TREE_TAG, n
    c[2:5] = model.gravity.linear
    for i in range(1, n + 1):
        kind, axis = _joint_axis(model.joints[i])
        M = model.jointPlacements[i]
        o = _HEAD + _JS * (i - 1)
        c[o:o + 3] = model.parents[i], kind, model.joints[i].idx_v
        c[o + 3:o + 6] = axis
        c[o + 6:o + 15] = np.asarray(M.rotation).reshape(9)
        c[o + 15:o + 18] = M.translation
        c[o + 18] = model.armature[model.joints[i].idx_v]
    c.setflags(write=False)
    return c


# -- the recursions ------------------------------------------------------------------------------
@helper
def _load3(W, o):
    return W[o], W[o + 1], W[o + 2]


@helper
def _load6(W, o):
    return W[o], W[o + 1], W[o + 2], W[o + 3], W[o + 4], W[o + 5]


@helper
def _rotation(W, o):
    return W[o], W[o + 1], W[o + 2], W[o + 3], W[o + 4], W[o + 5], W[o + 6], W[o + 7], W[o + 8]


@helper
def _store6(W, o, x):
    for k in range(6):
        W[o + k] = x[k]


@helper
def _joint_motion(c, o, x):
    """:math:`S_i x`: the motion of joint ``i`` (constants at ``o``) at rate ``x``."""
    ux, uy, uz = c[o + 3] * x, c[o + 4] * x, c[o + 5] * x
    if c[o + 1] == 0.0:
        return 0.0, 0.0, 0.0, ux, uy, uz
    return ux, uy, uz, 0.0, 0.0, 0.0


@helper
def _project(c, o, f):
    """:math:`S_i^T f`."""
    if c[o + 1] == 0.0:
        return c[o + 3] * f[3] + c[o + 4] * f[4] + c[o + 5] * f[5]
    return c[o + 3] * f[0] + c[o + 4] * f[1] + c[o + 5] * f[2]


@helper
def placements(q, c, W):
    """Every joint's :math:`{}^{\\lambda}M_i(q) = (R, p)` into ``W`` (at ``_WS * i``)."""
    n = int(c[1])
    for i in range(1, n + 1):
        o = _HEAD + _JS * (i - 1)
        w = _WS * i
        x = q[int(c[o + 2])]
        ux, uy, uz = c[o + 3], c[o + 4], c[o + 5]
        if c[o + 1] == 0.0:  # R = R0 Rot(u, x) (Rodrigues), p = p0
            s, co = math.sin(x), math.cos(x)
            t = 1.0 - co
            r00, r01, r02 = co + t * ux * ux, t * ux * uy - s * uz, t * ux * uz + s * uy
            r10, r11, r12 = t * ux * uy + s * uz, co + t * uy * uy, t * uy * uz - s * ux
            r20, r21, r22 = t * ux * uz - s * uy, t * uy * uz + s * ux, co + t * uz * uz
            for a in range(3):
                A0, A1, A2 = c[o + 6 + 3 * a], c[o + 7 + 3 * a], c[o + 8 + 3 * a]
                W[w + 3 * a] = A0 * r00 + A1 * r10 + A2 * r20
                W[w + 3 * a + 1] = A0 * r01 + A1 * r11 + A2 * r21
                W[w + 3 * a + 2] = A0 * r02 + A1 * r12 + A2 * r22
                W[w + 9 + a] = c[o + 15 + a]
        else:  # R = R0, p = p0 + R0 u x
            for a in range(3):
                A0, A1, A2 = c[o + 6 + 3 * a], c[o + 7 + 3 * a], c[o + 8 + 3 * a]
                W[w + 3 * a] = A0
                W[w + 3 * a + 1] = A1
                W[w + 3 * a + 2] = A2
                W[w + 9 + a] = c[o + 15 + a] + (A0 * ux + A1 * uy + A2 * uz) * x


@helper
def _forward_pass(vp, vm, acc, gravity, c, W):
    """The forward pass of the module's two-velocity recursion: ``nu+, nu-, alpha`` of every body
    into ``W`` (placements already there).  ``vm`` may be the zero vector."""
    n = int(c[1])
    for i in range(1, n + 1):
        o = _HEAD + _JS * (i - 1)
        w = _WS * i
        par = int(c[o])
        k = int(c[o + 2])
        R = _rotation(W, w)
        p = _load3(W, w + 9)
        if par == 0:
            np_ = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
            nm = np_
            if gravity:
                a0 = (-c[2], -c[3], -c[4], 0.0, 0.0, 0.0)
                al = motion_inverse_act(R, p, a0)
            else:
                al = np_
        else:
            pw = _WS * par
            np_ = motion_inverse_act(R, p, _load6(W, pw + 12))
            nm = motion_inverse_act(R, p, _load6(W, pw + 18))
            al = motion_inverse_act(R, p, _load6(W, pw + 24))
        sp = _joint_motion(c, o, vp[k])
        sm = _joint_motion(c, o, vm[k])
        sa = _joint_motion(c, o, acc[k])
        np_ = (np_[0] + sp[0], np_[1] + sp[1], np_[2] + sp[2], np_[3] + sp[3], np_[4] + sp[4], np_[5] + sp[5])
        nm = (nm[0] + sm[0], nm[1] + sm[1], nm[2] + sm[2], nm[3] + sm[3], nm[4] + sm[4], nm[5] + sm[5])
        xp = motion_cross(np_, sp)
        xm = motion_cross(nm, sm)
        _store6(W, w + 12, np_)
        _store6(W, w + 18, nm)
        for j in range(6):
            W[w + 24 + j] = al[j] + sa[j] + xp[j] - xm[j]


@helper
def _newton_euler(vp, vm, acc, gravity, a, c, W, tau):
    """The two-velocity recursion on placements already in ``W``."""
    n = int(c[1])
    _forward_pass(vp, vm, acc, gravity, c, W)
    for i in range(1, n + 1):
        w = _WS * i
        al = _load6(W, w + 24)
        np_ = _load6(W, w + 12)
        nm = _load6(W, w + 18)
        o = 10 * (i - 1)
        fa = inertia_apply(a, o, al)
        fp = force_cross(np_, inertia_apply(a, o, np_))
        fm = force_cross(nm, inertia_apply(a, o, nm))
        for j in range(6):
            W[w + 30 + j] = fa[j] + fp[j] - fm[j]
    for i in range(n, 0, -1):
        o = _HEAD + _JS * (i - 1)
        w = _WS * i
        f = _load6(W, w + 30)
        k = int(c[o + 2])
        tau[k] = _project(c, o, f) + c[o + 18] * acc[k]
        par = int(c[o])
        if par > 0:
            g = force_act(_rotation(W, w), _load3(W, w + 9), f)
            pw = _WS * par + 30
            for j in range(6):
                W[pw + j] += g[j]


@helper
def rnea2(q, vp, vm, acc, gravity, a, c, tau):
    """``tau = D(q) acc + C(vp) vp - C(vm) vm + G(q)`` (``G`` only where ``gravity``) of the
    parameters ``a``: the module's two-velocity Newton-Euler recursion."""
    W = stack_array(_WORK)
    placements(q, c, W)
    _newton_euler(vp, vm, acc, gravity, a, c, W, tau)


@helper
def _crba(a, c, D, W):
    """The mass matrix of the parameters ``a`` by the composite-rigid-body algorithm, on
    placements already in ``W`` (the composite inertias overwrite its velocities)."""
    n = int(c[1])
    for i in range(n):
        for j in range(n):
            D[i, j] = 0.0  # (entries between joints on different branches stay zero)
    for i in range(1, n + 1):  # composite inertias start as the bodies' own, at W[w + 12 : w + 22]
        w = _WS * i
        for j in range(10):
            W[w + 12 + j] = a[10 * (i - 1) + j]
    for i in range(n, 0, -1):
        o = _HEAD + _JS * (i - 1)
        w = _WS * i
        ki = int(c[o + 2])
        f = inertia_apply(W, w + 12, _joint_motion(c, o, 1.0))
        D[ki, ki] = _project(c, o, f) + c[o + 18]
        j = i
        while int(c[_HEAD + _JS * (j - 1)]) > 0:
            wj = _WS * j
            f = force_act(_rotation(W, wj), _load3(W, wj + 9), f)
            j = int(c[_HEAD + _JS * (j - 1)])
            oj = _HEAD + _JS * (j - 1)
            kj = int(c[oj + 2])
            v = _project(c, oj, f)
            D[kj, ki] = v
            D[ki, kj] = v
        par = int(c[o])
        if par > 0:
            inertia_to_parent(_rotation(W, w), _load3(W, w + 9), W, w + 12, W, _WS * par + 12)


# -- the model kernels (signatures of dualadapt._jit) ---------------------------------------------
@kernel
def tree_mass(q, a, c, D):
    """``D <- D(q)``."""
    W = stack_array(_WORK)
    placements(q, c, W)
    _crba(a, c, D, W)


@kernel
def tree_gravity(q, a, c, G):
    """``G <- G(q)``."""
    z = stack_array(_VEC)
    for i in range(int(c[1])):
        z[i] = 0.0
    rnea2(q, z, z, z, True, a, c, G)


@kernel
def tree_coriolis(q, dq, a, c, C):
    """``C <- C(q, dq)``, the Christoffel matrix: column ``j`` is ``C(q, dq) e_j``, the
    gravity-free two-velocity pass at ``(dq +- e_j) / 2``."""
    n = int(c[1])
    vp = stack_array(_VEC)
    vm = stack_array(_VEC)
    z = stack_array(_VEC)
    col = stack_array(_VEC)
    for i in range(n):
        z[i] = 0.0
    for j in range(n):
        for i in range(n):
            vp[i] = 0.5 * dq[i]
            vm[i] = 0.5 * dq[i]
        vp[j] += 0.5
        vm[j] -= 0.5
        rnea2(q, vp, vm, z, False, a, c, col)
        for i in range(n):
            C[i, j] = col[i]


@helper
def _body_block(al, vp, vm, B):
    r"""Body ``b``'s 6 x 10 regressor block :math:`A(\alpha) + \nu_+ \times^* A(\nu_+) - \nu_-
    \times^* A(\nu_-)` (:mod:`.spatial`), written out: into ``B`` columns 0-3 (6 entries each),
    then the angular part of columns 4-9 (3 each; their linear part is zero).

    With :math:`\nu = (v, \omega)`: the mass column is :math:`(\omega \times v, 0)`; the
    column of :math:`h_k` is :math:`(\omega\omega_k - e_k|\omega|^2,\ \omega v_k - v\omega_k)`;
    that of an entry of ``I`` is :math:`(0,\ \omega \times I_k(\omega))`, :math:`I_k(\omega)`
    the column of :math:`I\omega` that multiplies it; and :math:`A(\alpha)` adds
    :math:`(x, 0)`, :math:`(y \times e_k, e_k \times x)` and :math:`(0, I_k(y))` for
    :math:`\alpha = (x, y)`."""
    x0, x1, x2, y0, y1, y2 = al
    v0, v1, v2, w0, w1, w2 = vp
    u0, u1, u2, k0, k1, k2 = vm
    # mass
    c0, c1, c2 = cross(w0, w1, w2, v0, v1, v2)
    d0, d1, d2 = cross(k0, k1, k2, u0, u1, u2)
    B[0], B[1], B[2], B[3], B[4], B[5] = x0 + c0 - d0, x1 + c1 - d1, x2 + c2 - d2, 0.0, 0.0, 0.0
    # first moments h_x, h_y, h_z
    ww = w0 * w0 + w1 * w1 + w2 * w2
    kk = k0 * k0 + k1 * k1 + k2 * k2
    for k in range(3):
        wk, vk, kq, uq = (w0, v0, k0, u0) if k == 0 else ((w1, v1, k1, u1) if k == 1 else (w2, v2, k2, u2))
        e0, e1, e2 = (1.0, 0.0, 0.0) if k == 0 else ((0.0, 1.0, 0.0) if k == 1 else (0.0, 0.0, 1.0))
        a0, a1, a2 = cross(y0, y1, y2, e0, e1, e2)
        b0, b1, b2 = cross(e0, e1, e2, x0, x1, x2)
        o = 6 + 6 * k
        B[o] = a0 + w0 * wk - e0 * ww - (k0 * kq - e0 * kk)
        B[o + 1] = a1 + w1 * wk - e1 * ww - (k1 * kq - e1 * kk)
        B[o + 2] = a2 + w2 * wk - e2 * ww - (k2 * kq - e2 * kk)
        B[o + 3] = b0 + w0 * vk - v0 * wk - (k0 * uq - u0 * kq)
        B[o + 4] = b1 + w1 * vk - v1 * wk - (k1 * uq - u1 * kq)
        B[o + 5] = b2 + w2 * vk - v2 * wk - (k2 * uq - u2 * kq)
    # rotational inertia Ixx, Ixy, Iyy, Ixz, Iyz, Izz: I_k(y) + w x I_k(w) - k x I_k(k)
    B[24], B[25], B[26] = y0, w2 * w0 - k2 * k0, -w1 * w0 + k1 * k0
    B[27], B[28], B[29] = y1 - w2 * w0 + k2 * k0, y0 + w2 * w1 - k2 * k1, w0 * w0 - w1 * w1 - k0 * k0 + k1 * k1
    B[30], B[31], B[32] = -w2 * w1 + k2 * k1, y1, w0 * w1 - k0 * k1
    B[33], B[34], B[35] = y2 + w1 * w0 - k1 * k0, w2 * w2 - w0 * w0 - k2 * k2 + k0 * k0, y0 - w1 * w2 + k1 * k2
    B[36], B[37], B[38] = w1 * w1 - w2 * w2 - k1 * k1 + k2 * k2, y2 - w0 * w1 + k0 * k1, y1 + w0 * w2 - k0 * k2
    B[39], B[40], B[41] = w1 * w2 - k1 * k2, -w0 * w2 + k0 * k2, y2


@helper
def _dot6(W, o, f):
    return W[o] * f[0] + W[o + 1] * f[1] + W[o + 2] * f[2] + W[o + 3] * f[3] + W[o + 4] * f[4] + W[o + 5] * f[5]


@kernel
def tree_regressor(q, dq, dq_r, ddq_r, c, Y, y0):
    r"""``Y, y0`` with ``D ddq_r + C(q, dq) dq_r + G = Y a + y0`` (module docstring; ``y0`` is the
    armature's torque).

    Entry ``Y[i, body b]`` is :math:`S_i^T\,{}^{i}X^*_b B_b = ({}^{b}X_i S_i)^T B_b`: rather than
    carry the 6 x 10 block up to every ancestor, each ancestor's axis is carried down to the body
    (one motion transform per pair, ``S`` below: the axes of body ``b``'s ancestors, from the
    base, in ``b``'s frame)."""
    n = int(c[1])
    W = stack_array(_WORK)
    vp = stack_array(_VEC)
    vm = stack_array(_VEC)
    for i in range(n):
        vp[i] = 0.5 * (dq[i] + dq_r[i])
        vm[i] = 0.5 * (dq[i] - dq_r[i])
    for i in range(1, n + 1):
        o = _HEAD + _JS * (i - 1)
        k = int(c[o + 2])
        y0[k] = c[o + 18] * ddq_r[k]
    placements(q, c, W)
    _forward_pass(vp, vm, ddq_r, True, c, W)
    for i in range(Y.shape[0]):
        for j in range(Y.shape[1]):
            Y[i, j] = 0.0
    S = stack_array(_AXES)
    B = stack_array(42)
    depth = stack_array(_DEPTHS)
    depth[0] = 0.0
    for b in range(1, n + 1):
        o = _HEAD + _JS * (b - 1)
        w = _WS * b
        par = int(c[o])
        d = int(depth[par])
        depth[b] = d + 1
        sb = _AXIS * b
        if d > 0:
            R = _rotation(W, w)
            p = _load3(W, w + 9)
            sp = _AXIS * par
            for k in range(d):
                _store6(S, sb + 6 * k, motion_inverse_act(R, p, _load6(S, sp + 6 * k)))
        _store6(S, sb + 6 * d, _joint_motion(c, o, 1.0))
        _body_block(_load6(W, w + 24), _load6(W, w + 12), _load6(W, w + 18), B)
        # the ancestors from b up: levels d, d - 1, ..., 0
        i = b
        for k in range(d, -1, -1):
            oi = _HEAD + _JS * (i - 1)
            row = int(c[oi + 2])
            o6 = sb + 6 * k
            for col in range(4):
                Y[row, 10 * (b - 1) + col] = _dot6(S, o6, _load6(B, 6 * col))
            for col in range(6):
                Y[row, 10 * (b - 1) + 4 + col] = S[o6 + 3] * B[24 + 3 * col] + S[o6 + 4] * B[25 + 3 * col] + \
                    S[o6 + 5] * B[26 + 3 * col]
            i = int(c[oi])


@kernel
def tree_forward(q, dq, f, a, c, ddq):
    """``ddq = D^-1 (f - C dq - G)``: the composite-rigid-body mass matrix, one Newton-Euler pass
    for ``C dq + G`` and a Cholesky solve; False if ``D(q)`` is not positive definite."""
    n = int(c[1])
    W = stack_array(_WORK)
    D = stack_array(_MAT)
    L = stack_array(_MAT)
    z = stack_array(_VEC)
    b = stack_array(_VEC)
    for i in range(n):
        z[i] = 0.0
    placements(q, c, W)
    _newton_euler(dq, z, z, True, a, c, W, b)
    for i in range(n):
        b[i] = f[i] - b[i]
    Dm = as_matrix(D, n, n)
    _crba(a, c, Dm, W)
    return cholesky_solve(Dm, b[:n], as_matrix(L, n, n), ddq)


@kernel
def tree_inverse(q, dq, ddq, a, c, tau):
    """``tau <- D ddq + C dq + G``: one Newton-Euler pass."""
    z = stack_array(_VEC)
    for i in range(int(c[1])):
        z[i] = 0.0
    rnea2(q, dq, z, ddq, True, a, c, tau)


#: the kernels of every tree (the constants say which tree)
TREE_KERNELS = ModelKernels(tree_mass, tree_coriolis, tree_gravity, tree_regressor, tree_forward, tree_inverse)
