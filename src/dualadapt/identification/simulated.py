r"""Logs the package simulates: a robot moved along a reference, its torques from the inverse
dynamics, measured as a robot measures them.

The torque is the one that moves the arm exactly along the reference,
:math:`\tau = D(q)\ddot q + C(q,\dot q)\dot q + G(q) + F(\dot q)` (the model's
:meth:`~dualadapt.RobotModel.inverse_dynamics` plus the friction model), at stamps that may be
jittered; the positions are then read through an encoder of ``encoder_bits`` a turn (rounded to
:math:`2\pi / 2^{bits}`) with optional white noise, and the torques with white noise of
``torque_noise`` N m.  The velocity is in the log only with ``velocity=True``, and then exact.
What identification must recover is then known exactly: the model's parameters and the
friction's coefficients.
"""

from __future__ import annotations

import math

import numpy as np

from .log import RobotLog

__all__ = ["simulated_log"]


def simulated_log(model, friction, reference, *, t_final: float = 20.0, rate: float = 1000.0,
                  encoder_bits: int | None = 19, position_noise: float = 0.0, torque_noise: float = 0.0,
                  jitter: float = 0.0, velocity: bool = False, seed: int = 0, joints=None) -> RobotLog:
    """The log of the module docstring; ``jitter``: each stamp moved by up to that fraction of the
    period (uniform), ``seed`` for the noises and the jitter."""
    if not (math.isfinite(t_final) and t_final > 0 and math.isfinite(rate) and rate > 0):
        raise ValueError(f"t_final and rate must be finite and > 0, got {t_final}, {rate}")
    if not 0 <= jitter < 0.5:
        raise ValueError(f"jitter must be in [0, 0.5), got {jitter}")
    rng = np.random.default_rng(seed)
    T = 1.0 / rate
    t = T * np.arange(int(round(t_final * rate)) + 1)
    if jitter:
        t = t + rng.uniform(-jitter, jitter, t.shape) * T
    q, dq, ddq = reference.sample(t)
    n = q.shape[1]
    tau = np.array([model.inverse_dynamics(q[k], dq[k], ddq[k]) for k in range(t.shape[0])])
    if friction is not None:
        tau += np.array([friction(dq[k]) for k in range(t.shape[0])])
    qm = q + position_noise * rng.standard_normal(q.shape)
    if encoder_bits is not None:
        step = 2 * math.pi / 2.0 ** int(encoder_bits)
        qm = np.round(qm / step) * step
    taum = tau + torque_noise * rng.standard_normal(tau.shape)
    names = tuple(joints) if joints is not None else tuple(getattr(model, "joint_names", ()) or
                                                           (str(i + 1) for i in range(n)))
    return RobotLog(t, qm, taum, dq.copy() if velocity else None, names, "simulated")
