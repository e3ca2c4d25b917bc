"""Benchmarks: the paper's closed loop against baselines measured in the same run.

``dualadapt bench`` (or ``python -m dualadapt.bench``) prints, for the paper's scenario (20 s at
dt = 1 ms, RK4, four closed-loop evaluations a step):

* ``compiled``: :func:`dualadapt.simulate` once warm (median and minimum of ``--repeat`` runs),
  for every built-in controller;
* ``numpy-loop``: the same RK4 written as a plain Python/NumPy loop over the public API
  (``Controller.output`` and ``RobotModel.forward_dynamics``), the way one would write it first;
* ``solve_ivp``: SciPy's adaptive RK45 (rtol 1e-8, atol 1e-10) on the same compiled closed-loop
  right-hand side, called from Python;
* ``sampled``: the dual controller as a 1 kHz digital controller (plant RK4 at 0.5 ms);
* ``step API``: the cost of one :meth:`RealTimeController.step` (validation included);
* ``montecarlo``: ``--montecarlo N`` samples of the paper's Monte-Carlo study (dual and computed
  torque) on one and on two worker processes, and the time that projects to 1000 samples;
* ``panda``: the built-in 7-joint Panda scenario, one 20 s run per controller (robots extra);
* ``mujoco``: ``paper-mujoco`` and ``panda-mujoco``, one 20 s run per controller beside MuJoCo
  stepping the same plant alone (:mod:`dualadapt.bench_mujoco`; mujoco extra);
* ``cold``: a fresh process with an empty compilation cache (import plus compilation plus one
  run) and a second fresh process that finds the cache;
* ``reference``: the calibration loop (computed torque on the paper's arm written out by hand
  for numba, :mod:`dualadapt.bench_reference`), warm and compiled in a fresh process: the
  targets were set on a machine where it ran in 3.4 ms and compiled in 2.8 s, so its time here
  scales those targets to this machine;
* ``fused dual``: the paper's dual law and its plant written out by hand as one numba loop doing
  the package loop's work (:func:`dualadapt.bench_reference.reference_dual_loop`): what the
  package's generic loop costs over hand-written code, on the same answer;
* ``--baseline DIR``: the warm runs, the step API, the Panda run and the cold first
  ``dualadapt run paper`` of this checkout and of another one (a git worktree of an earlier
  commit), in fresh processes, alternated: the ratios say what a change cost or gained.

Every baseline's second-half RMS tracking error is printed next to its time, so the speed-up is
shown on the same answer.  Timings are of this machine at this moment: compare ratios, not
absolute figures, across machines.
"""

from __future__ import annotations

import json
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

from . import bench_mujoco, bench_reference
from .metrics import compute_metrics
from .paper import paper_scenario
from .simulate import simulate

__all__ = ["run_benchmarks", "format_report", "compare_checkouts", "format_comparison", "check_checkout",
           "check_json_path", "write_json", "main"]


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

    from ._jit import instantiate
    from .controllers.law import LawWork
    from .layout import stacked
    from .plant import PlantWork
    from .simulate import closed_loop_rhs, loop_bindings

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
    from .realtime import RealTimeController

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
        from .models.pinocchio_model import PinocchioModel
        from .trajectories import Sinusoid

        panda = PinocchioModel.from_example_robot("panda", locked_joints=("panda_finger_joint1", "panda_finger_joint2"))
    except ImportError:
        return result
    q0 = np.array([0.0, -0.3, 0.0, -2.0, 0.0, 1.8, 0.8])
    from .controllers import dual_adaptive
    from .fuzzy import FuzzyBasis

    rt = RealTimeController(dual_adaptive(panda.with_params(0.8 * panda.params), basis=FuzzyBasis.spread(7, 5, 1.0)),
                            1e-3, reference=Sinusoid(7, amplitude=0.1, offset=q0))
    state = rt.initial_state()
    rt.step(0.0, q0, np.zeros(7), state)
    t0 = time.perf_counter()
    for k in range(2000):
        rt.step(k * 1e-3, q0, np.zeros(7), state)
    result["panda_dual"] = (time.perf_counter() - t0) / 2000 * 1e6
    # what the Panda target allows on top of: the regressor's own Pinocchio calls, as the law makes
    # them (two joint-torque-regressor calls and their difference, regressor_halves)
    Y, v = np.empty((7, panda._py.p)), np.full(7, 0.1)
    t0 = time.perf_counter()
    for _ in range(2000):
        panda._py.regressor_halves(q0, v, v, v, Y)
    result["panda_regressor_calls"] = (time.perf_counter() - t0) / 2000 * 1e6
    result["panda_law"] = _compiled_law_cost(rt.controller, q0)
    return result


