"""Every measurement of ``dualadapt bench`` (:func:`run_benchmarks`; the list in
:mod:`dualadapt.bench`): the package's runs, warm and cold, and the baselines timed beside them on
the same answer.  Its figures are printed by :mod:`~dualadapt.bench.report`."""

from __future__ import annotations

import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..metrics import compute_metrics
from ..paper import paper_scenario
from ..simulate import simulate
from .dynamics import TARGET as DYNAMICS_TARGET
from .dynamics import dynamics_checks
from .geometry import GEOMETRY_TARGET_US, geometry_step_costs
from .identification import identification_benchmark
from .mujoco import mujoco_benchmarks
from .realtime import realtime_benchmarks
from .reference import (
    TARGET_MACHINE,
    cold_snippet,
    reference_arguments,
    reference_ctc_loop,
    reference_dual_arguments,
    reference_dual_loop,
)

__all__ = ["run_benchmarks", "Row"]


@dataclass
class Row:
    name: str
    controller: str
    seconds: float
    rms_error_second_half: list[float]
    note: str = ""
    extra: dict = field(default_factory=dict)


def _timed(fn, repeat: int):
    times = []
    out = None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return times, out


def _numpy_loop(scenario, name: str, t_final: float):
    """Plain RK4 over the public, per-call API: what a user would write without the simulator."""
    c = scenario.controller(name)
    plant, ref = scenario.plant, scenario.reference
    n, layout = c.n_joints, c.state_layout
    dt = scenario.dt
    steps = int(round(t_final / dt))

    def rhs(t, x):
        q, dq = x[:n], x[n:2 * n]
        out = c.output(q, dq, x[2 * n:], *ref(t))
        ddq = plant.model.forward_dynamics(q, dq, out.tau, friction=plant.friction)
        return np.concatenate([dq, ddq, out.state_derivative.vector])

    x = np.concatenate([scenario.q0, scenario.dq0, c.initial_state().vector])
    assert layout.size == x.shape[0] - 2 * n
    t_arr = np.arange(steps + 1) * dt
    e = np.empty((steps + 1, n))
    for k in range(steps + 1):
        t = t_arr[k]
        e[k] = x[:n] - ref(t)[0]
        if k == steps:
            break
        k1 = rhs(t, x)
        k2 = rhs(t + dt / 2, x + dt / 2 * k1)
        k3 = rhs(t + dt / 2, x + dt / 2 * k2)
        k4 = rhs(t + dt, x + dt * k3)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return _second_half_rms(t_arr, e)


def _second_half_rms(t, e):
    half = t >= t[-1] / 2
    return [float(np.sqrt(np.trapezoid(e[half, i] ** 2, t[half]) / (t[half][-1] - t[half][0])))
            for i in range(e.shape[1])]


def _solve_ivp(scenario, name: str):
    from scipy.integrate import solve_ivp

    from .._jit import instantiate
    from ..controllers.law import LawWork
    from ..layout import stacked
    from ..plant import PlantWork
    from ..simulate import closed_loop_rhs, loop_bindings

    c = scenario.controller(name)
    plant, ref = scenario.plant, scenario.reference
    n = c.n_joints
    f = instantiate(closed_loop_rhs, loop_bindings(plant, c, ref), True)
    work = LawWork.allocate(n, c.scratch_size)
    pwork = PlantWork.allocate(n, sum(s.size for s in plant.state_specs))
    pdata = plant.data()

    def rhs(t, x):
        dx = np.empty_like(x)
        f(t, True, np.ascontiguousarray(x), dx, pdata, ref.data, c.law, work, pwork)
        return dx

    zp0 = stacked(plant.state_specs, "initial")
    x0 = np.concatenate([scenario.q0, scenario.dq0, zp0, c.initial_state().vector])
    t_eval = np.arange(int(round(scenario.t_final / scenario.dt)) + 1) * scenario.dt
    rhs(0.0, x0)  # compile outside the timing

    def go():
        return solve_ivp(rhs, (0.0, scenario.t_final), x0, method="RK45", t_eval=t_eval, rtol=1e-8, atol=1e-10)

    return go, t_eval, ref


_COLD_SNIPPET = """
import time
t0 = time.perf_counter()
import dualadapt as da
t1 = time.perf_counter()
da.paper_scenario(controllers=("dual",)).simulate("dual")
t2 = time.perf_counter()
print(t1 - t0, t2 - t0)
"""


