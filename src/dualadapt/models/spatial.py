r"""Spatial (6-D) vector algebra for the compiled kinematic-tree dynamics (:mod:`.tree`).

Pinocchio's conventions throughout (Featherstone, *Rigid Body Dynamics Algorithms*, 2008, ch. 2,
with the linear part first): a motion :math:`m = (v, \omega)` and a force :math:`f = (f, n)`
are 6-tuples ``(lin x, y, z, ang x, y, z)``; a placement :math:`{}^{\lambda}M_i = (R, p)` maps
the coordinates of frame ``i`` to those of its parent :math:`\lambda`:

.. math::

    {}^{\lambda}M_i \cdot (f, n) = (R f,\ R n + p \times R f), \qquad
    {}^{\lambda}M_i^{-1} \cdot (v, \omega) = (R^T (v - p \times \omega),\ R^T \omega),

    (v_1, \omega_1) \times (v_2, \omega_2) = (\omega_1 \times v_2 + v_1 \times \omega_2,\
    \omega_1 \times \omega_2), \qquad
    (v, \omega) \times^* (f, n) = (\omega \times f,\ \omega \times n + v \times f).

A body's ten inertial parameters are Pinocchio's ``toDynamicParameters`` order
:math:`\pi = [m, h_x, h_y, h_z, I_{xx}, I_{xy}, I_{yy}, I_{xz}, I_{yz}, I_{zz}]` (``h = m c``, the
rotational inertia ``I`` about the frame's origin), and the spatial inertia acts linearly in them:

.. math::

    \mathcal I(\pi)\,(v, \omega) = (m v + \omega \times h,\ I \omega + h \times v) = A(v, \omega)\,\pi,

(Atkeson, An and Hollerbach, IJRR 5(3), 1986: the regressor of :mod:`.tree` writes out the columns
of :math:`A`).  Vectors and rotations are tuples (kept in registers); rotations row-major 9-tuples.
"""

from __future__ import annotations

from .._jit import helper

__all__ = ["cross", "rot_t", "rot", "motion_inverse_act", "force_act", "motion_cross", "force_cross",
           "inertia_apply", "inertia_to_parent"]


@helper
def cross(a0, a1, a2, b0, b1, b2):
    """``a x b`` of two 3-vectors given by their components."""
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


@helper
def rot(R, x0, x1, x2):
    """``R x``."""
    return (R[0] * x0 + R[1] * x1 + R[2] * x2, R[3] * x0 + R[4] * x1 + R[5] * x2,
            R[6] * x0 + R[7] * x1 + R[8] * x2)


@helper
def rot_t(R, x0, x1, x2):
    """``R^T x``."""
    return (R[0] * x0 + R[3] * x1 + R[6] * x2, R[1] * x0 + R[4] * x1 + R[7] * x2,
            R[2] * x0 + R[5] * x1 + R[8] * x2)


@helper
def motion_inverse_act(R, p, m):
    """:math:`M^{-1} \\cdot m`: a parent-frame motion in the child frame."""
    px, py, pz = p
    c0, c1, c2 = cross(px, py, pz, m[3], m[4], m[5])
    v0, v1, v2 = rot_t(R, m[0] - c0, m[1] - c1, m[2] - c2)
    w0, w1, w2 = rot_t(R, m[3], m[4], m[5])
    return v0, v1, v2, w0, w1, w2


@helper
def force_act(R, p, f):
    """:math:`M \\cdot f`: a child-frame force in the parent frame."""
    f0, f1, f2 = rot(R, f[0], f[1], f[2])
    n0, n1, n2 = rot(R, f[3], f[4], f[5])
    c0, c1, c2 = cross(p[0], p[1], p[2], f0, f1, f2)
    return f0, f1, f2, n0 + c0, n1 + c1, n2 + c2


@helper
def motion_cross(a, b):
    """:math:`a \\times b` of two motions."""
    x0, x1, x2 = cross(a[3], a[4], a[5], b[0], b[1], b[2])
    y0, y1, y2 = cross(a[0], a[1], a[2], b[3], b[4], b[5])
    w0, w1, w2 = cross(a[3], a[4], a[5], b[3], b[4], b[5])
    return x0 + y0, x1 + y1, x2 + y2, w0, w1, w2


