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
    report = run_realtime(step, plant, x0=np.concatenate([sc.q0, sc.dq0]), z0=c.initial_state().vector,
                          seconds=T, python_load=True)
    assert report.cycles == samples and report.status == 0 and report.in_c
    assert report.allocations_per_step == 0 and report.collections > 0
    np.testing.assert_array_equal(report.x, x)
    np.testing.assert_array_equal(report.z, z)
    d = report.as_dict()
    assert d["p50_us"] <= d["p99_us"] <= d["p99_9_us"] <= d["p99_99_us"] <= d["max_us"]
    assert ("SCHED_FIFO" in report.note) and (report.fifo == ("refused" not in report.note))


def test_without_a_c_compiler_the_same_steps_run_from_python_and_it_says_so(built):
    sc, c, rt, step, plant = built["paper", "dual"]
    report = run_realtime(step, plant, x0=np.concatenate([sc.q0, sc.dq0]), z0=c.initial_state().vector,
                          seconds=0.05, compiler="/no/such/cc")
    assert not report.in_c and report.cycles == 50 and report.status == 0
    assert "no C compiler: '/no/such/cc' is not on PATH" in report.note and "Python thread" in report.note
    res = da.simulate(sc.plant, c, sc.reference, t_final=0.05, q0=sc.q0, control_period=PERIOD)
    np.testing.assert_array_equal(report.x, np.concatenate([res.q[-1], res.dq[-1]]))


def test_what_a_c_step_cannot_take_is_refused_by_name(built):
    sc, c, rt, step, plant = built["paper", "dual"]
    with pytest.raises(ValueError, match="binds its reference"):
        RealTimeController(c, PERIOD).compiled()
    with pytest.raises(ValueError, match="whole number of dt"):
        plant_function(sc.plant, 1e-3, 3e-4)
    x0, z0 = np.concatenate([sc.q0, sc.dq0]), c.initial_state().vector
    with pytest.raises(ValueError, match="x0 must have the plant's 4 states"):
        run_realtime(step, plant, x0=x0[:3], z0=z0, seconds=0.01)
    with pytest.raises(ValueError, match=f"z0 the controller's {c.n_states}"):
        run_realtime(step, plant, x0=x0, z0=z0[:-1], seconds=0.01)
    with pytest.raises(ValueError, match="the steps do not fit each other"):
        run_realtime(step, plant_function(sc.plant, 2e-3, sc.dt), x0=x0, z0=z0, seconds=0.01)
    with pytest.raises(ValueError, match="less than one period"):
        run_realtime(step, plant, x0=x0, z0=z0, seconds=1e-4)
    with pytest.raises(TypeError, match="takes a controller step"):
        run_realtime(plant, step, x0=x0, z0=z0, seconds=0.01)
    pin = pytest.importorskip("pinocchio")
    assert pin
    from dualadapt.models.pinocchio_model import PinocchioModel

    pm = PinocchioModel.paper_arm(dynamics="pinocchio")
    rt = RealTimeController(da.dual_adaptive(pm), PERIOD, reference=da.Sinusoid(2))
    with pytest.raises(ValueError, match="call Python.*cannot run without the GIL"):
        rt.compiled()


def test_a_plant_with_a_state_and_a_run_that_fails_in_the_loop(tmp_path):
    """LuGre friction's bristles are part of the plant's state the loop advances (the sampled
    simulation's to the bit); a non-finite measurement stops the loop at its first cycle, and a
    state beyond the divergence bound at the cycle that reaches it, each with its code."""
    text = tmp_path / "lugre.toml"
    text.write_text('name = "lugre"\nt_final = 0.2\ndt = 0.0005\n[robot]\nmodel = "two_link"\n'
                    'physical = {m1 = 1.0, l1 = 1.0, lc1 = 0.5, I1 = 0.08333333333333333, me = 3.0, lce = 1.0, '
                    'Ie = 0.4}\n[friction]\nmodel = "lugre"\nsigma0 = 300.0\nsigma1 = 3.0\nsigma2 = 0.5\n'
                    'coulomb = 0.4\nstatic = 0.6\nstribeck_velocity = 0.1\n[initial]\nq = [0.5, 0.5]\n'
                    '[[controllers]]\nname = "sl"\nkind = "slotine_li"\nmodel_scale = 0.7\n')
    sc, _ = load_scenario(str(text))
    c = sc.controller("sl")
    rt = RealTimeController(c, PERIOD, reference=sc.reference, torque_limit=sc.plant.data().torque_limit)
    step, plant = rt.compiled(), plant_function(sc.plant, PERIOD, sc.dt)
    assert plant.meta["nx"] == 6  # q, dq and two bristle states
    from dualadapt.layout import stacked

    x0 = np.concatenate([sc.q0, sc.dq0, stacked(sc.plant.state_specs, "initial")])
    report = run_realtime(step, plant, x0=x0, z0=c.initial_state().vector, seconds=0.2, python_load=False)
    res = da.simulate(sc.plant, c, sc.reference, t_final=0.2, dt=sc.dt, q0=sc.q0, control_period=PERIOD)
    assert report.status == 0 and report.cycles == 200
    np.testing.assert_array_equal(report.x[:4], np.concatenate([res.q[-1], res.dq[-1]]))
    np.testing.assert_array_equal(report.x[4:], res.states[res.plant_states[0]][-1].reshape(-1))
    bad = x0.copy()
    bad[0] = np.nan
    report = run_realtime(step, plant, x0=bad, z0=c.initial_state().vector, seconds=0.05, python_load=False)
    assert report.status == -1 and report.cycles == 0
    report = run_realtime(step, plant, x0=x0, z0=c.initial_state().vector, seconds=0.2, python_load=False,
                          bound=0.6)  # (the simulated |x| passes 0.6 after 82 samples)
    assert report.status == 102 and report.cycles == 82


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


@pytest.mark.parametrize("delay", [0.5, 8.0])
def test_ctrl_c_ends_the_realtime_command_with_130(delay):
    """While it compiles (held until the compiler is done) and while its loop runs (stopped
    after the cycle): exit 130, one line, no traceback."""
    import signal
    import subprocess
    import sys
    import time

    p = subprocess.Popen([sys.executable, "-m", "dualadapt", "realtime", "paper", "--seconds", "60"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    first = p.stderr.readline()  # "compiling the C steps ..."
    t0 = time.perf_counter()
    time.sleep(delay)
    p.send_signal(signal.SIGINT)
    out, err = p.communicate(timeout=120)
    assert "compiling the C steps of paper / dual" in first
    assert p.returncode == 130, out + err
    assert err.strip().splitlines()[-1] == "interrupted" and "Traceback" not in err
    assert time.perf_counter() - t0 < 50  # (not the 60 s the loop was given)