def _step_cost(sc, c, steps: int = 20000) -> dict:
    """Median cost of RealTimeController.step, and of the compiled law alone, in microseconds."""
    from ..realtime import RealTimeController

    rt = RealTimeController(c, 1e-3, reference=sc.reference, torque_limit=200.0)
    state = rt.initial_state()
    q, dq = np.array([0.5, 0.5]), np.zeros(2)
    rt.step(0.0, q, dq, state)
    per = []
    for r in range(5):  # (time runs forward from one round to the next, as in one control loop)
        t0 = time.perf_counter()
        for k in range(steps):
            out = rt.step((r * steps + k) * 1e-3, q, dq, state)
        per.append((time.perf_counter() - t0) / steps * 1e6)
    assert np.all(np.isfinite(out.tau))
    result = {"two_link_dual": statistics.median(per)}
    try:  # the Panda, where the robots extra is installed
        from ..models.pinocchio_model import PinocchioModel
        from ..trajectories import Sinusoid

        fingers = ("panda_finger_joint1", "panda_finger_joint2")
        pandas = {"": PinocchioModel.from_example_robot("panda", locked_joints=fingers),
                  "_callbacks": PinocchioModel.from_example_robot("panda", locked_joints=fingers, dynamics="pinocchio")}
    except ImportError:
        return result
    q0 = np.array([0.0, -0.3, 0.0, -2.0, 0.0, 1.8, 0.8])
    from ..controllers import dual_adaptive
    from ..fuzzy import FuzzyBasis

    for suffix, panda in pandas.items():  # the compiled dynamics, and Pinocchio's callbacks beside them
        rt = RealTimeController(dual_adaptive(panda.with_params(0.8 * panda.params),
                                              basis=FuzzyBasis.spread(7, 5, 1.0)),
                                1e-3, reference=Sinusoid(7, amplitude=0.1, offset=q0))
        state = rt.initial_state()
        rt.step(0.0, q0, np.zeros(7), state)
        best = float("inf")
        for r in range(3):
            t0 = time.perf_counter()
            for k in range(1 + 2000 * r, 2001 + 2000 * r):  # (time only goes forward)
                rt.step(k * 1e-3, q0, np.zeros(7), state)
            best = min(best, (time.perf_counter() - t0) / 2000 * 1e6)
        result[f"panda_dual{suffix}"] = best
        result[f"panda_law{suffix}"] = _compiled_law_cost(rt.controller, q0)
    # the callback path's regressor: its own Pinocchio calls, as the law makes them (two
    # joint-torque-regressor calls and their difference, regressor_halves)
    py = pandas["_callbacks"]._py
    Y, v = np.empty((7, py.p)), np.full(7, 0.1)
    t0 = time.perf_counter()
    for _ in range(2000):
        py.regressor_halves(q0, v, v, v, Y)
    result["panda_regressor_calls"] = (time.perf_counter() - t0) / 2000 * 1e6
    return result


def _compiled_law_cost(controller, q0, evaluations: int = 4000) -> float:
    """Microseconds per evaluation of the compiled law (regressor included) called from compiled
    code, as the closed loop calls it: no Python-side checks or argument unboxing per call."""
    from .._jit import JIT_OPTIONS, njit
    from ..controllers.law import LawWork

    law = controller.step_function()
    n = controller.n_joints
    q0_first = float(q0[0])

    def drive(count, q, dq, z, qd, dqd, ddqd, L, W, limit, tau, dz, s, fh):  # (law, q0_first: closure)
        for k in range(count):
            q[0] = q0_first + 1e-6 * k  # a new state every call
            law(q, dq, z, qd, dqd, ddqd, L, W, limit, tau, dz, s, fh)

    fn = njit(drive, **dict(JIT_OPTIONS, cache=False))
    args = (np.array(q0, dtype=float), np.full(n, 0.1), controller.initial_state().vector.copy(),
            np.array(q0, dtype=float), np.zeros(n), np.zeros(n), controller.law,
            LawWork.allocate(n, controller.scratch_size), np.full(n, np.inf), np.empty(n),
            np.empty(controller.n_states), np.empty(n), np.empty(n))
    fn(10, *args)
    t0 = time.perf_counter()
    fn(evaluations, *args)
    cost = (time.perf_counter() - t0) / evaluations * 1e6
    controller.model.raise_kernel_error()
    return cost


def _cold(cache_dir: str, snippet: str = _COLD_SNIPPET) -> tuple[float, float, float]:
    """The three figures ``snippet`` prints in a fresh interpreter using ``cache_dir``; for the
    package's: (import, first call incl. import, process wall)."""
    env = dict(os.environ, NUMBA_CACHE_DIR=cache_dir)
    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, "-c", snippet], env=env, check=True, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    values = [float(v) for v in out.stdout.split()]
    return values[0], values[1], values[2] if len(values) > 2 else wall


