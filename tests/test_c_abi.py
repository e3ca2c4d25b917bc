"""The controller's and the plant's C steps (dualadapt.c_abi) and the real-time harness that runs
them in a POSIX thread (dualadapt.harness, ``dualadapt realtime``): the same numbers as the
Python step API and the sampled-data simulator, to the bit; nothing allocated; the faults."""

from __future__ import annotations

import ctypes

import numpy as np
import pytest
from click.testing import CliRunner

import dualadapt as da
from dualadapt.c_abi import plant_function
from dualadapt.cli import main
from dualadapt.config import load_scenario
from dualadapt.harness import run_realtime
from dualadapt.realtime import RealTimeController

P = ctypes.POINTER(ctypes.c_double)
PERIOD = 1e-3


def _ptr(a):
    return a.ctypes.data_as(P)


def _scenarios():
    yield "paper", "dual"
    yield "paper", "ctc"
    try:
        import pinocchio  # noqa: F401
    except ImportError:
        return
    yield "panda", "dual"


CASES = list(_scenarios())


@pytest.fixture(scope="module")
def built():
    """Each case's scenario, RealTimeController and C steps (compiled once for the module)."""
    out = {}
    for scenario, name in CASES:
        sc, _ = load_scenario(scenario)
        c = sc.controller(name)
        rt = RealTimeController(c, PERIOD, reference=sc.reference, torque_limit=sc.plant.data().torque_limit)
        out[scenario, name] = (sc, c, rt, rt.compiled(), plant_function(sc.plant, PERIOD, sc.dt))
    return out


@pytest.mark.parametrize("case", CASES, ids=["-".join(c) for c in CASES])
def test_the_c_step_is_the_python_step_to_the_bit(built, case):
    sc, c, rt, step, _ = built[case]
    n, nz = c.n_joints, c.n_states
    rng = np.random.default_rng(4)
    z = c.initial_state().vector.copy()
    state = c.initial_state()
    py = RealTimeController(c, PERIOD, reference=sc.reference, torque_limit=sc.plant.data().torque_limit)
    z_next, tau = np.empty(nz), np.empty(n)
    for k in range(50):
        q, dq = sc.q0 + rng.normal(0, 0.2, n), rng.normal(0, 1.0, n)
        code = step(k * PERIOD, _ptr(q), _ptr(dq), _ptr(z), _ptr(z_next), _ptr(tau))
        out = py.step(k * PERIOD, q, dq, state)
        assert code == int(out.saturated)
        np.testing.assert_array_equal(tau, out.tau)
        np.testing.assert_array_equal(z_next, out.state.vector)
        z[:], state = z_next, out.state
    assert "int32_t step(double t, const double *q" in step.prototype and step.address > 0
    bad = q.copy()
    bad[0] = np.nan
    tau[:] = 7.0
    assert step(1.0, _ptr(bad), _ptr(dq), _ptr(z), _ptr(z_next), _ptr(tau)) == -1 and np.all(tau == 7.0)


def test_the_c_steps_allocate_nothing(built):
    """numba's allocation statistics do not move over 1e5 calls of each step."""
    from numba.core.runtime import _nrt_python as nrt

    sc, c, rt, step, plant = built["paper", "dual"]
    n = c.n_joints
    z, z_next, tau = c.initial_state().vector.copy(), np.empty(c.n_states), np.zeros(n)
    x = np.concatenate([sc.q0, sc.dq0])
    q, dq, pz, pzn, pt, px = _ptr(x), _ptr(x[n:]), _ptr(z), _ptr(z_next), _ptr(tau), _ptr(x)
    nrt.memsys_enable_stats()
    before = (nrt.memsys_get_stats_alloc(), nrt.memsys_get_stats_mi_alloc())
    for k in range(100_000):
        step(k * PERIOD, q, dq, pz, pzn, pt)
        plant(k * PERIOD, px, pt)
        z[:] = z_next
    assert (nrt.memsys_get_stats_alloc(), nrt.memsys_get_stats_mi_alloc()) == before
    assert np.all(np.isfinite(x))