@helper
def force_cross(m, f):
    """:math:`m \\times^* f` of a motion and a force."""
    f0, f1, f2 = cross(m[3], m[4], m[5], f[0], f[1], f[2])
    a0, a1, a2 = cross(m[3], m[4], m[5], f[3], f[4], f[5])
    b0, b1, b2 = cross(m[0], m[1], m[2], f[0], f[1], f[2])
    return f0, f1, f2, a0 + b0, a1 + b1, a2 + b2


@helper
def inertia_apply(pi, o, m):
    """:math:`\\mathcal I(\\pi) m` for the ten parameters ``pi[o:o + 10]``."""
    mass, hx, hy, hz = pi[o], pi[o + 1], pi[o + 2], pi[o + 3]
    ixx, ixy, iyy, ixz, iyz, izz = pi[o + 4], pi[o + 5], pi[o + 6], pi[o + 7], pi[o + 8], pi[o + 9]
    v0, v1, v2, w0, w1, w2 = m
    a0, a1, a2 = cross(w0, w1, w2, hx, hy, hz)
    b0, b1, b2 = cross(hx, hy, hz, v0, v1, v2)
    return (mass * v0 + a0, mass * v1 + a1, mass * v2 + a2,
            ixx * w0 + ixy * w1 + ixz * w2 + b0,
            ixy * w0 + iyy * w1 + iyz * w2 + b1,
            ixz * w0 + iyz * w1 + izz * w2 + b2)


@helper
def inertia_to_parent(R, p, pi, o, out, po):
    r"""Add the ten parameters ``pi[o:o + 10]`` of a body expressed in frame ``i`` into
    ``out[po:po + 10]``, expressed in the parent frame of :math:`{}^{\lambda}M_i = (R, p)`:

    .. math::

        h' = R h + m p, \qquad
        I' = R I R^T + m(|p|^2 1 - p p^T) + 2 (R h \cdot p) 1 - (R h) p^T - p (R h)^T

    (the parallel-axis theorem written without dividing by the mass)."""
    mass = pi[o]
    r0, r1, r2 = rot(R, pi[o + 1], pi[o + 2], pi[o + 3])
    ixx, ixy, iyy, ixz, iyz, izz = pi[o + 4], pi[o + 5], pi[o + 6], pi[o + 7], pi[o + 8], pi[o + 9]
    # R I R^T, column by column: R (I R^T e_j) = R (I (row j of R))
    a0, a1, a2 = R[0], R[1], R[2]
    b0, b1, b2 = R[3], R[4], R[5]
    c0, c1, c2 = R[6], R[7], R[8]
    ia = (ixx * a0 + ixy * a1 + ixz * a2, ixy * a0 + iyy * a1 + iyz * a2, ixz * a0 + iyz * a1 + izz * a2)
    ib = (ixx * b0 + ixy * b1 + ixz * b2, ixy * b0 + iyy * b1 + iyz * b2, ixz * b0 + iyz * b1 + izz * b2)
    ic = (ixx * c0 + ixy * c1 + ixz * c2, ixy * c0 + iyy * c1 + iyz * c2, ixz * c0 + iyz * c1 + izz * c2)
    rxx = a0 * ia[0] + a1 * ia[1] + a2 * ia[2]
    rxy = a0 * ib[0] + a1 * ib[1] + a2 * ib[2]
    ryy = b0 * ib[0] + b1 * ib[1] + b2 * ib[2]
    rxz = a0 * ic[0] + a1 * ic[1] + a2 * ic[2]
    ryz = b0 * ic[0] + b1 * ic[1] + b2 * ic[2]
    rzz = c0 * ic[0] + c1 * ic[1] + c2 * ic[2]
    px, py, pz = p[0], p[1], p[2]
    pp = px * px + py * py + pz * pz
    hp = 2.0 * (r0 * px + r1 * py + r2 * pz)
    out[po] += mass
    out[po + 1] += r0 + mass * px
    out[po + 2] += r1 + mass * py
    out[po + 3] += r2 + mass * pz
    out[po + 4] += rxx + mass * (pp - px * px) + hp - 2.0 * r0 * px
    out[po + 5] += rxy - mass * px * py - r0 * py - px * r1
    out[po + 6] += ryy + mass * (pp - py * py) + hp - 2.0 * r1 * py
    out[po + 7] += rxz - mass * px * pz - r0 * pz - px * r2
    out[po + 8] += ryz - mass * py * pz - r1 * pz - py * r2
    out[po + 9] += rzz + mass * (pp - pz * pz) + hp - 2.0 * r2 * pz
