"""Tracking and effort metrics of a simulation, per joint.

==========================  ==========================================================
metric                      definition (samples of the result, ``T`` = final time)
==========================  ==========================================================
``rms_error``               :math:`\\sqrt{\\tfrac{1}{T}\\int_0^T e^2\\,dt}`, rad (trapezoid rule)
``rms_error_second_half``   the same over :math:`[T/2, T]` (steady state), rad
``max_error_after_5s``      :math:`\\max_{[5, T]} |e|`, rad (``None`` if ``T < 5``)
``settling_time``           first time after which :math:`|e| < 0.01` rad for good, s
                            (``None`` if the error is above it at the end)
``rms_velocity_error``      the time-RMS of :math:`\\dot e`, rad/s
``rms_torque``              the time-RMS of :math:`\\tau`, N m
``peak_torque``             :math:`\\max |\\tau|`, N m
``torque_variation_per_s``  :math:`\\sum_k |\\tau_{k+1} - \\tau_k| / T`, N m/s: a chattering index
==========================  ==========================================================

Plus, where the plant and the controller share a parametrisation, the final estimate
:math:`\\hat a(T)` against the true :math:`a`.  A diverged run has no metrics: its
:class:`Metrics` carries the status and time, and every per-joint value is ``None``.
"""

from __future__ import annotations

import math

from dataclasses import asdict, dataclass

import numpy as np

from .result import SimulationResult

__all__ = ["JointMetrics", "Metrics", "compute_metrics", "SETTLING_TOLERANCE", "METRIC_NAMES"]

SETTLING_TOLERANCE = 0.01  # rad
METRIC_NAMES = (
    "rms_error", "rms_error_second_half", "max_error_after_5s", "settling_time",
    "rms_velocity_error", "rms_torque", "peak_torque", "torque_variation_per_s",
)


@dataclass(frozen=True)
class JointMetrics:
    """Metrics of one joint (definitions in the module docstring)."""

    rms_error: float | None
    rms_error_second_half: float | None
    max_error_after_5s: float | None
    settling_time: float | None
    rms_velocity_error: float | None
    rms_torque: float | None
    peak_torque: float | None
    torque_variation_per_s: float | None


@dataclass(frozen=True)
class Metrics:
    """Per-joint metrics of one run, its status and the final parameter estimates."""

    controller: str
    status: str
    diverged_at: float | None
    joints: tuple[JointMetrics, ...]
    final_params: dict[str, float] | None
    true_params: dict[str, float] | None

    def to_dict(self) -> dict:
        return {
            "controller": self.controller,
            "status": self.status,
            "diverged_at": self.diverged_at,
            "joints": [asdict(j) for j in self.joints],
            "final_params": self.final_params,
            "true_params": self.true_params,
        }

    def table(self) -> str:
        """A plain-text table, one row per joint."""
        head = f"{'joint':>5} " + " ".join(f"{k:>22}" for k in METRIC_NAMES)
        rows = [f"[{self.controller}] status: {self.status}"
                + (f" at t = {self.diverged_at:.4g} s" if self.diverged_at is not None else ""), head]
        for i, j in enumerate(self.joints):
            vals = [getattr(j, k) for k in METRIC_NAMES]
            rows.append(f"{i + 1:>5} " + " ".join(f"{'-' if v is None else f'{v:.4e}':>22}" for v in vals))
        return "\n".join(rows)


def _rms(x: np.ndarray, t: np.ndarray) -> float:
    """Time-RMS ``sqrt(1/T int x^2 dt)`` by the trapezoid rule.

    Not the sample mean: that weights the first sample by a full step and, with the large
    initial error of a tracking run, makes the metric depend on ``dt`` at the 1e-3 level.
    """
    if t.shape[0] < 2:
        return float(abs(x[0]))
    span = float(t[-1] - t[0])
    steps = t.shape[0] - 1
    if abs(span - steps * float(t[1] - t[0])) <= 1e-9 * span:
        # evenly spaced (every simulation result is): the trapezoid rule is the sum of squares
        # less half the end points, times dt (a Monte-Carlo study computes thousands of these;
        # not np.dot: BLAS would start threads in every worker process and oversubscribe the cores)
        ss = float(np.square(x).sum()) - 0.5 * float(x[0] * x[0] + x[-1] * x[-1])
        return math.sqrt(max(ss, 0.0) / steps)
    return float(np.sqrt(np.trapezoid(x * x, t) / span))


def compute_metrics(result: SimulationResult) -> Metrics:
    """Metrics of ``result`` (see the module docstring); ``None`` values for a diverged run."""
    n = result.n_joints
    if not result.ok:
        empty = JointMetrics(*([None] * len(METRIC_NAMES)))
        return Metrics(result.controller_name, result.status.value, result.diverged_at, (empty,) * n, None, None)
    t, e, de, tau = result.t, result.e, result.de, result.tau
    T = float(t[-1])
    # t increases: the second half and t >= 5 s are slices (views), not boolean-mask copies
    half = slice(int(np.searchsorted(t, T / 2.0, side="left")), None)
    i5 = int(np.searchsorted(t, 5.0, side="left"))
    after5 = slice(i5, None)
    joints = []
    for i in range(n):
        ei = np.abs(e[:, i])
        above = np.nonzero(ei >= SETTLING_TOLERANCE)[0]
        if above.size == 0:
            settling = 0.0
        elif above[-1] == len(t) - 1:
            settling = None
        else:
            settling = float(t[above[-1] + 1])
        joints.append(JointMetrics(
            rms_error=_rms(e[:, i], t),
            rms_error_second_half=_rms(e[half, i], t[half]),
            max_error_after_5s=float(ei[after5].max()) if i5 < t.shape[0] and T >= 5.0 else None,
            settling_time=settling,
            rms_velocity_error=_rms(de[:, i], t),
            rms_torque=_rms(tau[:, i], t),
            peak_torque=float(np.abs(tau[:, i]).max()),
            torque_variation_per_s=float(np.abs(np.diff(tau[:, i])).sum() / T) if T > 0 else 0.0,
        ))
    final = true = None
    names = result.param_names
    if names:
        final = {k: float(v) for k, v in zip(names, result.a_hat[-1])}
        if result.a_true is not None:
            true = {k: float(v) for k, v in zip(names, result.a_true)}
    return Metrics(result.controller_name, result.status.value, None, tuple(joints), final, true)
