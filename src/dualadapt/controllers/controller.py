"""A controller: its own nominal model, the sliding-variable gain Lambda and a sum of terms.

The controller holds parameters only.  Its adaptive estimates live in a
:class:`ControllerState` ``(a_hat, theta)`` that the caller passes in and gets the time
derivative of back, so the same object serves a simulation (where the integrator carries the
state with ``q`` and ``dq``), many simulations at once, or a user's own real-time loop.
"""

from __future__ import annotations

import re

from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from .._jit import instantiate, jit_enabled
from .._validate import as_gain_matrix, as_vector
from ..models.base import RobotModel
from .law import F_ANTI_WINDUP, N_FLAGS, LawData, LawWork, control_law, size_bindings
from .terms import FuzzyFriction, Term, format_gain

__all__ = ["Controller", "ControllerState", "ControlOutput"]


class ControllerState(NamedTuple):
    """Adaptive estimates: ``a_hat (p,)`` model parameters and ``theta (n, m)`` fuzzy weights."""

    a_hat: np.ndarray
    theta: np.ndarray


class ControlOutput(NamedTuple):
    """One evaluation of the law."""

    tau: np.ndarray  #: torque (n,)
    s: np.ndarray  #: sliding variable (n,)
    friction_estimate: np.ndarray  #: the controller's friction compensation (n,)
    state_derivative: ControllerState  #: (d a_hat/dt, d theta/dt)


_NAME = re.compile(r"^[A-Za-z0-9_.-]{1,64}$")


