"""Sensors of a sampled-data loop: what the digital controller measures at each sample.

``Sensor(q_noise, dq_noise, seed)`` adds seeded Gaussian noise (standard deviations per joint,
rad and rad/s) to the measured ``q`` and ``dq``.  With ``velocity="filtered_difference"`` the
controller does not measure ``dq``; it estimates it from the measured positions,

.. math:: \\hat{\\dot q}_k = \\hat{\\dot q}_{k-1}
          + \\alpha\\left(\\frac{q^m_k - q^m_{k-1}}{T} - \\hat{\\dot q}_{k-1}\\right),
          \\qquad \\alpha = \\frac{T}{T + \\tau_f},

a first-order low-pass (time constant :math:`\\tau_f`, ``filter_time_constant``) of the backward
difference, started from the true velocity at the first sample.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

__all__ = ["Sensor"]


@dataclass(frozen=True)
class Sensor:
    q_noise: object = 0.0
    dq_noise: object = 0.0
    seed: int = 0
    velocity: Literal["measured", "filtered_difference"] = "measured"
    filter_time_constant: float = 0.005

    def __post_init__(self):
        if self.velocity not in ("measured", "filtered_difference"):
            raise ValueError(f"Sensor.velocity must be 'measured' or 'filtered_difference', got {self.velocity!r}")
        if not (np.isfinite(self.filter_time_constant) and self.filter_time_constant >= 0):
            raise ValueError(f"Sensor.filter_time_constant must be >= 0, got {self.filter_time_constant!r}")
        if not isinstance(self.seed, (int, np.integer)) or isinstance(self.seed, bool) or self.seed < 0:
            raise ValueError(f"Sensor.seed must be an integer >= 0, got {self.seed!r}")
        for name in ("q_noise", "dq_noise"):
            v = np.asarray(getattr(self, name), dtype=np.float64)
            if v.ndim > 1 or not np.all(np.isfinite(v)) or np.any(v < 0):
                raise ValueError(f"Sensor.{name} must be finite and >= 0 (one value or one per joint), "
                                 f"got {v.tolist()}")

    def _std(self, name: str, n: int) -> np.ndarray:
        v = np.asarray(getattr(self, name), dtype=np.float64)
        v = np.full(n, float(v)) if v.ndim == 0 else v
        if v.shape != (n,) or not np.all(np.isfinite(v)) or np.any(v < 0):
            raise ValueError(f"Sensor.{name} must be >= 0, one value or {n} (one per joint), "
                             f"got {getattr(self, name)!r}")
        return v

    def noise(self, samples: int, n: int) -> np.ndarray:
        """``(samples, 2, n)``: the noise added to q and dq at each sample (same seed, same noise)."""
        sq, sdq = self._std("q_noise", n), self._std("dq_noise", n)
        rng = np.random.default_rng(self.seed)
        z = rng.standard_normal((samples, 2, n))
        z[:, 0, :] *= sq
        z[:, 1, :] *= sdq
        if self.velocity == "filtered_difference":
            z[:, 1, :] = 0.0
        return np.ascontiguousarray(z)

    def alpha(self, period: float) -> float:
        return period / (period + self.filter_time_constant)