def _reference_warm(sc, repeat: int, rows: list) -> dict:
    """The calibration loop, warm (median of ``repeat``), and its error against the package's
    computed-torque row (the same closed loop: the same answer to round-off)."""
    args = reference_arguments(sc)
    reference_ctc_loop(*args)  # compile
    times, q = _timed(lambda: reference_ctc_loop(*args), repeat)
    t = np.arange(q.shape[0]) * sc.dt
    err = _second_half_rms(t, q - np.sin(t)[:, None])
    ctc = next(r for r in rows if r.name == "compiled" and r.controller == "ctc")
    rows.append(Row("reference", "ctc", statistics.median(times), err,
                    note="hand-written numba loop (3.4 ms where the targets were set)"))
    return {"warm_s": statistics.median(times), "target_machine": dict(TARGET_MACHINE),
            "max_rel_error_vs_compiled_ctc": max(abs(a - b) / abs(b) for a, b in zip(err, ctc.rms_error_second_half))}


def _fused_dual(sc, repeat: int, rows: list) -> dict:
    """The hand-written fused dual loop against the package's dual run, timed alternately (best
    of ``repeat`` each), and how far their recorded states lie apart."""
    args = reference_dual_arguments(sc)
    rec = reference_dual_loop(*args)  # compile
    fused, package = [], []
    res = None
    for _ in range(repeat):
        t0 = time.perf_counter()
        rec = reference_dual_loop(*args)
        fused.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        res = sc.simulate("dual")
        package.append(time.perf_counter() - t0)
    x = np.column_stack([res.q, res.dq, res.a_hat, res.theta.reshape(res.t.shape[0], -1)])
    t = np.arange(rec.shape[0]) * sc.dt
    rows.append(Row("fused", "dual", min(fused), _second_half_rms(t, rec[:, :2] - np.sin(t)[:, None]),
                    note=f"hand-written dual loop, min of {repeat}; the package's min {min(package) * 1e3:.1f} ms"))
    return {"fused_min_s": min(fused), "package_min_s": min(package), "ratio": min(package) / min(fused),
            "max_abs_state_difference": float(np.abs(rec[:, :x.shape[1]] - x).max())}


def _panda_rows(repeat: int = 3) -> list:
    """The `panda` scenario (7 joints), where the robots extra is installed: each controller's
    20 s run on the compiled dynamics (row ``panda``) and through Pinocchio's callbacks (row
    ``panda-callbacks``), the two alternated ``repeat`` times, the best of each."""
    try:
        import pinocchio  # noqa: F401
    except ImportError:
        return []
    from ..config import load_scenario

    paths = {"panda": load_scenario("panda")[0],
             "panda-callbacks": load_scenario("panda", ['robot.dynamics="pinocchio"'])[0]}
    rows = []
    for c in paths["panda"].controllers:
        best, errors = {}, {}
        for sc in paths.values():
            sc.simulate(c.name, t_final=sc.dt)  # compile or load from the cache, outside the timing
        for _ in range(repeat):
            for name, sc in paths.items():
                t0 = time.perf_counter()
                res = sc.simulate(c.name)
                best[name] = min(best.get(name, float("inf")), time.perf_counter() - t0)
                errors[name] = [j.rms_error_second_half for j in compute_metrics(res).joints][:2]
        for name in paths:
            rows.append(Row(name, c.name, best[name], errors[name],
                            note=f"7 joints, 20 s, {'compiled dynamics' if name == 'panda' else 'Pinocchio callbacks'}"
                                 f", best of {repeat}; errors of joints 1-2 shown",
                            extra={"callbacks_over_compiled": best["panda-callbacks"] / best["panda"]}
                            if name == "panda-callbacks" else {}))
    return rows


