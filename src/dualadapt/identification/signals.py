r"""From a log's samples to the signals identification fits: a uniform grid, zero-phase filtering,
velocity and acceleration.

Identification runs offline, so it filters forward and backward (a Butterworth low-pass applied
twice, ``scipy.signal.sosfiltfilt``: no phase lag, the magnitude squared).  Position, the
measured velocity (where the log has one) and torque pass the same filter, so the equation of
motion holds between the filtered signals to within what the filter removes from them; velocity
is then the central difference of the filtered position (where the log has none) and
acceleration that of the filtered velocity.  A causal estimator's lag would bias the viscous
friction (the velocity a torque is paired with would be late); the zero-phase derivative has none.

The cut-off is chosen from the data unless given: :math:`f_c = \min(\max(5 f_{99.9}, 2\,
\mathrm{Hz}), 0.2 f_s)` with :math:`f_{99.9}` the frequency below which 99.9 % of the detrended
positions' power lies (Welch's estimate, the largest over the joints that move, those with at
least 1e-4 of the most moving joint's power): five times the motion's
own bandwidth, well under the sampling rate.  Samples within three cut-off periods of either end,
where the filter's start-up transient lies, are dropped.

Jittered stamps (steps that differ from their median by more than 1 %) are resampled onto a
uniform grid at the median step by linear interpolation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .log import LogError, RobotLog

__all__ = ["Signals", "prepare", "uniform", "choose_cutoff"]

#: the filter's order (each pass)
ORDER = 4
#: the relative spread of the steps above which the stamps are resampled
JITTER = 0.01
#: joints whose positions' power is below this fraction of the most moving joint's are not asked
#: for the motion's bandwidth (their spectrum is the encoder's noise)
MOVING = 1e-4
#: the shortest log (s): its spectrum resolved to 0.25 Hz for the cut-off, a few periods of motion
MIN_DURATION = 4.0
#: cut-off periods dropped at each end (the forward-backward filter's start-up transients)
EDGE_PERIODS = 3


@dataclass(frozen=True, eq=False)
class Signals:
    """The filtered signals of a log on a uniform grid: ``t`` (N,), ``q, dq, ddq, tau`` (N, n)."""

    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    ddq: np.ndarray
    tau: np.ndarray
    rate: float
    cutoff: float
    cutoff_chosen: bool
    resampled: bool
    velocity_measured: bool

    @property
    def n_samples(self) -> int:
        return int(self.t.shape[0])

    def describe(self) -> str:
        return (f"{self.n_samples} samples at {self.rate:.4g} Hz" + (" (resampled from jittered stamps)"
                                                                     if self.resampled else "")
                + f"; zero-phase Butterworth low-pass at {self.cutoff:.3g} Hz"
                + (" (chosen from the data)" if self.cutoff_chosen else "")
                + ("; velocity measured" if self.velocity_measured else "; velocity differentiated from position")
                + "; acceleration differentiated")


def choose_cutoff(q: np.ndarray, rate: float) -> float:
    """The cut-off (Hz) of the module docstring for positions ``q`` sampled at ``rate``."""
    from scipy.signal import detrend, welch

    x = detrend(q, axis=0)
    f, p = welch(x, fs=rate, nperseg=min(q.shape[0], int(8 * rate)), axis=0)
    total = p.sum(axis=0)
    band = 0.0
    moving = total >= MOVING * total.max()  # (a joint that barely moves has only its noise to show)
    for j in np.flatnonzero(moving):
        c = np.cumsum(p[:, j]) / total[j]
        band = max(band, float(f[min(np.searchsorted(c, 0.999), f.size - 1)]))
    return float(min(max(5.0 * band, 2.0), 0.2 * rate))


def uniform(log: RobotLog):
    """``(t, q, dq, tau, resampled)``: the log on a uniform grid at its median step (linear
    interpolation where the stamps are jittered; ``dq`` None where the log has none)."""
    t, q, dq, tau = log.t, log.q, log.dq, log.tau
    steps = np.diff(t)
    T = float(np.median(steps))
    resampled = bool(np.max(np.abs(steps - T)) > JITTER * T)
    if resampled:
        grid = t[0] + T * np.arange(int(math.floor((t[-1] - t[0]) / T + 1e-9)) + 1)

        def on_grid(a):
            return None if a is None else np.column_stack([np.interp(grid, t, a[:, j]) for j in range(a.shape[1])])

        t, q, dq, tau = grid, on_grid(q), on_grid(dq), on_grid(tau)
    return t, q, dq, tau, resampled


def prepare(log: RobotLog, cutoff: float | None = None) -> Signals:
    """The :class:`Signals` of ``log`` (module docstring); ``cutoff`` in Hz (default: chosen)."""
    from scipy.signal import butter, sosfiltfilt

    t, q, dq, tau, resampled = uniform(log)
    T = float(np.median(np.diff(t)))
    rate = 1.0 / T
    if t[-1] - t[0] < MIN_DURATION:
        raise LogError(f"{log.source or 'log'}: {log.duration:.3g} s is too short for identification; record at "
                       f"least {MIN_DURATION:g} s of exciting motion (tens of seconds are usual)")
    chosen = cutoff is None
    if chosen:
        cutoff = choose_cutoff(q, rate)
    elif not (math.isfinite(cutoff) and 0 < cutoff < 0.5 * rate):
        raise LogError(f"the filter's cut-off must be between 0 and the Nyquist frequency {0.5 * rate:g} Hz, "
                       f"got {cutoff}")
    edge = int(math.ceil(EDGE_PERIODS * rate / cutoff))
    if t.shape[0] <= 2 * edge + 10:
        raise LogError(f"{log.source or 'log'}: {log.duration:.3g} s is too short for identification: its filter "
                       f"(cut-off {cutoff:.3g} Hz) spends {edge / rate:.3g} s settling at each end; record at least "
                       f"{max(10.0, 20 * edge / rate):.3g} s of exciting motion")
    sos = butter(ORDER, cutoff, fs=rate, output="sos")

    def smooth(a):
        return sosfiltfilt(sos, a, axis=0)

    qf = smooth(q)
    dqf = smooth(dq) if dq is not None else np.gradient(qf, T, axis=0)
    ddq = np.gradient(dqf, T, axis=0)
    keep = slice(edge, t.shape[0] - edge)
    return Signals(t[keep], qf[keep], dqf[keep], ddq[keep], smooth(tau)[keep], rate, float(cutoff), chosen,
                   resampled, dq is not None)