@dataclass(frozen=True)
class Controller:
    """A control law ``tau = sum(terms)`` around the controller's own nominal ``model``.

    Parameters
    ----------
    model : RobotModel
        The controller's model.  Its parameters are the initial estimate ``a_hat(0)`` (and the
        fixed model of non-adaptive controllers); it is never the plant.
    terms : tuple of Term
        At most one term per slot (model, fuzzy, friction, feedback, robust).
    lam : float, vector or (n, n) matrix
        :math:`\\Lambda` of :math:`s = \\dot e + \\Lambda e` (symmetric positive definite).
    name : str
        Short name used in results and reports.
    anti_windup : bool
        Freeze both adaptive laws while the actuator clips any joint's torque (a plant with an
        :class:`~dualadapt.Actuator`, or the real-time step API's ``torque_limit``).
    """

    model: RobotModel
    terms: tuple[Term, ...]
    lam: Any = 5.0
    name: str = "controller"
    anti_windup: bool = False
    law: LawData = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        if not isinstance(self.model, RobotModel):
            raise TypeError(f"Controller.model must be a RobotModel, got {type(self.model).__name__}")
        terms = tuple(self.terms)
        slots = [t.slot for t in terms]
        for t in terms:
            if not isinstance(t, Term):
                raise TypeError(f"Controller.terms must be Term objects, got {type(t).__name__}")
        dup = {s for s in slots if slots.count(s) > 1}
        if dup:
            raise ValueError(f"Controller {self.name!r} has more than one term for slot(s) {sorted(dup)}")
        n, p = self.model.n_joints, self.model.n_params
        fuzzy = next((t for t in terms if isinstance(t, FuzzyFriction)), None)
        m = fuzzy.resolved_basis(n).n_sets if fuzzy else 0
        data: dict[str, Any] = dict(
            flags=np.zeros(N_FLAGS, dtype=np.int64),
            lam=as_gain_matrix("lam (sliding gain Lambda)", self.lam, n),
            kd=np.zeros((n, n)), kp=np.zeros((n, n)), kv=np.zeros((n, n)), gamma=np.zeros((p, p)),
            centres=np.zeros((n, m)), widths=np.ones((n, m)), grid=np.zeros((n, 6)), grid_step=np.zeros((n, m)),
            rate=np.zeros(n),
            w=np.zeros(n), phi=np.ones(n), friction=np.zeros((n, 4)) + [0.0, 0.0, 1.0, 0.0],
            # (np.require keeps the array's class: a Pinocchio model's refuses to be pickled)
            constants=np.require(self.model.constants, np.float64, "C"),
            a_lo=np.full(p, -np.inf), a_hi=np.full(p, np.inf), leak=np.zeros(2), dead_zone=np.zeros(2),
        )
        for t in terms:
            t.lower(n, p, data)
        data["flags"][F_ANTI_WINDUP] = int(bool(self.anti_windup))
        a0 = np.asarray(self.model.params, dtype=np.float64)
        outside = np.nonzero((a0 < data["a_lo"]) | (a0 > data["a_hi"]))[0]
        if outside.size:
            names = [self.model.param_names[j] for j in outside]
            raise ValueError(f"Controller {self.name!r}: the initial estimate (the model's parameters) lies outside "
                             f"the projection bounds in {names}; start inside the box")
        if not isinstance(self.name, str) or not _NAME.match(self.name):
            raise ValueError(f"Controller name {self.name!r} must be 1-64 characters of letters, digits, '_', '.', "
                             f"'-' (it names result files)")
        object.__setattr__(self, "terms", terms)
        object.__setattr__(self, "law", LawData(**{k: np.require(v, requirements="C") for k, v in data.items()}))

    # -- shapes -------------------------------------------------------------------------------
    @property
    def n_joints(self) -> int:
        return self.model.n_joints

    @property
    def n_params(self) -> int:
        return self.model.n_params

    @property
    def n_sets(self) -> int:
        return int(self.law.centres.shape[1])

    @property
    def adapts_params(self) -> bool:
        return bool(self.law.flags[1])

    @property
    def adapts_friction(self) -> bool:
        return bool(self.law.flags[3])

    def initial_state(self) -> ControllerState:
        """``a_hat(0)`` = the controller model's parameters, ``theta(0)`` from the fuzzy term."""
        fuzzy = next((t for t in self.terms if isinstance(t, FuzzyFriction)), None)
        theta = fuzzy.initial_theta(self.n_joints) if fuzzy else np.zeros((self.n_joints, 0))
        return ControllerState(self.model.params, np.ascontiguousarray(theta))

    def describe(self) -> str:
        """The controller and its gains, one term per line."""
        # formatted on demand: a Monte-Carlo sample builds controllers it never describes
        data = self.law._asdict()
        lines = [f"Lambda = {format_gain(data['lam'])}"] + [t.describe(data) for t in self.terms]
        return f"{self.name}: " + "; ".join(lines) + ("; anti-windup" if self.anti_windup else "")

    # -- evaluation ---------------------------------------------------------------------------
    def output(self, q, dq, state: ControllerState, q_d, dq_d, ddq_d) -> ControlOutput:
        """Evaluate the law at measured ``(q, dq)`` against the reference ``(q_d, dq_d, ddq_d)``.

        Returns the torque, the sliding variable, the friction compensation and the time
        derivative of ``state`` (which is not modified).
        """
        n, p, m = self.n_joints, self.n_params, self.n_sets
        args = [as_vector(k, v, n) for k, v in (("q", q), ("dq", dq))]
        a_hat = as_vector("state.a_hat", state.a_hat, p)
        theta = np.ascontiguousarray(state.theta, dtype=np.float64)
        if theta.shape != (n, m) or not np.all(np.isfinite(theta)):
            raise ValueError(f"state.theta must be finite with shape {(n, m)}, got {theta.shape}")
        refs = [as_vector(k, v, n) for k, v in (("q_d", q_d), ("dq_d", dq_d), ("ddq_d", ddq_d))]
        tau, s, fhat, da, dth = np.empty(n), np.empty(n), np.empty(n), np.empty(p), np.empty(n * m)
        work = LawWork.allocate(n, p, m)
        step = self.step_function()
        step(args[0], args[1], a_hat, theta.ravel(), *refs, self.law, work, tau, da, dth, s, fhat)
        self.model.raise_kernel_error()
        return ControlOutput(tau, s, fhat, ControllerState(da, dth.reshape(n, m)))

    def step_function(self):
        """The law with this controller's model bound: compiled when the model is, else Python."""
        compiled = self.model.compiled and jit_enabled()
        return instantiate(control_law, (("REGRESSOR", self.model.kernels.regressor),) + size_bindings(self.model),
                           compiled)
