r"""The paper's planar two-link arm (section VI).

.. math::

    D(q) = \begin{bmatrix} \alpha + 2\varepsilon\cos q_2 + 2\eta\sin q_2 & \beta + \varepsilon\cos q_2 + \eta\sin q_2 \\
                           \beta + \varepsilon\cos q_2 + \eta\sin q_2 & \beta \end{bmatrix}

    C(q, \dot q) = \begin{bmatrix} -h\dot q_2 & -h(\dot q_1 + \dot q_2) \\ h\dot q_1 & 0 \end{bmatrix},
    \qquad h = \varepsilon\sin q_2 - \eta\cos q_2

    G(q) = \begin{bmatrix} \varepsilon e_2\cos(q_1+q_2) + \eta e_2\sin(q_1+q_2) + (\alpha-\beta+e_1)e_2\cos q_1 \\
                           \varepsilon e_2\cos(q_1+q_2) + \eta e_2\sin(q_1+q_2) \end{bmatrix}

with unknown parameters :math:`a = [\alpha, \beta, \varepsilon, \eta]` and known constants
:math:`e_1, e_2`.  ``C`` is the Christoffel form (so :math:`\dot D - 2C` is skew); the matrix
printed in the paper, :math:`C_{11} = -2h\dot q_2,\ C_{12} = -h\dot q_2,\ C_{21} = h\dot q_1`,
gives the same :math:`C\dot q` but is not skew-symmetric and changes :math:`C\dot q_r`; it is
available as ``coriolis_form="printed"`` to reproduce the paper only (NOTES.md, slip 1).  The
gravity term :math:`e_1 e_2\cos q_1` multiplies no unknown and goes into :math:`y_0`
(NOTES.md, slip 2).

References
----------
Slotine, J.-J. E. and Li, W., "On the adaptive control of robot manipulators", IJRR 6(3), 1987.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np

from .._jit import helper, kernel
from .base import ModelKernels, RobotModel

__all__ = ["TwoLinkArm", "PAPER_PHYSICAL"]

#: The physical values printed in section VI (``lce`` is printed as "I_ce").
PAPER_PHYSICAL = dict(m1=1.0, l1=1.0, lc1=0.5, I1=1.0 / 12.0, me=3.0, lce=1.0, Ie=0.4, delta_e=0.0, g=9.81)


@helper
def _trig(q1, q2):
    """``cos q1, sin q1, cos q2, sin q2, cos(q1+q2), sin(q1+q2)`` from two sin/cos pairs."""
    c1, s1 = math.cos(q1), math.sin(q1)
    c2, s2 = math.cos(q2), math.sin(q2)
    return c1, s1, c2, s2, c1 * c2 - s1 * s2, s1 * c2 + c1 * s2


@helper
def _dynamics(q1, q2, dq1, dq2, a, c):
    """Every entry of ``D, C, G`` (the module's equations; the one place they are written).

    Returns ``(D11, D12, D22, C11, C12, C21, G1, G2)`` (``C22 = 0``).  The kernels below take
    what they need; the compiler drops the rest and shares the sines between them."""
    alpha, beta, eps, eta = a[0], a[1], a[2], a[3]
    e1, e2 = c[0], c[1]
    c1, _, c2, s2, c12, s12 = _trig(q1, q2)
    u = eps * c2 + eta * s2
    h = eps * s2 - eta * c2
    if c[2] != 0.0:  # the paper's printed matrix
        C11 = -2.0 * h * dq2
        C12 = -h * dq2
    else:  # Christoffel form
        C11 = -h * dq2
        C12 = -h * (dq1 + dq2)
    g12 = eps * e2 * c12 + eta * e2 * s12
    return (alpha + 2.0 * u, beta + u, beta, C11, C12, h * dq1,
            g12 + (alpha - beta + e1) * e2 * c1, g12)


@kernel
def _mass(q, a, c, D):
    D11, D12, D22, _, _, _, _, _ = _dynamics(q[0], q[1], 0.0, 0.0, a, c)
    D[0, 0] = D11
    D[0, 1] = D12
    D[1, 0] = D12
    D[1, 1] = D22


@kernel
def _coriolis(q, dq, a, c, C):
    _, _, _, C11, C12, C21, _, _ = _dynamics(q[0], q[1], dq[0], dq[1], a, c)
    C[0, 0] = C11
    C[0, 1] = C12
    C[1, 0] = C21
    C[1, 1] = 0.0


@kernel
def _gravity(q, a, c, G):
    _, _, _, _, _, _, G1, G2 = _dynamics(q[0], q[1], 0.0, 0.0, a, c)
    G[0] = G1
    G[1] = G2


@kernel
def _forward(q, dq, f, a, c, ddq):
    """``ddq = D^-1 (f - C dq - G)`` in closed form (one set of sines, one division); False
    if ``D`` is not positive definite."""
    dq1, dq2 = dq[0], dq[1]
    D11, D12, D22, C11, C12, C21, G1, G2 = _dynamics(q[0], q[1], dq1, dq2, a, c)
    b1 = f[0] - C11 * dq1 - C12 * dq2 - G1
    b2 = f[1] - C21 * dq1 - G2
    det = D11 * D22 - D12 * D12
    if not (D11 > 0.0 and det > 0.0):  # also catches NaN
        return False
    inv = 1.0 / det
    ddq[0] = (D22 * b1 - D12 * b2) * inv
    ddq[1] = (D11 * b2 - D12 * b1) * inv
    return True


@kernel
def _regressor(q, dq, dq_r, ddq_r, c, Y, y0):
    e1, e2 = c[0], c[1]
    c1, _, c2, s2, c12, s12 = _trig(q[0], q[1])
    dq1, dq2 = dq[0], dq[1]
    v1, v2 = dq_r[0], dq_r[1]
    w1, w2 = ddq_r[0], ddq_r[1]
    # C(q, dq) dq_r = h * [k1, dq1 v1] with h = eps s2 - eta c2
    if c[2] != 0.0:
        k1 = -2.0 * dq2 * v1 - dq2 * v2
    else:
        k1 = -dq2 * v1 - (dq1 + dq2) * v2
    k2 = dq1 * v1
    # row 1
    Y[0, 0] = w1 + e2 * c1
    Y[0, 1] = w2 - e2 * c1
    Y[0, 2] = c2 * (2.0 * w1 + w2) + s2 * k1 + e2 * c12
    Y[0, 3] = s2 * (2.0 * w1 + w2) - c2 * k1 + e2 * s12
    # row 2
    Y[1, 0] = 0.0
    Y[1, 1] = w1 + w2
    Y[1, 2] = c2 * w1 + s2 * k2 + e2 * c12
    Y[1, 3] = s2 * w1 - c2 * k2 + e2 * s12
    y0[0] = e1 * e2 * c1
    y0[1] = 0.0


_KERNELS = ModelKernels(mass=_mass, coriolis=_coriolis, gravity=_gravity, regressor=_regressor, forward=_forward)


@dataclass(frozen=True)
class TwoLinkArm(RobotModel):
    """The paper's two-link arm, parametrised by ``a = [alpha, beta, eps, eta]``.

    Parameters
    ----------
    alpha, beta, eps, eta : float
        The unknown parameters (see :meth:`from_physical` for their physical meaning).
    e1, e2 : float
        Known constants of the gravity term (``e2`` is the gravitational acceleration).
    coriolis_form : {"christoffel", "printed"}
        ``"christoffel"`` (default) is the skew-symmetric form the stability proof needs;
        ``"printed"`` is the paper's matrix, for reproduction only.

    Raises
    ------
    ValueError
        If the values are not finite or ``D(q)`` would not be positive definite for every ``q``
        (which needs ``beta > 0`` and ``beta (alpha - beta) > eps^2 + eta^2``).
    """

    alpha: float
    beta: float
    eps: float
    eta: float = 0.0
    e1: float = -7.0 / 12.0
    e2: float = 9.81
    coriolis_form: Literal["christoffel", "printed"] = "christoffel"
    _a: np.ndarray = field(init=False, repr=False, compare=False)
    _c: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        vals = dict(alpha=self.alpha, beta=self.beta, eps=self.eps, eta=self.eta, e1=self.e1, e2=self.e2)
        for k, v in vals.items():
            if not isinstance(v, (int, float, np.floating, np.integer)) or not math.isfinite(v):
                raise ValueError(f"TwoLinkArm.{k} must be a finite number, got {v!r}")
        if self.coriolis_form not in ("christoffel", "printed"):
            raise ValueError(
                f"TwoLinkArm.coriolis_form must be 'christoffel' or 'printed', got {self.coriolis_form!r}"
            )
        if not self.beta > 0:
            raise ValueError(f"TwoLinkArm.beta must be > 0 (it is D22), got {self.beta!r}")
        margin = self.beta * (self.alpha - self.beta) - (self.eps * self.eps + self.eta * self.eta)
        if not margin > 0:
            raise ValueError(
                "TwoLinkArm parameters give an inertia matrix that is not positive definite for every q: "
                f"need beta*(alpha-beta) > eps^2 + eta^2, got {self.beta * (self.alpha - self.beta):.6g} "
                f"<= {self.eps * self.eps + self.eta * self.eta:.6g} "
                f"(alpha={self.alpha}, beta={self.beta}, eps={self.eps}, eta={self.eta})"
            )
        object.__setattr__(self, "_a", np.array([self.alpha, self.beta, self.eps, self.eta], dtype=np.float64))
        object.__setattr__(
            self, "_c", np.array([self.e1, self.e2, 1.0 if self.coriolis_form == "printed" else 0.0])
        )

    # -- constructors -------------------------------------------------------------------------
    @classmethod
    def from_physical(cls, *, m1, l1, lc1, I1, me, lce, Ie, delta_e=0.0, g=9.81, coriolis_form="christoffel"):
        r"""Build from the physical values of section VI.

        .. math::

            \alpha = I_1 + m_1 l_{c1}^2 + I_e + m_e l_{ce}^2 + m_e l_1^2,\quad
            \beta = I_e + m_e l_{ce}^2,\quad
            \varepsilon = m_e l_1 l_{ce}\cos\delta_e,\quad
            \eta = m_e l_1 l_{ce}\sin\delta_e,

            e_1 = m_1 l_1 l_{c1} - I_1 - m_1 l_1^2,\qquad e_2 = g.

        Raises ValueError naming a value that no rigid body has: a mass or a length ``l1`` that
        is not > 0, an inertia or a centre-of-mass distance that is negative, a non-finite value.
        """
        vals = dict(m1=m1, l1=l1, lc1=lc1, I1=I1, me=me, lce=lce, Ie=Ie, delta_e=delta_e, g=g)
        for k, v in vals.items():
            if not isinstance(v, (int, float, np.floating, np.integer)) or not math.isfinite(v):
                raise ValueError(f"TwoLinkArm.from_physical: {k} must be a finite number, got {v!r}")
        for k in ("m1", "me", "l1"):
            if not vals[k] > 0:
                raise ValueError(f"TwoLinkArm.from_physical: {k} must be > 0 (a mass or a link length), "
                                 f"got {vals[k]!r}")
        for k in ("I1", "Ie", "lc1", "lce"):
            if vals[k] < 0:
                raise ValueError(f"TwoLinkArm.from_physical: {k} must be >= 0 (an inertia or a distance), "
                                 f"got {vals[k]!r}")
        return cls(
            alpha=I1 + m1 * lc1 * lc1 + Ie + me * lce * lce + me * l1 * l1,
            beta=Ie + me * lce * lce,
            eps=me * l1 * lce * math.cos(delta_e),
            eta=me * l1 * lce * math.sin(delta_e),
            e1=m1 * l1 * lc1 - I1 - m1 * l1 * l1,
            e2=g,
            coriolis_form=coriolis_form,
        )

    @classmethod
    def paper(cls, coriolis_form: Literal["christoffel", "printed"] = "christoffel") -> "TwoLinkArm":
        """The arm of section VI: ``a = [6.7333, 3.4, 3.0, 0.0]``, ``e1 = -7/12``, ``e2 = 9.81``."""
        return cls.from_physical(**PAPER_PHYSICAL, coriolis_form=coriolis_form)

    # -- the interface ------------------------------------------------------------------------
    @property
    def n_joints(self) -> int:
        return 2

    @property
    def params(self) -> np.ndarray:
        return self._a.copy()

    @property
    def param_names(self) -> tuple[str, ...]:
        return ("alpha", "beta", "eps", "eta")

    @property
    def param_defaults(self) -> dict[str, float]:
        """``eta`` (the end body's centre of mass off the link's axis) is 0 unless given."""
        return {"eta": 0.0}

    @property
    def constants(self) -> np.ndarray:
        return self._c.copy()

    @property
    def kernels(self) -> ModelKernels:
        return _KERNELS

    def with_params(self, a) -> "TwoLinkArm":
        a = np.asarray(a, dtype=np.float64)
        if a.shape != (4,):
            raise ValueError(f"TwoLinkArm parameters must have shape (4,) [alpha, beta, eps, eta], got {a.shape}")
        return replace(self, alpha=float(a[0]), beta=float(a[1]), eps=float(a[2]), eta=float(a[3]))

    def potential_energy(self, q) -> float:
        r""":math:`P = \varepsilon e_2\sin(q_1+q_2) - \eta e_2\cos(q_1+q_2) + (\alpha-\beta+e_1)e_2\sin q_1`."""
        q = self._q("q", q)
        return float(
            self.eps * self.e2 * math.sin(q[0] + q[1])
            - self.eta * self.e2 * math.cos(q[0] + q[1])
            + (self.alpha - self.beta + self.e1) * self.e2 * math.sin(q[0])
        )
