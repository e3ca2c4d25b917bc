"""What a real torque interface imposes: a torque-rate limit (Actuator.rate_limit), the robot's own
gravity compensation (VendorGravity), and a loop of the shape of pylibfranka's torque control
(dualadapt.torque_interface) on the simulated plant."""

from __future__ import annotations

import ctypes
import pickle

import numpy as np
import pytest
from click.testing import CliRunner

import dualadapt as da
from dualadapt.cli import main
from dualadapt.config import ScenarioError, load_scenario
from dualadapt.torque_interface import ControlError, SimulatedRobot, Torques

ARM = da.TwoLinkArm.paper()
FRICTION = da.ViscousCoulomb(viscous=0.5, coulomb=0.2, n=2)
REF = da.Sinusoid(2)
NOMINAL = ARM.with_params(0.7 * ARM.params)
T = 1e-3
P = ctypes.POINTER(ctypes.c_double)


def _vendor_models():
    out = {"two-link": ARM,
           "two-link-eta": da.TwoLinkArm.from_physical(m1=1.2, l1=0.8, lc1=0.4, I1=0.05, me=2.0, lce=0.6, Ie=0.2,
                                                      delta_e=0.4)}
    try:
        from dualadapt.models.pinocchio_model import PinocchioModel
    except ImportError:
        return out
    try:
        panda = PinocchioModel.from_example_robot("panda", locked_joints=("panda_finger_joint1",
                                                                           "panda_finger_joint2"))
    except ImportError:
        return out
    out["panda-compiled"] = panda
    out["panda-callbacks"] = PinocchioModel.from_example_robot(
        "panda", locked_joints=("panda_finger_joint1", "panda_finger_joint2"), dynamics="pinocchio")
    return out


VENDOR_MODELS = _vendor_models()


def _z(res):
    """Every state beyond q, dq, time-major, side by side."""
    return np.hstack([np.asarray(v).reshape(len(res.t), -1) for v in res.states.values()])


# -- the rate limit --------------------------------------------------------------------------------
def _rated(rate, limit=200.0, delay=False, vendor=False, controller=da.dual_adaptive, t_final=3.0):
    model = da.VendorGravity(ARM) if vendor else ARM
    nominal = da.VendorGravity(NOMINAL, ARM.params) if vendor else NOMINAL
    plant = da.Plant(model, FRICTION, da.Actuator(limit=limit, rate_limit=rate))
    return da.simulate(plant, controller(nominal), REF, t_final=t_final, control_period=T, delay=delay)


@pytest.mark.parametrize("delay", [False, True], ids=["no-delay", "delay"])
def test_the_applied_torque_never_changes_faster_than_the_rate_limit(delay):
    rate = 3000.0
    res = _rated(rate, delay=delay)
    assert res.ok
    applied = np.vstack([np.zeros(2), res.tau])  # zero torque before the first sample
    steps = np.abs(np.diff(applied, axis=0))
    assert steps.max() <= rate * T * (1 + 1e-12)
    assert steps.max() >= rate * T * (1 - 1e-12)  # and it binds: the law asks for more at the start
    free = da.simulate(da.Plant(ARM, FRICTION, da.Actuator(limit=200.0)), da.dual_adaptive(NOMINAL), REF,
                       t_final=3.0, control_period=T, delay=delay)
    assert np.abs(np.diff(np.vstack([np.zeros(2), free.tau]), axis=0)).max() > 10 * rate * T


def test_a_rate_limit_that_never_binds_changes_no_bit():
    a = _rated(1e15)
    b = da.simulate(da.Plant(ARM, FRICTION, da.Actuator(limit=200.0)), da.dual_adaptive(NOMINAL), REF, t_final=3.0,
                    control_period=T)
    np.testing.assert_array_equal(a.q, b.q)
    np.testing.assert_array_equal(a.tau, b.tau)
    np.testing.assert_array_equal(_z(a), _z(b))


def test_a_rate_limit_is_refused_where_there_is_no_sample_to_count_from():
    plant = da.Plant(ARM, FRICTION, da.Actuator(rate_limit=1000.0))
    with pytest.raises(ValueError, match="control_period"):
        da.simulate(plant, da.dual_adaptive(NOMINAL), REF, t_final=1.0)
    with pytest.raises(ScenarioError, match=r"actuator.rate_limit.*\[control\] period"):
        load_scenario("paper", sets=["actuator.rate_limit=1000"])
    for bad in (0.0, -1.0, [1.0, 2.0, 3.0], "fast"):
        with pytest.raises(ValueError, match="Actuator.rate_limit must be > 0"):
            da.Actuator(rate_limit=bad).rate_limits(2)


