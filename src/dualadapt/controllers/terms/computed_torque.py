r"""Computed torque with the controller's fixed nominal model (the paper's comparison, Figs 7-10).

.. math::

    \tau_{\text{ct}} = \hat D(q)\bigl(\ddot q_d - K_v\dot e - K_p e\bigr) + \hat C(q, \dot q)\dot q + \hat G(q)
                     = Y(q, \dot q, \dot q, v)\,\hat a + y_0,\qquad v = \ddot q_d - K_v\dot e - K_p e,

evaluated by the model's inverse dynamics where it has a kernel for it (a kinematic tree's
Newton-Euler pass), else through its regressor.  No friction compensation unless a
:class:`~dualadapt.FrictionFeedforward` term is added; no state.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from pydantic import BaseModel

from ..._jit import higher_order, unbound
from ..._linalg import matvec_add
from ..._schema import Gain, strict_config
from ..._validate import as_gain_matrix
from ..term import LoweredTerm, Term, format_gain, register_term

__all__ = ["ComputedTorque"]

REGRESSOR = unbound("REGRESSOR")
INVERSE = unbound("INVERSE")
HAS_INVERSE = unbound("HAS_INVERSE")
N_JOINTS = unbound("N_JOINTS")
N_PARAMS = unbound("N_PARAMS")


@higher_order
def _computed_torque(S, d, z, dz, w, tau, fhat):
    """``d.kp``, ``d.kv`` (n x n) and the model's parameters ``d.a`` (p)."""
    n, p = N_JOINTS, N_PARAMS
    kp, kv, a = d.kp, d.kv, d.a
    Y, y0, v = w.Y, w.y0, w.v
    for i in range(n):
        v[i] = S.ddq_d[i]
    matvec_add(kv, S.de, -1.0, v, n, n)
    matvec_add(kp, S.e, -1.0, v, n, n)
    if HAS_INVERSE:
        INVERSE(S.q, S.dq, v, a, S.constants, y0)
        for i in range(n):
            tau[i] += y0[i]
    else:
        REGRESSOR(S.q, S.dq, S.dq, v, S.constants, Y, y0)
        for i in range(n):
            tau[i] += y0[i]
        matvec_add(Y, a, 1.0, tau, n, p)


class ComputedTorqueSpec(BaseModel):
    model_config = strict_config()
    kp: Gain = 25.0
    kv: Gain = 10.0


@register_term
@dataclass(frozen=True)
class ComputedTorque(Term):
    """Computed torque :math:`\\hat D(\\ddot q_d - K_v\\dot e - K_p e) + \\hat C\\dot q + \\hat G`
    with the controller's (fixed) nominal model; ``kp``, ``kv`` symmetric positive definite."""

    kp: Any = 25.0
    kv: Any = 10.0
    kind: ClassVar[str] = "computed_torque"
    schema: ClassVar[type] = ComputedTorqueSpec
    tunable: ClassVar[tuple[str, ...]] = ("kp", "kv")

    def lower(self, model) -> LoweredTerm:
        n, p = model.n_joints, model.n_params
        kp = as_gain_matrix("kp (computed-torque stiffness Kp)", self.kp, n)
        kv = as_gain_matrix("kv (computed-torque damping Kv)", self.kv, n)
        a = np.asarray(model.params, dtype=np.float64)
        return LoweredTerm(_computed_torque, {"kp": kp, "kv": kv, "a": a}, scratch={"Y": (n, p), "y0": (n,), "v": (n,)},
                           values={"kp": kp, "kv": kv, "params": a})

    def describe(self, lowered: LoweredTerm) -> str:
        v = lowered.values
        return f"computed torque with fixed nominal model (Kp = {format_gain(v['kp'])}, Kv = {format_gain(v['kv'])})"
