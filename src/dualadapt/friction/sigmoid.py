r"""Sigmoid joint friction, the model Gaz, Cognetti, Oliva, Robuffo Giordano and De Luca identified
for the Franka Emika Panda (RA-L 2019, eq. 15 and Table II).

.. math::

    F_i(\dot q_i) = \frac{A_i}{1 + e^{-\alpha_i(\dot q_i + \varphi_i)}}
                  - \frac{A_i}{1 + e^{-\alpha_i \varphi_i}} ,

an asymmetric, smooth Coulomb-like curve that saturates within a few :math:`1/\alpha_i` of zero
velocity (about 0.5 rad/s on the Panda) and vanishes at rest.  It is linear in its amplitude
:math:`A_i`: with :math:`\alpha_i, \varphi_i` known, :func:`sigmoid_column` is the regressor
column of :math:`A_i` (what identification and adaptation fit).  Its data are the blocks
``amplitude`` (N m), ``steepness`` (:math:`\alpha`, s/rad) and ``offset`` (:math:`\varphi`,
rad/s), one entry a joint; it has no state.  :data:`PANDA` holds the paper's coefficients.

Scenario files: ``model = "sigmoid"`` with ``amplitude``, ``steepness``, ``offset``, or
``model = "panda_gaz"`` for the published Panda friction (7 joints).

References
----------
Gaz, C., Cognetti, M., Oliva, A., Robuffo Giordano, P. and De Luca, A., "Dynamic identification of
the Franka Emika Panda robot with retrieval of feasible parameters using penalty-based
optimization", IEEE Robotics and Automation Letters 4(4), 2019.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from pydantic import BaseModel, ConfigDict

from .._jit import helper, kernel
from .._validate import as_vector
from .model import FrictionModel, register_friction
from .stribeck import PerJoint, _per_joint

__all__ = ["SigmoidFriction", "sigmoid_friction", "sigmoid_column", "PANDA"]


@helper
def logistic(x):
    """:math:`1 / (1 + e^{-x})`, without overflow for either sign."""
    if x >= 0.0:
        return 1.0 / (1.0 + math.exp(-x))
    e = math.exp(x)
    return e / (1.0 + e)


@kernel
def sigmoid_friction(q, dq, d, z, dz, F):
    """Friction torque of every joint from ``d.amplitude``, ``d.steepness`` and ``d.offset``."""
    for i in range(dq.shape[0]):
        a, phi = d.steepness[i], d.offset[i]
        F[i] = d.amplitude[i] * (logistic(a * (dq[i] + phi)) - logistic(a * phi))


def sigmoid_column(dq, steepness, offset) -> np.ndarray:
    r""":math:`\partial F / \partial A` at velocities ``dq`` (any shape whose last axis is the
    joints): :math:`\sigma(\alpha(\dot q + \varphi)) - \sigma(\alpha\varphi)`, the regressor
    column of the amplitude."""
    dq = np.asarray(dq, dtype=np.float64)
    a = np.asarray(steepness, dtype=np.float64)
    phi = np.asarray(offset, dtype=np.float64)

    def logistic(x):
        return 0.5 * (1.0 + np.tanh(0.5 * x))  # the logistic function, stable for any x

    return logistic(a * (dq + phi)) - logistic(a * phi)


@dataclass(frozen=True)
class SigmoidFriction(FrictionModel):
    """Sigmoid friction per joint (module docstring).

    Parameters
    ----------
    amplitude : array_like, shape (n,)
        :math:`A_i \\ge 0` (N m): the torque the curve saturates at, less its value at rest.
    steepness : array_like, shape (n,)
        :math:`\\alpha_i > 0` (s/rad).
    offset : array_like, shape (n,)
        :math:`\\varphi_i` (rad/s): shifts the curve's centre to :math:`\\dot q = -\\varphi_i`.
    """

    amplitude: np.ndarray
    steepness: np.ndarray
    offset: np.ndarray
    table: np.ndarray = field(init=False, repr=False, compare=False)

    kernel = staticmethod(sigmoid_friction)
    kind = "sigmoid"

    def __post_init__(self):
        amp = as_vector("sigmoid friction amplitude", self.amplitude)
        n = amp.shape[0]
        steep = as_vector("sigmoid friction steepness", self.steepness, n)
        off = as_vector("sigmoid friction offset", self.offset, n)
        if np.any(amp < 0):
            raise ValueError(f"sigmoid friction amplitude must be >= 0 on every joint, got {amp.tolist()}")
        if np.any(steep <= 0):
            raise ValueError(f"sigmoid friction steepness must be > 0 on every joint, got {steep.tolist()}")
        for name, arr in (("amplitude", amp), ("steepness", steep), ("offset", off)):
            object.__setattr__(self, name, arr)
        object.__setattr__(self, "table", np.ascontiguousarray(np.column_stack([amp, steep, off])))

    @classmethod
    def panda(cls) -> "SigmoidFriction":
        """The Panda's friction as Gaz et al. identified it (:data:`PANDA`)."""
        return cls(**PANDA)

    @property
    def n_joints(self) -> int:
        return int(self.amplitude.shape[0])

    @property
    def data(self) -> dict:
        return {"amplitude": self.amplitude, "steepness": self.steepness, "offset": self.offset}

    def column(self, dq) -> np.ndarray:
        """The amplitude's regressor column at ``dq`` (:func:`sigmoid_column`)."""
        return sigmoid_column(dq, self.steepness, self.offset)

    def with_amplitude(self, amplitude) -> "SigmoidFriction":
        """The same curves with other amplitudes."""
        return SigmoidFriction(amplitude, self.steepness, self.offset)

    def describe(self) -> str:
        rows = [f"A={a:g} alpha={b:g} phi={c:g}" for a, b, c in self.table]
        return "sigmoid " + (f"{rows[0]} on every joint" if len(set(rows)) == 1 else
                             "; ".join(f"joint {i + 1}: {r}" for i, r in enumerate(rows)))

    def __eq__(self, other):
        return isinstance(other, SigmoidFriction) and np.array_equal(self.table, other.table)

    def __hash__(self):
        return hash(self.table.tobytes())


#: The Panda's friction coefficients per joint, Gaz et al. 2019, Table II (amplitude ``phi_1``,
#: steepness ``phi_2``, offset ``phi_3`` there).
PANDA = {
    "amplitude": np.array([0.54615, 0.87224, 0.64068, 1.2794, 0.83904, 0.30301, 0.56489]),
    "steepness": np.array([5.1181, 9.0657, 10.136, 5.5903, 8.3469, 17.133, 10.336]),
    "offset": np.array([0.039533, 0.025882, -0.04607, 0.036194, 0.026226, -0.021047, 0.0035526]),
}


class SigmoidSpec(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, frozen=True)
    amplitude: PerJoint
    steepness: PerJoint
    offset: PerJoint = 0.0


class PandaGazSpec(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, frozen=True)


def _panda(spec, n):
    if n != 7:
        raise ValueError(f"friction model 'panda_gaz' is the Panda's (7 joints); this robot has {n}: "
                         f"give model = 'sigmoid' with amplitude, steepness and offset per joint")
    return SigmoidFriction.panda()


register_friction(kind="sigmoid", schema=SigmoidSpec,
                  build=lambda s, n: SigmoidFriction(*(_per_joint(k, s[k], n) for k in
                                                       ("amplitude", "steepness", "offset"))))
register_friction(kind="panda_gaz", schema=PandaGazSpec, build=_panda)
