r"""Friction as linear-in-parameters columns per joint, adapted like the rigid-body model.

Viscous plus Coulomb friction with a smooth sign, and optionally a Stribeck term of known shape:

.. math::

    \hat F_i(\dot q_i) = Y_{f,i}(\dot q_i)\,\hat a_{f,i},\qquad
    Y_{f,i} = \Bigl[\dot q_i,\ \tanh\frac{\dot q_i}{v_c},\
                    e^{-(\dot q_i / v_s)^2}\tanh\frac{\dot q_i}{v_c}\Bigr],\qquad
    \hat a_{f,i} = [\hat F_{v,i},\ \hat F_{c,i},\ \hat F_{s,i} - \hat F_{c,i}],

the third column only with a Stribeck velocity :math:`v_s`.  With a ``steepness`` (and ``offset``)
the Coulomb column is instead the sigmoid Gaz et al. identified on the Panda
(:mod:`dualadapt.friction.sigmoid`), of known shape and adapted amplitude :math:`A_i`:

.. math::

    Y_{f,i} = \Bigl[\dot q_i,\ \sigma\bigl(\alpha_i(\dot q_i + \varphi_i)\bigr)
              - \sigma(\alpha_i\varphi_i)\Bigr],\qquad \hat a_{f,i} = [\hat F_{v,i},\ \hat A_i],

which reproduces that plant friction exactly (with :math:`F_v = 0`).  As a term of its own it adapts by
the gradient law of the Slotine-Li model term,

.. math::

    \dot{\hat a}_{f,i} = -\Gamma_{f,i}\, Y_{f,i}^T s_i ,

the physics-based rival of the fuzzy compensator (eq. 5): its estimates read as friction
coefficients.  In :class:`~dualadapt.CompositeAdaptation` the same columns join the rigid-body
regressor and the prediction error (``friction = FrictionRegressor(...)``).

Its state is ``friction_hat``, per joint ``Fv_<joint>, Fc_<joint>`` (and ``Fst_<joint>``, the
Stribeck amplitude :math:`F_s - F_c`), or ``Fv_<joint>, A_<joint>`` for the sigmoid.  With the
smooth sign the columns reproduce the Stribeck
family of :mod:`dualadapt.friction` exactly when the plant's sign is replaced by
:math:`\tanh(\dot q / v_c)`; against the plant's discontinuous sign they differ only within a few
:math:`v_c` of zero velocity.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Annotated, Any, ClassVar

import numpy as np
from pydantic import BaseModel, Field

from ..._jit import helper, higher_order, unbound
from ..._schema import PerJoint, strict_config
from ..._validate import as_positive, as_positive_vector, as_vector
from ...layout import StateSpec
from ..term import LoweredTerm, Term, format_gain, register_term

__all__ = ["FrictionRegressor", "friction_columns"]

N_JOINTS = unbound("N_JOINTS")

@helper
def friction_columns(v, vc, vs, k, shape, a, phi, out, o):
    """Write joint velocity ``v``'s ``k`` columns (2: viscous, Coulomb; 3: and Stribeck) into
    ``out[o:o + k]``; with ``shape`` 1 the Coulomb column is the sigmoid of steepness ``a`` and
    offset ``phi`` (module docstring)."""
    out[o] = v
    if shape > 0.5:
        x, y = a * (v + phi), a * phi
        out[o + 1] = 0.5 * (math.tanh(0.5 * x) - math.tanh(0.5 * y))  # (the logistic's difference)
        return
    sgn = math.tanh(v / vc)
    out[o + 1] = sgn
    if k == 3:
        r = v / vs
        out[o + 2] = math.exp(-r * r) * sgn


@higher_order
def _gradient_friction(S, d, z, dz, w, tau, fhat):
    """``tau += Y_f a_f^``, ``fhat += Y_f a_f^`` and ``da_f^/dt = -Gamma_f Y_f^T s`` (projected
    onto ``a_f^ >= lower``)."""
    n = N_JOINTS
    k = int(d.columns)
    vc, vs, gamma, lo = d.smoothing, d.stribeck_velocity, d.gamma, d.lower
    yf, a, da = w.columns, z.friction_hat, dz.friction_hat
    s = S.s
    for i in range(n):
        friction_columns(S.dq[i], vc, vs[i], k, d.shape, d.steepness[i], d.offset[i], yf[i], 0)
        f = 0.0
        for j in range(k):
            f += yf[i, j] * a[i, j]
        tau[i] += f
        fhat[i] += f
        for j in range(k):
            rate = -gamma[i, j] * yf[i, j] * s[i]
            if a[i, j] <= lo[i, j] and rate < 0.0:
                rate = 0.0
            da[i, j] = rate


def column_names(k: int, sigmoid: bool = False) -> tuple[str, ...]:
    return ("Fv", "A") if sigmoid else ("Fv", "Fc", "Fst")[:k]


class FrictionRegressorSpec(BaseModel):
    model_config = strict_config()
    gamma: PerJoint | list[list[float]] = 1.0
    smoothing: Annotated[float, Field(gt=0, allow_inf_nan=False)] = 0.01
    stribeck_velocity: PerJoint | None = None
    steepness: PerJoint | None = None
    offset: PerJoint = 0.0
    initial: dict[str, PerJoint] | None = None
    nonnegative: bool = False
    anti_windup: bool = False


@register_term
@dataclass(frozen=True)
class FrictionRegressor(Term):
    """Adaptive viscous + Coulomb (+ Stribeck) friction compensation by regressor columns.

    Parameters
    ----------
    gamma : float, per joint, or (n, k) per joint and column
        Adaptation gain :math:`\\Gamma_f` of every estimate (diagonal).
    smoothing : float
        :math:`v_c` of the smooth sign :math:`\\tanh(\\dot q / v_c)` (rad/s).
    stribeck_velocity : float or per joint, optional
        :math:`v_s` of a Stribeck column of known shape; ``None``: viscous and Coulomb only.
    steepness, offset : float or per joint, optional
        :math:`\\alpha > 0` (s/rad) and :math:`\\varphi` (rad/s) of a sigmoid Coulomb column
        (module docstring; the Panda's: :data:`dualadapt.friction.sigmoid.PANDA`); ``None``:
        the smooth sign.
    initial : dict, optional
        Initial estimates by column name (``Fv``, ``Fc``, ``Fst``; ``Fv``, ``A`` for the
        sigmoid), a value or one per joint; default 0 (nothing known).
    nonnegative : bool
        Projection onto :math:`\\hat a_f \\ge 0` (friction opposes the motion).
    anti_windup : bool
        Hold the estimates while the actuator clips any joint's torque.
    """

    gamma: Any = 1.0
    smoothing: float = 0.01
    stribeck_velocity: Any = None
    steepness: Any = None
    offset: Any = 0.0
    initial: Any = None
    nonnegative: bool = False
    anti_windup: bool = False
    kind: ClassVar[str] = "friction_regressor"
    schema: ClassVar[type] = FrictionRegressorSpec
    tunable: ClassVar[tuple[str, ...]] = ("gamma",)

    def _check_shape(self) -> None:
        if self.sigmoid and self.stribeck_velocity is not None:
            raise ValueError("friction regressor: a sigmoid Coulomb column (steepness) has no Stribeck column; "
                             "give steepness or stribeck_velocity, not both")

    @property
    def sigmoid(self) -> bool:
        """Whether the Coulomb column is the sigmoid (a ``steepness`` given)."""
        return self.steepness is not None

    @property
    def columns(self) -> int:
        """Columns per joint: 2 (viscous, Coulomb or sigmoid), 3 with a Stribeck column."""
        return 2 if self.stribeck_velocity is None else 3

    def column_data(self, n: int) -> dict:
        """The data blocks :func:`friction_columns` reads: ``columns`` (k), ``smoothing`` (v_c),
        ``stribeck_velocity`` (v_s, n), ``shape`` (1: the sigmoid), ``steepness`` and ``offset``
        (n each)."""
        vc = as_positive("smoothing (v_c of tanh(dq / v_c))", self.smoothing)
        vs = np.ones(n) if self.stribeck_velocity is None else as_positive_vector(
            "stribeck_velocity (v_s of the Stribeck column)", self.stribeck_velocity, n)
        self._check_shape()
        a = np.ones(n) if not self.sigmoid else as_positive_vector(
            "steepness (alpha of the sigmoid column, s/rad)", self.steepness, n)
        phi = as_vector("offset (phi of the sigmoid column, rad/s)", self.offset, n)
        if not np.all(np.isfinite(phi)):
            raise ValueError(f"offset (phi of the sigmoid column) must be finite, got {phi.tolist()}")
        return {"columns": float(self.columns), "smoothing": vc, "stribeck_velocity": vs,
                "shape": float(self.sigmoid), "steepness": a, "offset": phi}

    def gains(self, n: int) -> np.ndarray:
        """The diagonal of :math:`\\Gamma_f`, ``k`` entries per joint."""
        k = self.columns
        g = np.array(self.gamma, dtype=np.float64)
        try:
            if g.ndim <= 1:
                g = np.broadcast_to(as_vector("gamma (friction adaptation gain)", g, n)[:, None], (n, k))
            elif g.shape != (n, k):
                raise ValueError
        except ValueError:
            raise ValueError(f"friction gamma must be one value, one per joint ({n}) or one per joint and "
                             f"column ({n} x {k}: {', '.join(column_names(k, self.sigmoid))}), got "
                             f"{self.gamma!r}") from None
        if not np.all(np.isfinite(g)) or np.any(g <= 0):
            raise ValueError(f"friction gamma must be > 0 on every entry, got {np.asarray(g).tolist()}")
        return np.ascontiguousarray(g, dtype=np.float64).reshape(-1)

    def state_spec(self, n: int, freeze: bool | None = None) -> StateSpec:
        """``friction_hat``: ``k`` estimates per joint, labelled ``Fv_1, Fc_1, ...``; held while the
        actuator saturates if ``freeze`` (default: this term's ``anti_windup``)."""
        self._check_shape()
        k = self.columns
        names = column_names(k, self.sigmoid)
        init = np.zeros((n, k))
        given = dict(self.initial or {})
        unknown = sorted(set(given) - set(names))
        if unknown:
            raise ValueError(f"friction initial: {unknown} are not columns of this regressor; it has {list(names)}")
        for j, name in enumerate(names):
            if name in given:
                init[:, j] = as_vector(f"friction initial {name}", given[name], n)
        lower = np.zeros(n * k) if self.nonnegative else None
        if self.nonnegative and np.any(init < 0):
            raise ValueError("friction initial estimates must be >= 0 with nonnegative = true")
        labels = tuple(f"{c}_{i + 1}" for i in range(n) for c in names)
        return StateSpec("friction_hat", init, labels, lower=lower,
                         freeze_when_saturated=self.anti_windup if freeze is None else freeze)

    def lower(self, model) -> LoweredTerm:
        n = model.n_joints
        spec = self.state_spec(n)
        gamma = self.gains(n)
        k = self.columns
        data = {**self.column_data(n), "gamma": gamma.reshape(n, k), "lower": spec.lower.reshape(n, k)}
        return LoweredTerm(_gradient_friction, data, spec, scratch={"columns": (n, k)},
                           values={"gamma": gamma, "columns": k})

    def describe(self, lowered: LoweredTerm) -> str:
        cols = "viscous + Coulomb tanh(dq/{:g})".format(self.smoothing)
        if self.sigmoid:
            cols = "viscous + sigmoid (Gaz et al.)"
        if self.stribeck_velocity is not None:
            cols += " + Stribeck"
        return f"friction regressor {cols} (Gamma_f = {format_gain(lowered.values['gamma'])})"