def _compiled_law_cost(controller, q0, evaluations: int = 4000) -> float:
    """Microseconds per evaluation of the compiled law (regressor included) called from compiled
    code, as the closed loop calls it: no Python-side checks or argument unboxing per call."""
    from ._jit import JIT_OPTIONS, njit
    from .controllers.law import LawWork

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
    args = bench_reference.reference_arguments(sc)
    bench_reference.reference_ctc_loop(*args)  # compile
    times, q = _timed(lambda: bench_reference.reference_ctc_loop(*args), repeat)
    t = np.arange(q.shape[0]) * sc.dt
    err = _second_half_rms(t, q - np.sin(t)[:, None])
    ctc = next(r for r in rows if r.name == "compiled" and r.controller == "ctc")
    rows.append(Row("reference", "ctc", statistics.median(times), err,
                    note="hand-written numba loop (3.4 ms where the targets were set)"))
    return {"warm_s": statistics.median(times), "target_machine": dict(bench_reference.TARGET_MACHINE),
            "max_rel_error_vs_compiled_ctc": max(abs(a - b) / abs(b) for a, b in zip(err, ctc.rms_error_second_half))}


def _fused_dual(sc, repeat: int, rows: list) -> dict:
    """The hand-written fused dual loop against the package's dual run, timed alternately (best
    of ``repeat`` each), and how far their recorded states lie apart."""
    args = bench_reference.reference_dual_arguments(sc)
    rec = bench_reference.reference_dual_loop(*args)  # compile
    fused, package = [], []
    res = None
    for _ in range(repeat):
        t0 = time.perf_counter()
        rec = bench_reference.reference_dual_loop(*args)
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


def _panda_rows(base: float) -> list:
    """The `panda` scenario (7 joints, Pinocchio), where the robots extra is installed."""
    try:
        import pinocchio  # noqa: F401
    except ImportError:
        return []
    from .config import load_scenario

    sc, _ = load_scenario("panda")
    rows = []
    for c in sc.controllers:
        sc.simulate(c.name, t_final=sc.dt)  # compile or load from the cache, outside the timing
        t0 = time.perf_counter()
        res = sc.simulate(c.name)
        m = compute_metrics(res)
        rows.append(Row("panda", c.name, time.perf_counter() - t0, [j.rms_error_second_half for j in m.joints][:2],
                        note="7 joints, 20 s; errors of joints 1-2 shown"))
    return rows


def _montecarlo(samples: int) -> dict:
    """``samples`` Monte-Carlo samples of the paper (dual and ctc) on 1 and on 2 workers."""
    from .config import load_scenario
    from .studies import montecarlo as mc

    _, doc = load_scenario("paper")
    doc["controllers"] = [c for c in doc["controllers"] if c["name"] in ("dual", "ctc")]
    spec = mc.make_spec(doc, seed=0, n=samples, perturb=doc["montecarlo"]["perturb"])
    mc.keep_freed_memory()  # as the command line does: the one-worker runs happen in this process
    out = {}
    for workers in (1, 2):
        with tempfile.TemporaryDirectory(prefix="dualadapt-bench-mc-") as d:
            t0 = time.perf_counter()
            mc.run_study(spec, Path(d) / "study", workers=workers)
            out[workers] = time.perf_counter() - t0
    return {"samples": samples, "simulations": 2 * samples, "seconds": out,
            "projected_1000_samples_s": {w: t * 1000 / samples for w, t in out.items()},
            "speedup_2_workers": out[1] / out[2]}