@pytest.mark.parametrize("case", CASES, ids=["-".join(c) for c in CASES])
def test_the_two_c_steps_are_the_sampled_data_simulation(built, case):
    """Controller step, then the plant's period, repeated: the sampled-data simulator's
    trajectory to the bit; and so is the harness's (its thread calls the same two steps)."""
    sc, c, rt, step, plant = built[case]
    n, T = c.n_joints, 0.3
    res = da.simulate(sc.plant, c, sc.reference, t_final=T, dt=sc.dt, q0=sc.q0, dq0=sc.dq0, control_period=PERIOD)
    assert res.ok
    x = np.concatenate([sc.q0, sc.dq0])
    z, z_next, tau = c.initial_state().vector.copy(), np.empty(c.n_states), np.empty(n)
    samples = int(round(T / PERIOD))
    for k in range(samples):
        assert step(k * PERIOD, _ptr(x), _ptr(x[n:]), _ptr(z), _ptr(z_next), _ptr(tau)) >= 0
        np.testing.assert_array_equal(tau, res.tau[k])
        z[:] = z_next
        assert plant(k * PERIOD, _ptr(x), _ptr(tau)) == 0
    np.testing.assert_array_equal(x, np.concatenate([res.q[-1], res.dq[-1]]))
    report = run_realtime(step, plant, n=n, x0=np.concatenate([sc.q0, sc.dq0]), z0=c.initial_state().vector,
                          period=PERIOD, seconds=T, python_load=True)
    assert report.cycles == samples and report.status == 0 and report.in_c
    assert report.allocations_per_step == 0 and report.collections > 0
    np.testing.assert_array_equal(report.x, x)
    np.testing.assert_array_equal(report.z, z)
    d = report.as_dict()
    assert d["p50_us"] <= d["p99_us"] <= d["p99_9_us"] <= d["p99_99_us"] <= d["max_us"]
    assert ("SCHED_FIFO" in report.note) and (report.fifo == ("refused" not in report.note))


def test_without_a_c_compiler_the_same_steps_run_from_python_and_it_says_so(built):
    sc, c, rt, step, plant = built["paper", "dual"]
    report = run_realtime(step, plant, n=2, x0=np.concatenate([sc.q0, sc.dq0]), z0=c.initial_state().vector,
                          period=PERIOD, seconds=0.05, compiler="/no/such/cc")
    assert not report.in_c and report.cycles == 50 and report.status == 0
    assert "no C compiler: '/no/such/cc' is not on PATH" in report.note and "Python thread" in report.note
    res = da.simulate(sc.plant, c, sc.reference, t_final=0.05, q0=sc.q0, control_period=PERIOD)
    np.testing.assert_array_equal(report.x, np.concatenate([res.q[-1], res.dq[-1]]))


def test_what_a_c_step_cannot_take_is_refused_by_name():
    sc, _ = load_scenario("paper")
    c = sc.controller("dual")
    with pytest.raises(ValueError, match="binds its reference"):
        RealTimeController(c, PERIOD).compiled()
    with pytest.raises(ValueError, match="whole number of dt"):
        plant_function(sc.plant, 1e-3, 3e-4)
    sc, c = None, None
    with pytest.raises(ValueError, match="at least 10 us"):
        run_realtime(None, None, n=2, x0=np.zeros(4), z0=np.zeros(1), period=1e-6, seconds=1.0)
    pin = pytest.importorskip("pinocchio")
    assert pin
    from dualadapt.models.pinocchio_model import PinocchioModel

    pm = PinocchioModel.paper_arm(dynamics="pinocchio")
    rt = RealTimeController(da.dual_adaptive(pm), PERIOD, reference=da.Sinusoid(2))
    with pytest.raises(ValueError, match="call Python.*cannot run without the GIL"):
        rt.compiled()


def test_the_realtime_command_prints_its_figures_and_refuses_what_it_cannot_run():
    runner = CliRunner()
    r = runner.invoke(main, ["realtime", "paper", "--seconds", "0.2", "--controller", "ctc"])
    assert r.exit_code == 0, r.output
    assert "realtime: paper, controller ctc, period 1 ms" in r.output and "200 cycles" in r.output
    for label in ("controller step (compute)", "plant step (the robot)", "wake-up jitter"):
        line = next(x for x in r.output.splitlines() if label in x)
        assert all(k in line for k in ("p50", "p99", "p99.9", "p99.99", "max"))
    assert "deadline misses:" in r.output and "allocations per step: 0;" in r.output
    assert "garbage collections" in r.output
    for args, message in ((["realtime", "paper", "--controller", "pid"], "no controller 'pid' in paper"),
                          (["realtime", "paper", "--period", "0.0013"], "whole number of dt"),
                          (["realtime", "paper", "--period", "1e-7"], "1e-05<=x<=1.0"),
                          (["realtime", "paper-mujoco"], "not MuJoCo's")):
        r = runner.invoke(main, args)
        assert r.exit_code == 2 and message in r.output, (args, r.output)
        assert "Traceback" not in r.output
