r"""Feed forward a known friction model: :math:`\tau_{\text{ff}} = \hat F(q, \dot q, \hat z)`.

Any :class:`~dualadapt.friction.FrictionModel` works (an exact-model check when it is the
plant's own).  A model with an internal state (a bristle deflection, say) is simulated by the
controller from the measured motion: its state becomes the term's, named ``<name>_hat`` (the
observer-based compensation of Canudas de Wit et al. 1995 for LuGre friction).

References
----------
Canudas de Wit, C., Olsson, H., Astrom, K. J. and Lischinsky, P., "A new model for control of
systems with friction", IEEE TAC 40(3), 1995.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, ClassVar, Union

from pydantic import BaseModel, ValidationError

from ..._jit import bound_template, unbound
from ..._schema import strict_config
from ...friction import FrictionModel, friction_builder
from ...views import view_class
from ..term import LoweredTerm, Term, register_term

__all__ = ["FrictionFeedforward"]

N_JOINTS = unbound("N_JOINTS")
#: bound per term: the friction model's kernel and the views of its state, by the model's names
FRICTION = unbound("FRICTION")
FRICTION_STATE = unbound("FRICTION_STATE")


def _feedforward(S, d, z, dz, w, tau, fhat):
    """``F = FRICTION(q, dq, d, -, -)`` of a static model into the scratch; added to the torque
    and the estimate (the term's data are the model's, block by block)."""
    n = N_JOINTS
    F = w.F
    FRICTION(S.q, S.dq, d, FRICTION_STATE(), FRICTION_STATE(), F)
    for i in range(n):
        fhat[i] += F[i]
        tau[i] += F[i]


def _feedforward_state(S, d, z, dz, w, tau, fhat):
    """The same for a model with a state: the term's state ``<name>_hat`` is handed to the
    model's kernel as its own ``<name>``."""
    n = N_JOINTS
    F = w.F
    FRICTION(S.q, S.dq, d, FRICTION_STATE(z[0]), FRICTION_STATE(dz[0]), F)
    for i in range(n):
        fhat[i] += F[i]
        tau[i] += F[i]


class FrictionFeedforwardSpec(BaseModel):
    model_config = strict_config()
    #: "plant" (the plant's own model: an exact-model check) or a friction table as in [friction]
    friction: Union[str, dict[str, Any]] = "plant"


@register_term
@dataclass(frozen=True)
class FrictionFeedforward(Term):
    """Feed forward a known friction model :math:`F(q, \\dot q)` (with its state, if it has one)."""

    friction: FrictionModel
    kind: ClassVar[str] = "friction_feedforward"
    schema: ClassVar[type] = FrictionFeedforwardSpec

    def lower(self, model) -> LoweredTerm:
        fr = self.friction
        if not isinstance(fr, FrictionModel):
            raise TypeError(f"FrictionFeedforward.friction must be a FrictionModel, got {type(fr).__name__}")
        if fr.n_joints != model.n_joints:
            raise ValueError(f"FrictionFeedforward friction has {fr.n_joints} joints, expected {model.n_joints}")
        st = fr.state
        names = () if st is None else (st.name,)
        kernel = bound_template(_feedforward if st is None else _feedforward_state, FRICTION=type(fr).kernel,
                                FRICTION_STATE=view_class(names))
        if st is not None:
            st = dataclasses.replace(st, name=f"{st.name}_hat")
        return LoweredTerm(kernel, fr.data, st, scratch={"F": (model.n_joints,)}, values={"friction": fr})

    def describe(self, lowered: LoweredTerm) -> str:
        return f"known friction feedforward ({self.friction.describe()})"

    @classmethod
    def from_spec(cls, spec: dict, context) -> "FrictionFeedforward":
        fr = spec["friction"]
        n = context.model.n_joints
        if isinstance(fr, str):
            if fr != "plant":
                raise ValueError(f"friction: {fr!r}: give \"plant\" (the plant's own model) or a friction table")
            if context.plant_friction is None:
                raise ValueError("friction = \"plant\": the plant has no friction model")
            return cls(context.plant_friction)
        fr = dict(fr)
        kind = fr.pop("model", "viscous_coulomb")
        try:
            schema, build = friction_builder(kind)
        except KeyError as exc:
            raise ValueError(f"friction.model: {exc.args[0]}") from None
        try:
            coeffs = schema.model_validate(fr).model_dump()
        except ValidationError as exc:
            raise ValueError("; ".join(f"friction.{'.'.join(str(p) for p in e['loc'])}: {e['msg']}"
                                       for e in exc.errors())) from None
        return cls(build(coeffs, n))
