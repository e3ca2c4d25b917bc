"""Parts of a plant beyond its rigid-body model: actuators (torque and torque-rate limits) and
events (a payload or friction change at a given time).  A :class:`~dualadapt.simulate.Plant`
holds them."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ._validate import as_vector
from .friction import FrictionModel

__all__ = ["Actuator", "PlantEvent"]


@dataclass(frozen=True)
class Actuator:
    r"""Per-joint torque limits and, for a digital controller, torque-rate limits.

    The plant receives ``clip(tau, -limit, limit)``; with a rate limit, a sampled-data loop also
    keeps each joint's torque within ``rate_limit * T`` of the torque sent at the previous sample
    (``T`` the control period; zero torque before the first):

    .. math::

        |\tau_{i,k}| \le \bar\tau_i,\qquad |\tau_{i,k} - \tau_{i,k-1}| \le \dot{\bar\tau}_i T,

    as a torque-controlled arm's interface does (libfranka limits the commanded torque's rate to
    1000 N m/s per joint, ``franka::kMaxTorqueRate``).  The controller sees the torque it may
    apply: its anti-windup holds while either limit clips, and the terms that follow the applied
    torque (composite adaptation's filter) filter the limited one.

    ``limit`` and ``rate_limit``: a scalar (every joint) or one value per joint, > 0; ``inf``
    leaves a joint free.
    """

    limit: object = math.inf
    rate_limit: object = math.inf

    def limits(self, n: int) -> np.ndarray:
        """The torque limits, ``(n,)``."""
        return _per_joint("Actuator.limit", self.limit, n)

    def rate_limits(self, n: int) -> np.ndarray:
        """The torque-rate limits in N m/s, ``(n,)``."""
        return _per_joint("Actuator.rate_limit", self.rate_limit, n)

    @property
    def rate_limited(self) -> bool:
        return bool(np.any(np.isfinite(np.asarray(self.rate_limit, dtype=np.float64))))

    def packed(self, n: int) -> np.ndarray:
        """What the loops read: the ``n`` torque limits, followed by the ``n`` rate limits where
        any is finite (:func:`~dualadapt.controllers.law.controller_step`)."""
        lim = self.limits(n)
        if not self.rate_limited:
            return lim
        return np.ascontiguousarray(np.concatenate([lim, self.rate_limits(n)]))


def _per_joint(name: str, value, n: int) -> np.ndarray:
    try:
        lim = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        lim = None
    if lim is not None:
        lim = np.full(n, float(lim)) if lim.ndim == 0 else lim
    if lim is None or lim.shape != (n,) or np.any(np.isnan(lim)) or np.any(lim <= 0):
        raise ValueError(f"{name} must be > 0, one value or {n} (one per joint), got {value!r}")
    return np.ascontiguousarray(lim)


@dataclass(frozen=True)
class PlantEvent:
    """From time ``t`` on, the plant has parameters ``params`` (its model's parameter vector, e.g.
    a heavier link 2) and/or friction ``friction``; ``None`` keeps what it had before."""

    t: float
    params: object = None
    friction: FrictionModel | None = None
    label: str = ""

    def __post_init__(self):
        if not (math.isfinite(self.t) and self.t >= 0):
            raise ValueError(f"PlantEvent.t must be a finite time >= 0, got {self.t!r}")
        if self.params is None and self.friction is None:
            raise ValueError("PlantEvent changes nothing: give params and/or friction")
        if self.params is not None:
            object.__setattr__(self, "params", as_vector("PlantEvent.params", self.params))
