"""A simulated robot behind the shape of a torque-controlled arm's interface (pylibfranka's).

A control loop written for a Franka arm through pylibfranka reads the robot once per cycle and
writes one torque command::

    control = robot.start_torque_control()
    state, duration = control.readOnce()        # blocks until the next 1 kHz cycle
    ...
    control.writeOnce(Torques(tau))             # tau without gravity: the robot adds its own

:class:`SimulatedRobot` has that shape over the package's plant, so the very loop can be run, and
tested, without the arm: ``readOnce`` gives a :class:`RobotState` (``q``, ``dq``, ``tau_J_d``
the torque last commanded) and a :class:`Duration` since the last read (zero at the first), and
``writeOnce`` advances the plant one period with the torque held, through the compiled plant
step of :func:`dualadapt.c_abi.plant_function`.  Give it a plant whose model is a
:class:`~dualadapt.VendorGravity` arm and, like a Franka, it adds its own gravity model to what
it is sent.  It is not paced by a clock: it runs as fast as the loop does.
"""

from __future__ import annotations

import ctypes
from dataclasses import dataclass, field

import numpy as np

from ._validate import as_positive, as_vector
from .layout import stacked

__all__ = ["SimulatedRobot", "SimulatedTorqueControl", "RobotState", "Duration", "Torques", "ControlError"]


class ControlError(RuntimeError):
    """The loop broke the interface's rules (a command without a read, one after the motion
    finished, a torque of the wrong size or not finite) or the simulated arm diverged."""


@dataclass(frozen=True)
class Duration:
    """Time since the last read, in whole milliseconds (libfranka's ``franka::Duration``)."""

    ms: int

    def to_sec(self) -> float:
        return self.ms * 1e-3

    def to_msec(self) -> int:
        return self.ms


@dataclass(frozen=True)
class RobotState:
    """What one read gives: measured ``q`` and ``dq``, ``tau_J_d`` the torque last commanded
    (zeros before the first), ``time`` since control started [s]."""

    q: tuple
    dq: tuple
    tau_J_d: tuple
    time: float


@dataclass
class Torques:
    """A torque command, without gravity where the robot compensates it (libfranka's
    ``franka::Torques``); ``motion_finished = True`` on the last one ends the control."""

    tau_J: object
    motion_finished: bool = False


@dataclass
class SimulatedTorqueControl:
    """The active torque control of a :class:`SimulatedRobot` (pylibfranka's ``ActiveControl``)."""

    robot: "SimulatedRobot"
    _cycles: int = 0
    _read: bool = False
    _last_read: int = -1
    _finished: bool = False
    _x: np.ndarray = field(default=None, repr=False)
    _tau: np.ndarray = field(default=None, repr=False)

    def __post_init__(self):
        self._x = self.robot._x0.copy()
        self._tau = np.zeros(self.robot.n_joints)

    @property
    def finished(self) -> bool:
        return self._finished

    def readOnce(self) -> tuple[RobotState, Duration]:
        """The robot's state now, and the time since the last read."""
        if self._finished:
            raise ControlError("readOnce after the motion finished")
        n = self.robot.n_joints
        ms = 0 if self._last_read < 0 else (self._cycles - self._last_read) * self.robot.period_ms
        self._last_read = self._cycles
        self._read = True
        x = self._x
        t = self._cycles * self.robot.period_ms * 1e-3
        return RobotState(tuple(x[:n]), tuple(x[n:2 * n]), tuple(self._tau), t), Duration(ms)

    def writeOnce(self, torques: Torques) -> None:
        """Command ``torques`` for the coming period: the plant advances one period with it."""
        if self._finished:
            raise ControlError("writeOnce after the motion finished")
        if not self._read:
            raise ControlError("writeOnce without a readOnce since the last command: read the state first")
        if not isinstance(torques, Torques):
            raise ControlError(f"writeOnce takes Torques, got {type(torques).__name__}")
        n = self.robot.n_joints
        try:
            tau = as_vector("Torques.tau_J", torques.tau_J, n)
        except (TypeError, ValueError) as exc:
            raise ControlError(str(exc)) from None
        if not np.all(np.isfinite(tau)):
            raise ControlError(f"Torques.tau_J must be finite, got {tau.tolist()}")
        self._tau[:] = tau
        t = self._cycles * self.robot.period_ms * 1e-3
        code = self.robot._plant.ctypes(t, self._x.ctypes.data_as(_PTR), self._tau.ctypes.data_as(_PTR))
        if code != 0 or not np.all(np.abs(self._x) < self.robot.bound):
            self._finished = True
            raise ControlError(f"the simulated arm diverged at t = {t:g} s (plant step status {code})")
        self._cycles += 1
        self._read = False
        if torques.motion_finished:
            self._finished = True


_PTR = ctypes.POINTER(ctypes.c_double)


class SimulatedRobot:
    """``plant`` (a :class:`~dualadapt.Plant` on the package's own dynamics) from ``q0, dq0``
    behind a torque interface with period ``period_ms`` milliseconds, the plant integrated by
    RK4 at ``dt`` within it (default: one step a period).  A state beyond ``bound`` in absolute
    value ends the control with a :class:`ControlError`."""

    def __init__(self, plant, q0, dq0=None, *, period_ms: int = 1, dt: float | None = None, bound: float = 1e6):
        from .c_abi import plant_function

        if not (isinstance(period_ms, int) and period_ms >= 1):
            raise ValueError(f"period_ms must be a whole number of milliseconds >= 1, got {period_ms!r}")
        n = plant.n_joints
        self.n_joints = n
        self.period_ms = period_ms
        self.bound = as_positive("bound", bound)
        period = period_ms * 1e-3
        self._plant = plant_function(plant, period, period if dt is None else as_positive("dt", dt))
        q0 = as_vector("q0", q0, n)
        dq0 = np.zeros(n) if dq0 is None else as_vector("dq0", dq0, n)
        self._x0 = np.ascontiguousarray(np.concatenate([q0, dq0, stacked(plant.state_specs, "initial")]))

    def start_torque_control(self) -> SimulatedTorqueControl:
        """A new torque control from the robot's initial state."""
        return SimulatedTorqueControl(self)
