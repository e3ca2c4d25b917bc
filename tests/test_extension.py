"""A term and a friction model written only here, with no change to the package, run in the
compiled closed loop, in the step API and from a scenario file (``docs/architecture.md`` walks
through the same two classes).

* ``IntegralAction``: :math:`\\tau_I = -K_I \\int_0^t e\\,dt`, its own state ``e_integral``
  (:math:`\\dot z = e`).
* ``LaggedViscous``: viscous friction acting on a first-order lag of the velocity,
  :math:`F = c\\,z`, :math:`\\dot z = (\\dot q - z) / T`, its own state ``velocity_lag``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import pytest

import dualadapt as da
from dualadapt.config import ScenarioError, load_scenario
from dualadapt.kernels import kernel, template, unbound

N_JOINTS = unbound("N_JOINTS")


# -- a term ----------------------------------------------------------------------------------
@template
def _integral_action(S, d, z, dz, w, tau, fhat):
    """``tau -= K_I z`` and ``dz = e``; ``d.ki`` holds ``K_I`` per joint."""
    ki, x, dx = d.ki, z.e_integral, dz.e_integral
    for i in range(N_JOINTS):
        tau[i] -= ki[i] * x[i]
        dx[i] = S.e[i]


@da.register_term
@dataclass(frozen=True)
class IntegralAction(da.Term):
    """:math:`-K_I \\int e\\,dt` with :math:`K_I \\ge 0` on every joint."""

    ki: float = 10.0
    kind: ClassVar[str] = "integral_action"

    def lower(self, model) -> da.LoweredTerm:
        if not self.ki >= 0:
            raise ValueError(f"IntegralAction.ki must be >= 0, got {self.ki}")
        n = model.n_joints
        return da.LoweredTerm(_integral_action, {"ki": np.full(n, float(self.ki))},
                              da.StateSpec("e_integral", np.zeros(n)), values={"ki": self.ki})

    def describe(self, lowered) -> str:
        return f"integral action -K_I int e (K_I = {self.ki:g})"


# -- a friction model with a state -----------------------------------------------------------
@kernel
def _lagged_viscous(q, dq, d, z, dz, F):
    """``F = c z`` and ``dz = (dq - z) / T``; ``d.viscous = c``, ``d.lag = T``."""
    x, dx = z.velocity_lag, dz.velocity_lag
    for i in range(dq.shape[0]):
        F[i] = d.viscous * x[i]
        dx[i] = (dq[i] - x[i]) / d.lag


@da.register_friction
@dataclass(frozen=True)
class LaggedViscous(da.FrictionModel):
    """Viscous friction on a first-order lag (time constant ``lag``) of the joint velocity."""

    viscous: float = 0.5
    lag: float = 0.05
    n: int = 2
    kind: ClassVar[str] = "lagged_viscous"
    kernel = staticmethod(_lagged_viscous)

    def __post_init__(self):
        if not (self.viscous >= 0 and self.lag > 0):
            raise ValueError(f"LaggedViscous needs viscous >= 0 and lag > 0, got {self.viscous}, {self.lag}")

    @property
    def n_joints(self) -> int:
        return self.n

    @property
    def data(self) -> dict:
        return {"viscous": self.viscous, "lag": self.lag}

    @property
    def state(self) -> da.StateSpec:
        return da.StateSpec("velocity_lag", np.zeros(self.n))

    def steady_state(self, dq) -> np.ndarray:
        return self.viscous * np.asarray(dq, dtype=float)

    def describe(self) -> str:
        return f"viscous {self.viscous:g} on a {self.lag:g} s lag of the velocity"


# -- the closed loop -------------------------------------------------------------------------
SETPOINT = da.Quintic(q0=[0.5, 0.5], q1=[0.9, 0.2], t0=0.0, t1=1.0)
KD, LAM, KI = 50.0, 5.0, 100.0


def _controller(*terms, name="pid"):
    # no model term: gravity is not compensated, and a PD loop is left with an offset
    return da.Controller(da.TwoLinkArm.paper(), (da.SlidingFeedback(kd=KD),) + terms, lam=LAM, name=name)


@pytest.fixture(scope="module")
def runs():
    plant = da.Plant(da.TwoLinkArm.paper(), friction=LaggedViscous())
    out = {}
    for c in (_controller(name="pd"), _controller(IntegralAction(KI))):
        out[c.name] = da.simulate(plant, c, SETPOINT, t_final=20.0, q0=[0.5, 0.5])
    return out


def test_the_integral_removes_the_offset_a_pd_loop_leaves(runs):
    pd, pid = runs["pd"], runs["pid"]
    assert pd.ok and pid.ok
    offset = np.abs(pd.e[-1])
    assert np.all(offset > 1e-2)  # gravity against a PD loop: about K_D Lambda e = G
    assert np.all(np.abs(pid.e[-1]) < 1e-4 * offset)
    # at rest on the set point the integral holds the arm up alone: -K_I z = G(q_d)
    gravity = da.TwoLinkArm.paper().gravity(SETPOINT(20.0)[0])
    np.testing.assert_allclose(-KI * pid.states["e_integral"][-1], gravity, rtol=1e-4)


def test_every_state_is_integrated_with_the_arm(runs):
    pid = runs["pid"]
    assert pid.states.keys() == {"velocity_lag", "e_integral"}
    assert pid.plant_states == ("velocity_lag",)
    # the term's state is the integral of the recorded error (trapezoid: O(dt^2))
    z = pid.e_integral
    trap = np.concatenate([np.zeros((1, 2)), np.cumsum((pid.e[1:] + pid.e[:-1]) / 2 * 1e-3, axis=0)])
    np.testing.assert_allclose(z, trap, atol=1e-7)
    # the plant's: a first-order lag of the recorded velocity
    lag = pid.velocity_lag
    rate = np.gradient(lag, 1e-3, axis=0)[100:-1]  # (after the first 0.1 s: the start's jerk)
    np.testing.assert_allclose(rate, ((pid.dq - lag) / 0.05)[100:-1], atol=1e-4 * np.abs(rate).max())
    assert np.abs(lag[-1]).max() < 1e-5 and np.abs(lag).max() > 0.1
    # the recorded friction is the model's torque on its state
    np.testing.assert_allclose(pid.friction, 0.5 * lag, atol=1e-12)


def test_the_result_names_the_new_states(runs):
    cols = runs["pid"].columns()
    for name in ("velocity_lag_1", "velocity_lag_2", "e_integral_1", "e_integral_2"):
        assert name in cols
    assert "integral action -K_I int e (K_I = 100)" in _controller(IntegralAction(KI)).describe()


# -- the step API ----------------------------------------------------------------------------
def test_step_api_runs_both_and_updates_their_states_by_forward_euler():
    fr = LaggedViscous(viscous=0.7, lag=0.1)
    c = _controller(IntegralAction(KI), da.FrictionFeedforward(fr))
    assert c.state_layout.names == ("e_integral", "velocity_lag_hat")
    T = 1e-3
    rt = da.RealTimeController(c, T)
    z = c.state(e_integral=[0.01, -0.02], velocity_lag_hat=[0.3, -0.1])
    q, dq = np.array([0.6, 0.4]), np.array([0.2, -0.5])
    q_d, dq_d, ddq_d = np.array([0.5, 0.5]), np.zeros(2), np.zeros(2)
    out = rt.step(0.0, q, dq, z, q_d, dq_d, ddq_d)
    e, de = q - q_d, dq - dq_d
    s = de + LAM * e
    expected = -KD * s - KI * z.e_integral + 0.7 * z.velocity_lag_hat
    np.testing.assert_allclose(out.tau, expected, rtol=1e-13)
    np.testing.assert_allclose(out.friction_estimate, 0.7 * z.velocity_lag_hat, rtol=1e-13)
    np.testing.assert_allclose(out.state.e_integral, z.e_integral + T * e, rtol=1e-13)
    np.testing.assert_allclose(out.state.velocity_lag_hat, z.velocity_lag_hat + T * (dq - z.velocity_lag_hat) / 0.1,
                               rtol=1e-13)
    # Controller.output gives the same law and the derivative the step integrated
    o = c.output(q, dq, z, q_d, dq_d, ddq_d)
    np.testing.assert_allclose(o.tau, expected, rtol=1e-13)
    np.testing.assert_allclose(o.state_derivative.e_integral, e, rtol=1e-13)


def test_a_bad_gain_is_refused_when_the_controller_is_built():
    with pytest.raises(ValueError, match="ki must be >= 0"):
        _controller(IntegralAction(-1.0))


# -- a scenario file -------------------------------------------------------------------------
FILE = """
name = "extension"
t_final = 20.0