def _montecarlo(samples: int, rounds: int = 3) -> dict:
    """``samples`` Monte-Carlo samples of the paper (dual and ctc) on 1 and on 2 workers, the two
    alternated ``rounds`` times (the best of each, so that a busy moment of the machine does not
    pass for the pool's cost), with the machine's load beside them; and a sample's own cost against
    that of its simulations alone (the per-sample overhead: scenario, table row, metrics)."""
    from ..config import build, load_scenario, validate
    from ..studies import montecarlo as mc

    _, doc = load_scenario("paper")
    doc["controllers"] = [c for c in doc["controllers"] if c["name"] in ("dual", "ctc")]
    spec = mc.make_spec(doc, seed=0, n=samples, perturb=doc["montecarlo"]["perturb"])
    mc.keep_freed_memory()  # as the command line does: the one-worker runs happen in this process
    best = {1: math.inf, 2: math.inf}
    loads = []
    for _ in range(rounds):
        for workers in (1, 2):
            loads.append(os.getloadavg()[0])
            with tempfile.TemporaryDirectory(prefix="dualadapt-bench-mc-") as d:
                t0 = time.perf_counter()
                mc.run_study(spec, Path(d) / "study", workers=workers)
                best[workers] = min(best[workers], time.perf_counter() - t0)
    # a sample against its simulations alone, alternated sample by sample, in this process
    sj = mc._spec_json(spec)
    whole, sims = [], []
    for i in range(min(samples, 40)):
        t0 = time.perf_counter()
        mc.run_sample(sj, i)
        whole.append(time.perf_counter() - t0)
        sc = build(validate(spec.sample_document(i)[0]))
        t0 = time.perf_counter()
        for c in sc.controllers:
            sc.simulate(c.name, record_every=sc.n_steps)
        sims.append(time.perf_counter() - t0)
    overhead = statistics.median(whole) / statistics.median(sims) - 1.0
    return {"samples": samples, "simulations": 2 * samples, "seconds": best, "rounds": rounds,
            "load_1min": [min(loads), max(loads)],
            "projected_1000_samples_s": {w: t * 1000 / samples for w, t in best.items()},
            "speedup_2_workers": best[1] / best[2], "sample_overhead": overhead,
            "sample_s": statistics.median(whole), "sample_simulations_s": statistics.median(sims)}


def _studies() -> dict:
    """The long commands end to end in fresh processes: ``dualadapt study learning`` with an empty
    compilation cache (a first run) and again with the cache that run filled, ``dualadapt
    tune paper --controller dual --trials 200`` (with the cache filled: its loop is the paper's),
    and with the robots extra ``dualadapt study learning --robot panda``."""
    out = {}
    with tempfile.TemporaryDirectory(prefix="dualadapt-bench-studies-") as d:
        env = dict(os.environ, NUMBA_CACHE_DIR=str(Path(d) / "cache"))
        commands = {
            "learning_empty_cache_s": ["study", "learning", "--out", str(Path(d) / "learning-1")],
            "learning_warm_cache_s": ["study", "learning", "--out", str(Path(d) / "learning-2")],
            "tune_200_trials_s": ["tune", "paper", "--controller", "dual", "--trials", "200", "--out",
                                  str(Path(d) / "tune")],
        }
        try:
            import pinocchio  # noqa: F401

            commands["panda_learning_s"] = ["study", "learning", "--robot", "panda", "--out",
                                            str(Path(d) / "learning-panda")]
        except ImportError:
            pass
        for key, args in commands.items():
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-m", "dualadapt", *args], env=env, check=True, capture_output=True)
            out[key] = time.perf_counter() - t0
    return out