def _studies() -> dict:
    """The long commands end to end in fresh processes: ``dualadapt study learning`` with an empty
    compilation cache (a first run) and again with the cache that run filled, and ``dualadapt
    tune paper --controller dual --trials 200`` (with the cache filled: its loop is the paper's)."""
    out = {}
    with tempfile.TemporaryDirectory(prefix="dualadapt-bench-studies-") as d:
        env = dict(os.environ, NUMBA_CACHE_DIR=str(Path(d) / "cache"))
        commands = {
            "learning_empty_cache_s": ["study", "learning", "--out", str(Path(d) / "learning-1")],
            "learning_warm_cache_s": ["study", "learning", "--out", str(Path(d) / "learning-2")],
            "tune_200_trials_s": ["tune", "paper", "--controller", "dual", "--trials", "200", "--out",
                                  str(Path(d) / "tune")],
        }
        for key, args in commands.items():
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-m", "dualadapt", *args], env=env, check=True, capture_output=True)
            out[key] = time.perf_counter() - t0
    return out


# (written out, not imported from this module: it runs against the other checkout's API too)
_AB_SNIPPET = """
import json, statistics, sys, time
import numpy as np
import dualadapt as da
from dualadapt.config import load_scenario

out = {}
sc = da.paper_scenario()
for c in sc.controllers:
    sc.simulate(c.name)
    ts = []
    for _ in range(REPEAT):
        t0 = time.perf_counter()
        sc.simulate(c.name)
        ts.append(time.perf_counter() - t0)
    out["warm_" + c.name] = min(ts)
rt = da.RealTimeController(sc.controller("dual"), 1e-3, reference=sc.reference, torque_limit=200.0)
state = rt.initial_state()
q, dq = np.array([0.5, 0.5]), np.zeros(2)
rt.step(0.0, q, dq, state)
per = []
for r in range(5):
    t0 = time.perf_counter()
    for k in range(20000):
        rt.step((r * 20000 + k) * 1e-3, q, dq, state)
    per.append((time.perf_counter() - t0) / 20000)
out["step_api_two_link_dual"] = statistics.median(per)
if PANDA:
    p, _ = load_scenario("panda")
    p.simulate("dual", t_final=p.dt)
    ts = []
    for _ in range(3):
        t0 = time.perf_counter()
        p.simulate("dual")
        ts.append(time.perf_counter() - t0)
    out["panda_dual"] = min(ts)
print(json.dumps(out))
"""

#: what the comparison with another checkout measures, and how each is reported
_AB_ROWS = (("warm_dual", "warm paper run, dual", 1e3, "ms"),
            ("warm_slotine_li", "warm paper run, slotine_li", 1e3, "ms"),
            ("warm_fuzzy", "warm paper run, fuzzy", 1e3, "ms"), ("warm_ctc", "warm paper run, ctc", 1e3, "ms"),
            ("step_api_two_link_dual", "step API, two-link dual", 1e6, "us"),
            ("panda_dual", "panda 20 s run, dual", 1.0, "s"),
            ("cold_run_paper", "cold `dualadapt run paper`", 1.0, "s"))


def _this_checkout() -> Path:
    """The source checkout this package runs from, or ValueError (an installed copy)."""
    root = Path(__file__).resolve().parents[2]
    if not (root / "src" / "dualadapt" / "__init__.py").is_file():
        raise ValueError("--baseline compares two source checkouts, and this dualadapt is not run from one "
                         "(install it with pip install -e from a clone)")
    return root


def check_checkout(path) -> Path:
    """``path`` as the root of a dualadapt source checkout (``src/dualadapt`` in it), or
    ValueError saying what is missing (also when this package is not run from a checkout)."""
    _this_checkout()
    root = Path(path)
    if not (root / "src" / "dualadapt" / "__init__.py").is_file():
        raise ValueError(f"--baseline: {root} is not a dualadapt checkout (no src/dualadapt/__init__.py); "
                         "make one with: git worktree add ../baseline <commit>")
    return root.resolve()


def _checkout_label(root: Path) -> str:
    try:
        out = subprocess.run(["git", "-C", str(root), "log", "-1", "--format=%h %s"], capture_output=True,
                             text=True, check=True, timeout=30)
        return out.stdout.strip()[:72]
    except (OSError, subprocess.SubprocessError):
        return str(root)


def _in_checkout(src: Path, args: list, env: dict | None = None) -> str:
    env = dict(os.environ if env is None else env, PYTHONPATH=str(src))
    out = subprocess.run([sys.executable, *args], env=env, check=True, capture_output=True, text=True)
    return out.stdout


