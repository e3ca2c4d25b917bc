r"""The stacked regressor of a log: every sample's rigid-body regressor and friction columns.

The joint torque is linear in the inertial parameters :math:`\pi` (10 a body) and in the friction
coefficients :math:`\phi`:

.. math::

    \tau_k = Y(q_k, \dot q_k, \ddot q_k)\,\pi + y_0(\ddot q_k) + Y_f(\dot q_k)\,\phi ,

with :math:`Y` the robot model's regressor (:meth:`~dualadapt.RobotModel.regressor` with
:math:`\dot q_r = \dot q`, :math:`\ddot q_r = \ddot q`) and :math:`y_0` its known part (the
rotor inertias).  Stacking the samples gives :math:`\bar\tau = \bar W x` with
:math:`x = [\pi; \phi]`, rows sample by sample, joint by joint (Atkeson, An and Hollerbach,
IJRR 1986).  The friction columns per joint :math:`i` (:class:`FrictionColumns`):

- ``viscous_coulomb``: :math:`[\dot q_i,\ \operatorname{sign}\dot q_i,\ 1]` (viscous :math:`F_v`,
  Coulomb :math:`F_c`, a constant torque offset);
- ``sigmoid``: :math:`\sigma(\alpha_i(\dot q_i + \varphi_i)) - \sigma(\alpha_i\varphi_i)`, the
  amplitude :math:`A_i` of :mod:`dualadapt.friction.sigmoid` with its steepness and offset held.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._jit import higher_order, instantiate, jit_enabled, unbound
from ..controllers.law import size_bindings
from ..friction.sigmoid import sigmoid_column

__all__ = ["FrictionColumns", "stacked", "regressor_batch", "FRICTION_MODELS"]

REGRESSOR = unbound("REGRESSOR")

#: the friction models identification fits
FRICTION_MODELS = ("viscous_coulomb", "sigmoid")


@dataclass(frozen=True, eq=False)
class FrictionColumns:
    """The friction columns of a joint set (module docstring).  ``steepness`` and ``offset``
    (one per joint) only for ``sigmoid``."""

    model: str
    n: int
    steepness: np.ndarray | None = None
    offset: np.ndarray | None = None

    def __post_init__(self):
        if self.model not in FRICTION_MODELS:
            raise ValueError(f"friction model must be one of {', '.join(FRICTION_MODELS)}, got {self.model!r}")
        if self.model == "sigmoid" and (self.steepness is None or self.offset is None):
            raise ValueError("the sigmoid friction columns need the curves' steepness and offset per joint")

    @property
    def per_joint(self) -> tuple[str, ...]:
        """The coefficients of one joint, in column order."""
        return ("viscous", "coulomb", "offset") if self.model == "viscous_coulomb" else ("amplitude",)

    @property
    def size(self) -> int:
        return self.n * len(self.per_joint)

    @property
    def lower(self) -> np.ndarray:
        """Physical lower bounds of the coefficients (joint by joint): friction dissipates."""
        lo = {"viscous": 0.0, "coulomb": 0.0, "offset": -np.inf, "amplitude": 0.0}
        return np.tile([lo[c] for c in self.per_joint], self.n)

    def columns(self, dq) -> np.ndarray:
        """``(N, n, k)``: joint ``i``'s ``k`` columns at every sample of ``dq`` (N, n)."""
        dq = np.asarray(dq, dtype=np.float64)
        if self.model == "viscous_coulomb":
            return np.stack([dq, np.sign(dq), np.ones_like(dq)], axis=-1)
        return sigmoid_column(dq, self.steepness, self.offset)[..., None]

    def coefficients(self, phi) -> dict:
        """``{"model": ..., <coefficient>: [one per joint], ...}`` of the stacked vector ``phi``."""
        k = len(self.per_joint)
        phi = np.asarray(phi, dtype=np.float64).reshape(self.n, k)
        out: dict = {"model": self.model}
        for j, name in enumerate(self.per_joint):
            out[name] = phi[:, j].tolist()
        if self.model == "sigmoid":
            out["steepness"] = self.steepness.tolist()
            out["offset"] = self.offset.tolist()
        return out

    def vector(self, friction) -> np.ndarray | None:
        """The stacked coefficients of a plant friction model of this family (``None`` if it is not)."""
        from ..friction import Friction, SigmoidFriction

        if self.model == "viscous_coulomb" and isinstance(friction, Friction) \
                and np.array_equal(friction.static, friction.coulomb):
            return np.column_stack([friction.viscous, friction.coulomb, np.zeros(self.n)]).reshape(-1)
        if self.model == "sigmoid" and isinstance(friction, SigmoidFriction) \
                and np.allclose(friction.steepness, self.steepness) and np.allclose(friction.offset, self.offset):
            return friction.amplitude.copy()
        return None


@higher_order
def _batch(Q, DQ, DQR, DDQR, c, Y, y0, out, out0):
    """``out[j], out0[j]`` = the regressor and its known part at sample ``j``."""
    n, p = Y.shape
    for j in range(Q.shape[0]):
        REGRESSOR(Q[j], DQ[j], DQR[j], DDQR[j], c, Y, y0)
        for i in range(n):
            out0[j, i] = y0[i]
            for m in range(p):
                out[j, i, m] = Y[i, m]


def regressor_batch(model, q, dq, dq_r, ddq_r) -> tuple[np.ndarray, np.ndarray]:
    """``(Y, y0)`` of ``model.regressor`` at every sample of ``q, dq, dq_r, ddq_r`` (each
    ``(N, n)``): ``(N, n, p)`` and ``(N, n)``, in one compiled loop."""
    arrays = [np.ascontiguousarray(a, dtype=np.float64) for a in (q, dq, dq_r, ddq_r)]
    N, n = arrays[0].shape
    p = model.n_params
    Y, y0 = np.empty((N, n, p)), np.empty((N, n))
    fn = instantiate(_batch, (("REGRESSOR", model.kernels.regressor),) + size_bindings(model),
                     model.compiled and jit_enabled())
    fn(*arrays, np.require(model.constants, np.float64, "C"), np.empty((n, p)), np.empty(n), Y, y0)
    model.raise_kernel_error()
    return Y, y0


def stacked(model, q, dq, ddq, friction: FrictionColumns) -> tuple[np.ndarray, np.ndarray]:
    """``(W, y0)``: the stacked regressor ``(N n, p + size)`` and known part ``(N n,)`` of the
    samples ``q, dq, ddq`` (each ``(N, n)``)."""
    N, n = q.shape
    p = model.n_params
    W = np.zeros((N, n, p + friction.size))
    W[:, :, :p], y0 = regressor_batch(model, q, dq, dq, ddq)
    cols = friction.columns(dq)
    kf = len(friction.per_joint)
    for i in range(n):
        W[:, i, p + i * kf:p + (i + 1) * kf] = cols[:, i, :]
    return W.reshape(N * n, -1), y0.reshape(-1)
