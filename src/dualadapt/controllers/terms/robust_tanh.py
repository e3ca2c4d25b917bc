r"""The robust term of the paper's final law (section V): :math:`\tau_{\text{rob},i} =
-W_i\tanh(s_i/\phi_i)`, ``W`` and ``phi`` per joint (> 0; :math:`\phi = 1` is the paper's).  No
state.  :math:`\tanh` is the package's own one-exponential form (:func:`dualadapt._linalg.tanh`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

from pydantic import BaseModel

from ..._jit import higher_order, unbound
from ..._linalg import tanh
from ..._schema import PerJoint, strict_config
from ..._validate import as_positive_vector
from ..term import LoweredTerm, Term, format_gain, register_term

__all__ = ["RobustTanh"]

N_JOINTS = unbound("N_JOINTS")


@higher_order
def _robust_tanh(S, d, z, dz, w, tau, fhat):
    """``d.w = W`` and ``d.phi`` (n each)."""
    s, gain, phi = S.s, d.w, d.phi
    for i in range(N_JOINTS):
        tau[i] -= gain[i] * tanh(s[i] / phi[i])


class RobustTanhSpec(BaseModel):
    model_config = strict_config()
    w: PerJoint = 0.5
    phi: PerJoint = 0.05


@register_term
@dataclass(frozen=True)
class RobustTanh(Term):
    """Robust term :math:`-W\\tanh(s/\\phi)`, ``W`` and ``phi`` per joint (> 0)."""

    w: Any = 0.5
    phi: Any = 0.05
    kind: ClassVar[str] = "robust_tanh"
    schema: ClassVar[type] = RobustTanhSpec
    tunable: ClassVar[tuple[str, ...]] = ("w", "phi")

    def lower(self, model) -> LoweredTerm:
        n = model.n_joints
        w = as_positive_vector("w (robust gain W)", self.w, n)
        phi = as_positive_vector("phi (boundary layer width)", self.phi, n)
        return LoweredTerm(_robust_tanh, {"w": w, "phi": phi}, values={"w": w, "phi": phi})

    def describe(self, lowered: LoweredTerm) -> str:
        v = lowered.values
        return f"robust -W tanh(s/phi) (W = {format_gain(v['w'])}, phi = {format_gain(v['phi'])})"