def compare_checkouts(baseline, *, rounds: int = 3, repeat: int = 7, cold: bool = True, panda: bool = True) -> dict:
    """The same measurements of this checkout and of ``baseline`` (another checkout, e.g. a git
    worktree of an earlier commit), each in fresh processes, the two alternated ``rounds``
    times; the best of each.  Returns ``{"baseline": label, "this": label, "rows": {key:
    {"baseline": s, "this": s, "ratio": this / baseline}}}``."""
    base_root = check_checkout(baseline)
    this_root = _this_checkout()
    try:
        import pinocchio  # noqa: F401
    except ImportError:
        panda = False
    snippet = _AB_SNIPPET.replace("REPEAT", str(int(repeat))).replace("PANDA", str(bool(panda)))
    best: dict = {"baseline": {}, "this": {}}
    with tempfile.TemporaryDirectory(prefix="dualadapt-bench-ab-") as tmp:
        for r in range(rounds):
            for side, root in (("baseline", base_root), ("this", this_root)):
                src = root / "src"
                # each side's own compilation cache: loaded, not compiled, in the timed processes
                env = dict(os.environ, NUMBA_CACHE_DIR=str(Path(tmp) / f"cache-{side}"))
                values = json.loads(_in_checkout(src, ["-c", snippet], env).strip().splitlines()[-1])
                if cold:
                    cache = Path(tmp) / f"cold-{side}-{r}"
                    t0 = time.perf_counter()
                    _in_checkout(src, ["-m", "dualadapt", "run", "paper", "--quiet", "--out", str(cache / "run")],
                                 dict(os.environ, NUMBA_CACHE_DIR=str(cache / "numba")))
                    values["cold_run_paper"] = time.perf_counter() - t0
                for k, v in values.items():
                    best[side][k] = min(v, best[side].get(k, math.inf))
    rows = {k: {"baseline": best["baseline"][k], "this": best["this"][k],
                "ratio": best["this"][k] / best["baseline"][k]}
            for k, *_ in _AB_ROWS if k in best["baseline"] and k in best["this"]}
    return {"baseline": _checkout_label(base_root), "this": _checkout_label(this_root), "rounds": rounds, "rows": rows}


def format_comparison(ab: dict) -> str:
    """The comparison of two checkouts as text."""
    lines = [f"this checkout ({ab['this']}) against {ab['baseline']}: best of {ab['rounds']} fresh processes each, "
             "alternated", f"  {'measurement':<30} {'baseline':>11} {'this':>11} {'this/baseline':>14}"]
    for key, label, scale, unit in _AB_ROWS:
        if key in ab["rows"]:
            r = ab["rows"][key]
            lines.append(f"  {label:<30} {r['baseline'] * scale:>8.2f} {unit:<2} {r['this'] * scale:>8.2f} {unit:<2} "
                         f"{r['ratio']:>13.3f}x")
    return "\n".join(lines)


def run_benchmarks(*, repeat: int = 7, numpy_seconds: float = 2.0, cold: bool = True, mc_samples: int = 0,
                   studies: bool = False, mujoco: bool = True) -> dict:
    """Run every benchmark; returns a JSON-ready dict (see :func:`format_report`)."""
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

    mc_info = _montecarlo(mc_samples) if mc_samples else None
    studies_info = _studies() if studies else None
    rows += _panda_rows(base)
    mujoco_info = bench_mujoco.mujoco_benchmarks(repeat=max(1, min(5, repeat))) if mujoco else None

    cold_info = None
    if cold:
        with tempfile.TemporaryDirectory(prefix="dualadapt-bench-cache-") as d:
            first = _cold(d)
            second = _cold(d)
            ref_cold = _cold(d, snippet=bench_reference.cold_snippet)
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
        "montecarlo": mc_info,
        "studies": studies_info,
        "mujoco": mujoco_info,
        "targets": {"warm_dual_s": 0.020, "cold_first_call_s": 3.0, "step_api_us": 20.0, "panda_run_s": 3.0,
                    "montecarlo_1000_samples_2_workers_s": 30.0, "learning_study_s": 120.0,
                    "tune_200_trials_s": 60.0},
        "reference": reference,
        "fused_dual": fused,
    }


