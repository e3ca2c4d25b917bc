"""Parts of a plant beyond its rigid-body model: actuators (torque limits) and events (a payload
or friction change at a given time).  A :class:`~dualadapt.simulate.Plant` holds them."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ._validate import as_vector
from .friction import FrictionModel

__all__ = ["Actuator", "PlantEvent"]


@dataclass(frozen=True)
class Actuator:
    """Per-joint torque limits: the plant receives ``clip(tau, -limit, limit)``.

    ``limit``: a scalar (every joint) or one value per joint, > 0; ``inf`` leaves a joint free.
    """

    limit: object = math.inf

    def limits(self, n: int) -> np.ndarray:
        lim = np.asarray(self.limit, dtype=np.float64)
        lim = np.full(n, float(lim)) if lim.ndim == 0 else lim
        if lim.shape != (n,) or np.any(np.isnan(lim)) or np.any(lim <= 0):
            raise ValueError(f"Actuator.limit must be > 0, one value or {n} (one per joint), got {self.limit!r}")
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
