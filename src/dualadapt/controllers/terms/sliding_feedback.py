r"""Feedback on the sliding variable (paper, eq. 4): :math:`\tau_{\text{fb}} = -K_D s`, with
:math:`K_D` symmetric positive definite.  No state."""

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

__all__ = ["SlidingFeedback"]

N_JOINTS = unbound("N_JOINTS")


@higher_order
def _sliding_feedback(S, d, z, dz, w, tau, fhat):
    """``d.kd = K_D`` (n x n)."""
    n = N_JOINTS
    matvec_add(d.kd, S.s, -1.0, tau, n, n)


@higher_order
def _diagonal_feedback(S, d, z, dz, w, tau, fhat):
    """``d.kd = diag(K_D)`` (n): the usual case, n products rather than n^2."""
    s, kd = S.s, d.kd
    for i in range(N_JOINTS):
        tau[i] -= kd[i] * s[i]


class SlidingFeedbackSpec(BaseModel):
    model_config = strict_config()
    kd: Gain = 50.0


@register_term
@dataclass(frozen=True)
class SlidingFeedback(Term):
    """:math:`-K_D s` with :math:`K_D` symmetric positive definite (eq. 4)."""

    kd: Any = 50.0
    kind: ClassVar[str] = "sliding_feedback"
    schema: ClassVar[type] = SlidingFeedbackSpec
    tunable: ClassVar[tuple[str, ...]] = ("kd",)

    def lower(self, model) -> LoweredTerm:
        kd = as_gain_matrix("kd (feedback gain K_D)", self.kd, model.n_joints)
        if np.array_equal(kd, np.diag(np.diag(kd))):
            return LoweredTerm(_diagonal_feedback, {"kd": np.diag(kd)}, values={"kd": kd})
        return LoweredTerm(_sliding_feedback, {"kd": kd}, values={"kd": kd})

    def describe(self, lowered: LoweredTerm) -> str:
        return f"feedback -K_D s (K_D = {format_gain(lowered.values['kd'])})"