def format_report(data: dict) -> str:
    """The benchmark table as text."""
    lines = [f"dualadapt benchmark: {data['scenario']}  (python {data['machine']['python']}, "
             f"{data['machine']['cpu_count']} cpus)", ""]
    lines.append(f"{'path':<12} {'controller':<11} {'time':>10} {'x compiled dual':>16}  "
                 f"{'RMS e, 2nd half (j1, j2)':<28} note")
    for r in data["rows"]:
        e = ", ".join("-" if not np.isfinite(v) else f"{v:.3e}" for v in r["rms_error_second_half"])
        lines.append(f"{r['name']:<12} {r['controller']:<11} {r['seconds'] * 1e3:>8.1f}ms "
                     f"{r['ratio_to_baseline']:>16.2f}  {e:<28} {r['note']}")
    c = data.get("cold")
    if c:
        lines += ["", "cold start (fresh process: import + compile or load + one dual run):"]
        for key, label in (("empty_cache", "empty cache"), ("warm_cache", "second process")):
            v = c[key]
            lines.append(f"  {label:<15} import {v['import_s']:.2f} s, first result at {v['first_call_s']:.2f} s")
    if data.get("step_api_us"):
        lines += ["", f"real-time step API (RealTimeController.step, two-link dual): "
                  f"{data['step_api_us']['two_link_dual']:.1f} us per step "
                  f"(target {data['targets']['step_api_us']:.0f} us)"]
        if "panda_dual" in data["step_api_us"]:
            su = data["step_api_us"]
            calls = su.get("panda_regressor_calls", float("nan"))
            lines.append(f"  Panda (7 joints, 70 parameters, Pinocchio through C callbacks): "
                         f"{su['panda_dual']:.0f} us per step = the regressor's two Pinocchio calls {calls:.0f} us "
                         f"+ {su['panda_dual'] - calls:.0f} us")
            if "panda_law" in su:
                lines.append(f"  Panda law in compiled code (as the closed loop calls it): {su['panda_law']:.1f} us "
                             f"per evaluation = the regressor's calls + {su['panda_law'] - calls:.1f} us "
                             f"(target: + 15 us)")
    m = data.get("montecarlo")
    if m:
        lines += ["", f"Monte-Carlo, paper, dual + ctc, {m['samples']} samples "
                      f"({m['simulations']} simulations of 20 s):"]
        for w in (1, 2):
            w_key = w if w in m["seconds"] else str(w)
            lines.append(f"  {w} worker{'s' if w > 1 else ' '}: {m['seconds'][w_key]:.1f} s "
                         f"(1000 samples: {m['projected_1000_samples_s'][w_key]:.0f} s)")
        lines.append(f"  speed-up with 2 workers: {m['speedup_2_workers']:.2f}x "
                     f"(target: 1000 samples in {data['targets']['montecarlo_1000_samples_2_workers_s']:.0f} s)")
    st = data.get("studies")
    if st:
        tg = data["targets"]
        lines += ["", "long commands (fresh processes):",
                  f"  study learning (30 runs of 20 s): {st['learning_empty_cache_s']:.0f} s with an empty compilation "
                  f"cache, {st['learning_warm_cache_s']:.0f} s with it filled (target: {tg['learning_study_s']:.0f} s)",
                  f"  tune paper --controller dual --trials 200: {st['tune_200_trials_s']:.0f} s "
                  f"(target: {tg['tune_200_trials_s']:.0f} s)"]
    if data.get("mujoco"):
        lines += bench_mujoco.format_mujoco(data["mujoco"])
    t = data["targets"]
    ref = data.get("reference")
    scaled = ""
    if ref:
        im = ref["target_machine"]
        f_warm = ref["warm_s"] / im["warm_s"]
        s_warm = t["warm_dual_s"] * f_warm  # the warm target scaled to this machine
        scaled = (f"; {s_warm * 1e3:.0f} ms scaled to this machine: "
                  f"{'met' if data['baseline_s'] <= s_warm else 'not met'}")
        lines += ["", "calibration loop (computed torque, hand-written numba; same answer as compiled ctc "
                  f"to {ref['max_rel_error_vs_compiled_ctc']:.0e}):",
                  f"  warm {ref['warm_s'] * 1e3:.2f} ms here, {im['warm_s'] * 1e3:.1f} ms where the targets were set: "
                  f"this machine x{f_warm:.2f}; warm dual target scaled: {s_warm * 1e3:.0f} ms "
                  f"(now {data['baseline_s'] * 1e3:.1f} ms)"]
        if "compile_s" in ref:
            lines.append(f"  fresh process: first result at {ref['first_call_s']:.2f} s "
                         f"(compile {ref['compile_s']:.2f} s; "
                         f"{im['compile_s']:.1f} s there). Compile time follows the code more than the machine: "
                         "the cold target is not scaled")
    fd = data.get("fused_dual")
    if fd:
        lines += ["", f"fused dual loop (the dual law and its plant written out by hand; states agree to "
                  f"{fd['max_abs_state_difference']:.0e}): {fd['fused_min_s'] * 1e3:.1f} ms, the package's loop "
                  f"{fd['package_min_s'] * 1e3:.1f} ms: x{fd['ratio']:.2f} (goal: within x1.3)"]
    lines += ["", f"targets: warm dual <= {t['warm_dual_s'] * 1e3:.0f} ms "
              f"(now {data['baseline_s'] * 1e3:.1f} ms{scaled}); cold first call < {t['cold_first_call_s']:.0f} s"
              + (f" (now {c['empty_cache']['first_call_s']:.2f} s)" if c else "")]
    panda = [r for r in data["rows"] if r["name"] == "panda"]
    if panda:
        lines.append(f"         panda 20 s run < {t['panda_run_s']:.0f} s (now "
                     + ", ".join(f"{r['controller']} {r['seconds']:.2f} s" for r in panda) + ")")
    return "\n".join(lines)