[robot]
model = "two_link"
physical = {m1 = 1.0, l1 = 1.0, lc1 = 0.5, I1 = 0.08333333333333333, me = 3.0, lce = 1.0, Ie = 0.4}

[friction]
model = "lagged_viscous"
viscous = 0.5
lag = 0.05

[reference]
kind = "quintic"
q0 = [0.5, 0.5]
q1 = [0.9, 0.2]
t0 = 0.0
t1 = 1.0

[initial]
q = [0.5, 0.5]

[[controllers]]
name = "pid"
lam = 5.0
model_scale = 1.0
terms = [{kind = "sliding_feedback", kd = 50.0}, {kind = "integral_action", ki = 100.0}]
"""


def test_a_scenario_file_names_both_and_reproduces_the_api_run(tmp_path, runs):
    path = tmp_path / "extension.toml"
    path.write_text(FILE)
    sc, doc = load_scenario(str(path))
    assert isinstance(sc.plant.friction, LaggedViscous)
    assert doc["friction"] == {"model": "lagged_viscous", "viscous": 0.5, "lag": 0.05}
    assert doc["controllers"][0]["terms"][1] == {"kind": "integral_action", "ki": 100.0}
    res = sc.simulate("pid")
    np.testing.assert_allclose(res.q, runs["pid"].q, rtol=0, atol=0)
    np.testing.assert_allclose(res.e_integral, runs["pid"].e_integral, rtol=0, atol=0)
    # --set reaches the new term's gain by its kind
    sc0, doc0 = load_scenario(str(path), sets=("controllers.pid.terms.integral_action.ki=0.0",))
    assert doc0["controllers"][0]["terms"][1]["ki"] == 0.0
    assert np.abs(sc0.simulate("pid", t_final=5.0).e[-1]).min() > 1e-2  # no integral: the offset stays


def test_a_scenario_file_reports_a_bad_key_of_the_new_term(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text(FILE.replace("ki = 100.0", "kl = 100.0"))
    with pytest.raises(ScenarioError, match=r"controllers\[0\].terms\[1\].kl"):
        load_scenario(str(path))