def run_benchmarks(*, repeat: int = 7, numpy_seconds: float = 2.0, cold: bool = True, mc_samples: int = 0,
                   studies: bool = False, mujoco: bool = True, dynamics_states: int = 10000,
                   realtime_seconds: float = 60.0, identification: bool = True, gaz_log=None,
                   geometry: bool = True) -> dict:
    """Run every benchmark; returns a JSON-ready dict (see :func:`format_report`).
    ``dynamics_states``: random states of the compiled dynamics' check against Pinocchio, per
    robot (0 skips it); ``realtime_seconds``: each real-time harness run (0 skips them);
    ``identification``: ``dualadapt identify`` and ``replay`` on a simulated log, and on
    ``gaz_log`` (the real Panda log, converted) where given; ``geometry``: the Panda's step for
    each adaptive law (:mod:`dualadapt.bench.geometry`)."""
    sc = paper_scenario()
    rows: list[Row] = []
    warm = {}
    for c in sc.controllers:
        sc.simulate(c.name)  # compile / load from cache
        times, res = _timed(lambda: sc.simulate(c.name), repeat)
        m = compute_metrics(res)
        warm[c.name] = times
        rows.append(Row("compiled", c.name, statistics.median(times),
                        [j.rms_error_second_half for j in m.joints],
                        note=f"min {min(times) * 1e3:.1f} ms of {repeat}",
                        extra={"min_s": min(times), "times_s": times}))
    base = statistics.median(warm["dual"])
    reference = _reference_warm(sc, repeat, rows)
    fused = _fused_dual(sc, repeat, rows)

    # plain NumPy loop: a shorter horizon, scaled (it is linear in the number of steps)
    t_np = min(numpy_seconds, sc.t_final)
    _numpy_loop(sc, "dual", 10 * sc.dt)  # load the per-call kernels first: a one-off cost, not scaled
    t0 = time.perf_counter()
    _numpy_loop(sc, "dual", t_np)
    np_time = (time.perf_counter() - t0) * sc.t_final / t_np
    if t_np == sc.t_final:
        err = _numpy_loop(sc, "dual", t_np)
        note = "full horizon"
    else:
        err = [float("nan")] * 2
        note = f"{t_np:g} s simulated, scaled x{sc.t_final / t_np:g}"
    rows.append(Row("numpy-loop", "dual", np_time, err, note=note))

    go, t_eval, ref = _solve_ivp(sc, "dual")
    times, sol = _timed(go, max(1, repeat // 3))
    n = 2
    e = sol.y[:n].T - np.array([ref(t)[0] for t in t_eval])
    rows.append(Row("solve_ivp", "dual", statistics.median(times), _second_half_rms(t_eval, e),
                    note=f"RK45 rtol 1e-8, {sol.nfev} evaluations"))

    # the sampled-data loop (1 kHz controller, plant at 0.5 ms) and the real-time step API
    c = sc.controller("dual")
    sampled = lambda: simulate(sc.plant, c, sc.reference, t_final=sc.t_final, dt=5e-4, q0=sc.q0,  # noqa: E731
                               control_period=1e-3)
    sampled()
    times, res = _timed(sampled, repeat)
    rows.append(Row("sampled", "dual", statistics.median(times),
                    [j.rms_error_second_half for j in compute_metrics(res).joints],
                    note="1 kHz control, plant RK4 at 0.5 ms"))
    step_us = _step_cost(sc, c)
    geometry_info = geometry_step_costs() if geometry else None

    mc_info = _montecarlo(mc_samples) if mc_samples else None
    studies_info = _studies() if studies else None
    rows += _panda_rows(repeat=max(1, min(3, repeat)))
    dynamics_info = dynamics_checks(dynamics_states) if dynamics_states else None
    realtime_info = realtime_benchmarks(realtime_seconds) if realtime_seconds else None
    mujoco_info = mujoco_benchmarks(repeat=max(1, min(5, repeat))) if mujoco else None
    identification_info = identification_benchmark(gaz_log) if identification else None

    cold_info = None
    if cold:
        with tempfile.TemporaryDirectory(prefix="dualadapt-bench-cache-") as d:
            first = _cold(d)
            second = _cold(d)
            ref_cold = _cold(d, snippet=cold_snippet)
        cold_info = {
            "empty_cache": {"import_s": first[0], "first_call_s": first[1], "process_s": first[2]},
            "warm_cache": {"import_s": second[0], "first_call_s": second[1], "process_s": second[2]},
        }
        reference.update(import_s=ref_cold[0], first_call_s=ref_cold[1], compile_s=ref_cold[2])
    return {
        "scenario": "paper (20 s, dt = 1 ms, RK4)",
        "machine": {"python": sys.version.split()[0], "cpu_count": os.cpu_count()},
        "baseline": "compiled dual, median",
        "baseline_s": base,
        "rows": [
            {**r.__dict__, "ratio_to_baseline": r.seconds / base} for r in rows
        ],
        "cold": cold_info,
        "step_api_us": step_us,
        "geometry_step_us": geometry_info,
        "montecarlo": mc_info,
        "studies": studies_info,
        "mujoco": mujoco_info,
        "dynamics_check": dynamics_info,
        "realtime": realtime_info,
        "identification": identification_info,
        "targets": {"warm_dual_s": 0.020, "cold_first_call_s": 3.0, "step_api_us": 20.0, "panda_step_api_us": 8.0,
                    "panda_run_s": {"dual": 0.4, "ctc": 0.25}, "dynamics_check_rel": DYNAMICS_TARGET,
                    "montecarlo_1000_samples_2_workers_s": 30.0, "montecarlo_speedup_2_workers": 1.8,
                    "montecarlo_sample_overhead": 0.10, "learning_study_s": 120.0,
                    "tune_200_trials_s": 60.0, "panda_learning_s": 600.0,
                    "natural_over_euclidean_step_us": GEOMETRY_TARGET_US},
        "reference": reference,
        "fused_dual": fused,
    }