def check_json_path(path) -> Path:
    """``path`` as a Path, or ValueError if a JSON file cannot be written there (checked before
    minutes of timing, not after)."""
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"--json: {path} is a folder; give a file name")
    if not path.parent.is_dir():
        raise ValueError(f"--json: folder {path.parent} does not exist")
    if not os.access(path.parent, os.W_OK):
        raise ValueError(f"--json: folder {path.parent} is not writable")
    return path


def write_json(data: dict, path) -> Path:
    """Write the figures as JSON, whole or not at all: a previous file is replaced only by a
    complete one."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.part")
    try:
        tmp.write_text(json.dumps(data, indent=2))
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def main(argv=None) -> int:
    import argparse

    ap = argparse.ArgumentParser(prog="python -m dualadapt.bench", description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=7, help="timed runs per controller (default 7)")
    ap.add_argument("--json", type=Path, help="also write the figures as JSON to this file")
    ap.add_argument("--no-cold", action="store_true", help="skip the fresh-process measurements")
    ap.add_argument("--montecarlo", type=int, default=200,
                    help="Monte-Carlo samples timed on 1 and 2 workers (0: skip)")
    ap.add_argument("--baseline", type=Path, help="also compare with this checkout of another commit (a git worktree)")
    ap.add_argument("--rounds", type=int, default=3,
                    help="alternated fresh processes per side with --baseline (default 3)")
    args = ap.parse_args(argv)
    if args.repeat < 1:
        ap.error(f"--repeat must be at least 1, got {args.repeat}")
    if args.montecarlo < 0:
        ap.error(f"--montecarlo must be 0 (skip) or a number of samples, got {args.montecarlo}")
    if args.rounds < 1:
        ap.error(f"--rounds must be at least 1, got {args.rounds}")
    try:
        if args.json is not None:
            check_json_path(args.json)
        if args.baseline is not None:
            check_checkout(args.baseline)
    except ValueError as err:
        ap.error(str(err))
    data = run_benchmarks(repeat=args.repeat, cold=not args.no_cold, mc_samples=args.montecarlo)
    print(format_report(data), flush=True)  # first: a failed write below does not lose the figures
    if args.baseline is not None:
        data["comparison"] = compare_checkouts(args.baseline, rounds=args.rounds, repeat=args.repeat,
                                               cold=not args.no_cold)
        print("\n" + format_comparison(data["comparison"]), flush=True)
    if args.json is not None:
        print(f"wrote {write_json(data, args.json)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