def test_the_paper_law_needs_the_vendor_gravity_under_franka_s_rate_limit():
    """At 1000 N m/s the law cannot build up the arm's gravity torque from zero in time and the
    run diverges (said so, not NaN); with the robot's gravity compensation the command starts
    small and the same law tracks."""
    alone = _rated(1000.0, t_final=10.0)
    assert alone.status == da.Status.BOUND and "diverged" in alone.message
    assert np.all(np.isfinite(alone.q))
    helped = _rated(1000.0, vendor=True, t_final=10.0)
    assert helped.ok
    assert np.abs(helped.q[-2000:] - helped.q_d[-2000:]).max() < 0.1


def test_the_step_api_and_the_c_step_take_the_last_torque():
    rate = 2000.0
    c = da.dual_adaptive(NOMINAL)
    rt = da.RealTimeController(c, T, reference=REF, torque_limit=200.0, torque_rate_limit=rate)
    res = da.simulate(da.Plant(ARM, FRICTION, da.Actuator(limit=200.0, rate_limit=rate)), c, REF, t_final=0.2,
                      control_period=T)
    z, last = rt.initial_state(), np.zeros(2)
    with pytest.raises(da.MeasurementError, match="pass last_torque"):
        rt.step(0.0, res.q[0], res.dq[0], z)
    with pytest.raises(da.MeasurementError, match="last_torque must be finite"):
        rt.step(0.0, res.q[0], res.dq[0], z, last_torque=[np.nan, 0.0])
    step = rt.compiled()
    zc, zn, tau_c = z.vector.copy(), np.empty(c.n_states), np.zeros(2)
    for k in range(len(res.t)):
        out = rt.step(k * T, res.q[k], res.dq[k], z, last_torque=last)
        np.testing.assert_array_equal(out.tau, res.tau[k])
        assert step(k * T, res.q[k].ctypes.data_as(P), res.dq[k].ctypes.data_as(P), zc.ctypes.data_as(P),
                    zn.ctypes.data_as(P), tau_c.ctypes.data_as(P)) >= 0
        np.testing.assert_array_equal(tau_c, out.tau)
        z, last, zc[:] = out.state, out.tau, zn
    free = da.RealTimeController(c, T, reference=REF)
    with pytest.raises(da.MeasurementError, match="no.*torque_rate_limit|torque-rate limit"):
        free.step(0.0, res.q[0], res.dq[0], free.initial_state(), last_torque=[0.0, 0.0])


# -- the vendor's gravity compensation ----------------------------------------------------------------
@pytest.mark.parametrize("name", sorted(VENDOR_MODELS))
def test_the_vendor_model_is_the_arm_less_the_vendor_gravity(name):
    base = VENDOR_MODELS[name]
    rng = np.random.default_rng(3)
    n = base.n_joints
    vendor_params = base.params * (1 + 0.1 * rng.standard_normal(base.n_params)) if name.startswith("two") \
        else base.params
    vendor = base.with_params(vendor_params)
    m = da.VendorGravity(base.with_params(base.params), vendor_params)
    for _ in range(5):
        q, dq, dqr, ddqr = rng.uniform(-2, 2, size=(4, n))
        gv = vendor.gravity(q)
        np.testing.assert_allclose(m.vendor_gravity(q), gv, rtol=0, atol=1e-12)
        Y, y0 = m.regressor(q, dq, dqr, ddqr)
        want = base.mass_matrix(q) @ ddqr + base.coriolis(q, dq) @ dqr + base.gravity(q) - gv
        scale = 1 + np.abs(want).max()
        np.testing.assert_allclose(Y @ m.params + y0, want, rtol=0, atol=1e-11 * scale)
        np.testing.assert_allclose(m.gravity(q), base.gravity(q) - gv, rtol=0, atol=1e-11 * scale)
        np.testing.assert_allclose(m.mass_matrix(q), base.mass_matrix(q), rtol=0, atol=1e-13)
        np.testing.assert_allclose(m.inverse_dynamics(q, dq, ddqr), base.inverse_dynamics(q, dq, ddqr) - gv,
                                   rtol=0, atol=1e-11 * scale)
    heavier = m.with_params(base.params * 1.2)  # a change of the arm keeps the vendor's model
    np.testing.assert_array_equal(heavier.vendor_params, m.vendor_params)
    if name.startswith("two"):  # (a Pinocchio model does not pickle; the worker processes fork)
        back = pickle.loads(pickle.dumps(m))
        np.testing.assert_array_equal(back.vendor_params, m.vendor_params)
        np.testing.assert_array_equal(back.params, m.params)


def test_the_vendor_potential_is_the_gravity_s_and_energy_is_kept():
    m = da.VendorGravity(ARM, ARM.params * np.array([1.1, 0.9, 1.2, 1.0]))
    q, h = np.array([0.3, -0.7]), 1e-6
    grad = [(m.potential_energy(q + h * e) - m.potential_energy(q - h * e)) / (2 * h) for e in np.eye(2)]
    np.testing.assert_allclose(grad, m.gravity(q), rtol=1e-7, atol=1e-8)
    # unforced, frictionless: the compiled forward kernel keeps kinetic + residual potential energy
    res = da.simulate(da.Plant(m), da.Controller(m, (da.SlidingFeedback(kd=1e-300),)), da.Sinusoid(2, amplitude=0.0),
                      t_final=2.0, dt=1e-3, q0=[0.3, -0.7], dq0=[1.0, -0.5])
    energy = [m.kinetic_energy(q, dq) + m.potential_energy(q) for q, dq in zip(res.q, res.dq)]
    assert np.ptp(energy) < 1e-8 * (1 + abs(energy[0]))


def test_behind_the_vendor_gravity_the_closed_loop_is_the_same_and_the_command_lacks_g_v():
    plain = da.simulate(da.Plant(ARM, FRICTION), da.dual_adaptive(NOMINAL), REF, t_final=3.0)
    vendor = da.simulate(da.Plant(da.VendorGravity(ARM), FRICTION), da.dual_adaptive(da.VendorGravity(NOMINAL,
                                                                                                      ARM.params)),
                         REF, t_final=3.0)
    np.testing.assert_allclose(vendor.q, plain.q, rtol=0, atol=1e-10)
    np.testing.assert_allclose(_z(vendor), _z(plain), rtol=0, atol=1e-9)
    g = np.array([ARM.gravity(q) for q in plain.q])
    np.testing.assert_allclose(plain.tau - vendor.tau, g, rtol=0, atol=1e-9)
    assert np.abs(vendor.tau).max() < 0.8 * np.abs(plain.tau).max()


def test_the_scenario_key_puts_plant_and_controllers_behind_it(tmp_path):
    sc, doc = load_scenario("paper", sets=["actuator.vendor_gravity=true"])
    assert isinstance(sc.plant.model, da.VendorGravity)
    for name in ("dual", "ctc"):
        m = sc.controller(name).model
        assert isinstance(m, da.VendorGravity)
        np.testing.assert_array_equal(m.vendor_params, ARM.params)  # the robot's own, not the controller's
    assert doc["actuator"]["vendor_gravity"] is True
    assert "adds its own gravity model" in sc.describe()
    with pytest.raises(ScenarioError, match="vendor_gravity.*MuJoCo"):
        load_scenario("paper", sets=["actuator.vendor_gravity=true", "plant.engine=mujoco", "control.period=0.001"])
    r = CliRunner().invoke(main, ["run", "paper", "--set", "actuator.vendor_gravity=true", "--set", "t_final=0.5",
                                  "--set", "control.period=0.001", "--set", "actuator.rate_limit=1000",
                                  "--out", str(tmp_path / "run")])
    assert r.exit_code == 0, r.output
    written = (tmp_path / "run" / "scenario.toml").read_text()
    assert "vendor_gravity = true" in written and "rate_limit = 1000.0" in written
    r = CliRunner().invoke(main, ["validate", str(tmp_path / "run" / "scenario.toml")])
    assert r.exit_code == 0, r.output


# -- the simulated robot behind pylibfranka's shape --------------------------------------------------------
def test_the_simulated_robot_is_the_sampled_simulation_and_keeps_its_rules():
    plant = da.Plant(da.VendorGravity(ARM), FRICTION, da.Actuator(limit=200.0, rate_limit=1000.0))
    c = da.dual_adaptive(da.VendorGravity(NOMINAL, ARM.params))
    rt = da.RealTimeController(c, T, reference=REF, torque_limit=200.0, torque_rate_limit=1000.0)
    q0, dq0 = np.zeros(2), np.ones(2)
    res = da.simulate(plant, c, REF, t_final=0.3, control_period=T, q0=q0, dq0=dq0)
    control = SimulatedRobot(plant, q0, dq0).start_torque_control()
    z, ms = rt.initial_state(), 0
    for k in range(300):
        state, duration = control.readOnce()
        assert duration.to_msec() == (0 if k == 0 else 1)
        ms += duration.to_msec()
        np.testing.assert_array_equal(state.q, res.q[k])
        out = rt.step(ms * 1e-3, state.q, state.dq, z, last_torque=state.tau_J_d)
        np.testing.assert_array_equal(out.tau, res.tau[k])
        z = out.state
        control.writeOnce(Torques(out.tau.tolist(), motion_finished=k == 299))
    assert control.finished
    with pytest.raises(ControlError, match="after the motion finished"):
        control.readOnce()
    control = SimulatedRobot(plant, q0, dq0).start_torque_control()
    with pytest.raises(ControlError, match="without a readOnce"):
        control.writeOnce(Torques([0.0, 0.0]))
    control.readOnce()
    with pytest.raises(ControlError, match=r"shape \(2,\)|2"):
        control.writeOnce(Torques([0.0, 0.0, 0.0]))
    with pytest.raises(ControlError, match="finite"):
        control.writeOnce(Torques([np.inf, 0.0]))
    with pytest.raises(ControlError, match="diverged"):
        for _ in range(2000):
            control.writeOnce(Torques([1e9, -1e9]))
            control.readOnce()
