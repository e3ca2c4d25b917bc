"""A real-time harness: the controller's and the plant's C steps (:mod:`dualadapt.c_abi`) in a
fixed-period loop of their own POSIX thread, timed cycle by cycle (:func:`run_realtime`).

The loop is C (``data/realtime_loop.c``, built with the system's C compiler on first use and kept
in the user's cache): it wakes at absolute times (``clock_nanosleep``), asks for ``SCHED_FIFO``
(said when refused: an unprivileged process usually is), calls the two steps through their
addresses and records, per cycle, how late it woke, the controller's compute time and the plant's.
A cycle misses its deadline when its torque comes after the cycle's end (wake-up lateness
included).  While it runs, the Python side of the same process can be made to allocate and
collect garbage on purpose (``python_load=True``), to show that the loop does not notice: it
never takes the GIL.

Without a C compiler the harness says so and runs the same two C functions from a Python thread
(through ``ctypes``, sleeping until each cycle's start on ``time.perf_counter_ns``): the numbers
then include the interpreter, the GIL and the garbage collector, which is the point of the
comparison.

The robot is measured exactly (no sensor noise, no delay) and a run stops, like the simulator's,
at a plant state that is not finite, beyond ``bound`` or whose ``D(q)`` is not positive definite.
Ctrl-C ends the loop after its current cycle.
"""

from __future__ import annotations

import ctypes
import gc
import hashlib
import os
import platform
import shutil
import subprocess
import tempfile
import threading
import time
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np

__all__ = ["RealtimeReport", "run_realtime", "scenario_steps", "loop_library", "HarnessUnavailable"]


class HarnessUnavailable(RuntimeError):
    """The C loop cannot be built here (no C compiler, or it failed); the message says why."""


class _Loop(ctypes.Structure):
    _fields_ = [("controller", ctypes.c_void_p), ("plant", ctypes.c_void_p), ("n", ctypes.c_int64),
                ("nz", ctypes.c_int64), ("x", ctypes.c_void_p), ("z", ctypes.c_void_p), ("z_next", ctypes.c_void_p),
                ("tau", ctypes.c_void_p), ("period_ns", ctypes.c_int64), ("period_s", ctypes.c_double),
                ("cycles", ctypes.c_int64),
                ("wake_ns", ctypes.c_void_p), ("controller_ns", ctypes.c_void_p), ("plant_ns", ctypes.c_void_p),
                ("priority", ctypes.c_int64), ("nx", ctypes.c_int64), ("bound", ctypes.c_double),
                ("stop", ctypes.c_int64), ("done", ctypes.c_int64), ("misses", ctypes.c_int64),
                ("status", ctypes.c_int64), ("fifo", ctypes.c_int64), ("fifo_error", ctypes.c_int64)]


def _cache_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "dualadapt"


_LIBRARY = None


def loop_library(compiler: str | None = None):
    """The C loop as a loaded library, built on first use (``cc``, or ``$CC``, or ``compiler``)
    into ``~/.cache/dualadapt`` (a temporary folder where that cannot be written); raises
    :class:`HarnessUnavailable` naming what is missing or what failed."""
    global _LIBRARY
    if _LIBRARY is not None and compiler is None:
        return _LIBRARY
    source = (resources.files("dualadapt") / "data" / "realtime_loop.c").read_text()
    digest = hashlib.sha1(f"{platform.machine()}|{platform.system()}|{source}".encode()).hexdigest()[:12]
    cc = compiler or os.environ.get("CC") or "cc"
    exe = shutil.which(cc)
    if exe is None:
        raise HarnessUnavailable(f"no C compiler: {cc!r} is not on PATH (install gcc or clang, or set CC)")
    problems = []
    for folder in (_cache_dir(), Path(tempfile.gettempdir()) / f"dualadapt-{os.getuid()}"):
        lib = folder / f"realtime_loop-{digest}.so"
        try:
            if not lib.exists():
                folder.mkdir(parents=True, exist_ok=True)
                src = folder / f".realtime_loop-{digest}.{os.getpid()}.c"  # (per process: builds may overlap)
                part = src.with_suffix(".so")
                try:
                    src.write_text(source)
                    done = subprocess.run([exe, "-O2", "-shared", "-fPIC", "-pthread", str(src), "-o", str(part)],
                                          capture_output=True, text=True)
                    if done.returncode != 0:
                        raise HarnessUnavailable(f"the C compiler {exe} failed on the loop's source: "
                                                 f"{(done.stderr or done.stdout).strip()[-400:]}")
                    os.replace(part, lib)
                finally:
                    src.unlink(missing_ok=True)
                    part.unlink(missing_ok=True)
            loaded = ctypes.CDLL(str(lib))
        except OSError as exc:  # (an unwritable or noexec folder, a broken library: the next folder)
            problems.append(f"{folder}: {exc.strerror or exc}")
            continue
        loaded.dualadapt_run_loop.argtypes = [ctypes.POINTER(_Loop)]
        loaded.dualadapt_run_loop.restype = ctypes.c_int64
        if compiler is None:
            _LIBRARY = loaded
        return loaded
    raise HarnessUnavailable("the C loop could not be built or loaded: " + "; ".join(problems))


@dataclass
class RealtimeReport:
    """What a harness run measured; times in microseconds."""

    cycles: int
    period_s: float
    controller_us: np.ndarray = field(repr=False)
    plant_us: np.ndarray = field(repr=False)
    wake_us: np.ndarray = field(repr=False)
    misses: int
    status: int
    in_c: bool  # the C loop (else the Python fallback)
    fifo: bool
    note: str  # how it ran: the scheduling policy and why, or why Python
    allocations_per_step: float
    collections: int  # garbage collections the Python side ran meanwhile
    load_1min: float
    x: np.ndarray = field(repr=False)  # the plant's state after the last cycle
    z: np.ndarray = field(repr=False)  # the controller's state after the last cycle

    @staticmethod
    def percentiles(x: np.ndarray) -> dict:
        if x.size == 0:
            return dict.fromkeys(("p50", "p99", "p99_9", "p99_99", "max"), float("nan"))
        q = np.percentile(x, [50, 99, 99.9, 99.99])
        return {"p50": float(q[0]), "p99": float(q[1]), "p99_9": float(q[2]), "p99_99": float(q[3]),
                "max": float(x.max())}

    def as_dict(self) -> dict:
        c, w = self.percentiles(self.controller_us), self.percentiles(self.wake_us)
        return {"cycles": self.cycles, "period_s": self.period_s, "p50_us": c["p50"], "p99_us": c["p99"],
                "p99_9_us": c["p99_9"], "p99_99_us": c["p99_99"], "max_us": c["max"],
                "wake_jitter_us": w, "plant_us": self.percentiles(self.plant_us), "deadline_misses": self.misses,
                "allocations_per_step": self.allocations_per_step, "status": self.status, "in_c": self.in_c,
                "sched_fifo": self.fifo, "note": self.note, "python_collections": self.collections,
                "load_1min": self.load_1min}


def _python_load(stop: threading.Event, counter: list) -> None:
    """Garbage on purpose: cycles of objects, and a full collection every few thousand."""
    while not stop.is_set():
        junk = []
        for k in range(2000):
            node = {"k": k, "data": [k] * 8}
            node["self"] = node  # a cycle: only the collector frees it
            junk.append(node)
        del junk
        gc.collect()
        counter[0] += 1


def _allocations() -> int:
    """numba's count of allocations so far (its statistics switched on first)."""
    from numba.core.runtime import _nrt_python as nrt

    if not nrt.memsys_stats_enabled():
        nrt.memsys_enable_stats()
    return int(nrt.memsys_get_stats_alloc() + nrt.memsys_get_stats_mi_alloc())


def scenario_steps(scenario, controller, period: float, dt: float) -> tuple:
    """``(controller_step, plant_step, x0, z0)`` for :func:`run_realtime`: the C step of
    ``controller`` (one of ``scenario``'s) under the scenario's actuator (its torque and rate
    limits), following its reference every ``period``; the scenario's plant over that period in RK4
    steps of ``dt``; the plant's initial state and the controller's, at that state."""
    from .c_abi import plant_function
    from .layout import stacked
    from .plant_parts import Actuator
    from .realtime import RealTimeController

    act = scenario.plant.actuator or Actuator()
    rt = RealTimeController(controller, period, reference=scenario.reference, torque_limit=act.limit,
                            torque_rate_limit=act.rate_limit)
    x0 = np.concatenate([scenario.q0, scenario.dq0, stacked(scenario.plant.state_specs, "initial")])
    z0 = controller.initial_state(scenario.q0, scenario.dq0).vector
    return rt.compiled(), plant_function(scenario.plant, period, dt), x0, z0


def run_realtime(controller_step, plant_step, *, x0, z0, seconds: float, python_load: bool = True,
                 priority: int = 80, bound: float = 1e6, compiler: str | None = None) -> RealtimeReport:
    """Run ``controller_step`` and ``plant_step`` (:class:`~dualadapt.c_abi.CFunction`, built for
    the same period) every period for ``seconds``, from the plant state ``x0`` and controller
    state ``z0``; the C loop where it can be built, else a Python thread (``note`` says which and
    why)."""
    cm, pm = getattr(controller_step, "meta", {}), getattr(plant_step, "meta", {})
    if cm.get("kind") != "controller" or pm.get("kind") != "plant":
        raise TypeError("run_realtime takes a controller step (RealTimeController.compiled()) and a plant step "
                        "(c_abi.plant_function)")
    n, period = cm["n"], cm["period"]
    if pm["n"] != n or pm["period"] != period:
        raise ValueError(f"the steps do not fit each other: the controller has {n} joints and a period of "
                         f"{period:g} s, the plant {pm['n']} joints and {pm['period']:g} s")
    x = np.array(x0, dtype=np.float64).reshape(-1)
    z = np.array(z0, dtype=np.float64).reshape(-1)
    if x.shape[0] != pm["nx"] or z.shape[0] != cm["nz"]:
        raise ValueError(f"x0 must have the plant's {pm['nx']} states ([q, dq, its parts' states]) and z0 the "
                         f"controller's {cm['nz']}; got {x.shape[0]} and {z.shape[0]}")
    if period < 1e-5:
        raise ValueError(f"a period of {period * 1e6:g} us is shorter than this harness can keep (at least 10 us)")
    cycles = int(round(seconds / period))
    if cycles < 1:
        raise ValueError(f"{seconds:g} s is less than one period ({period:g} s)")
    z_next, tau = np.zeros_like(z), np.zeros(n)
    wake, ctl, plant = (np.zeros(cycles, dtype=np.int64) for _ in range(3))
    stop, counter = threading.Event(), [0]
    loader = threading.Thread(target=_python_load, args=(stop, counter), daemon=True) if python_load else None
    allocs = _allocations()
    try:
        lib = loop_library(compiler)
        why = ""
    except HarnessUnavailable as exc:
        lib, why = None, str(exc)
    if loader is not None:
        loader.start()
    try:
        if lib is not None:
            L = _Loop(controller_step.address, plant_step.address, n, z.shape[0], x.ctypes.data, z.ctypes.data,
                      z_next.ctypes.data, tau.ctypes.data, int(round(period * 1e9)), float(period), cycles,
                      wake.ctypes.data, ctl.ctypes.data, plant.ctypes.data, priority, x.shape[0], float(bound), 0)
            err = _run_interruptibly(lib, L, (x, z, z_next, tau, wake, ctl, plant, controller_step, plant_step))
            if err < 0:
                raise OSError(-err, f"the real-time loop's thread could not start: {os.strerror(-err)}")
            done, misses, status, fifo = L.done, L.misses, L.status, bool(L.fifo)
            note = ("SCHED_FIFO, priority %d" % priority) if fifo else \
                (f"normal scheduling (SCHED_FIFO refused: {os.strerror(L.fifo_error)}; run with CAP_SYS_NICE or an "
                 f"rtprio limit to have it)" if priority > 0 else "normal scheduling")
        else:
            done, misses, status = _python_loop(controller_step, plant_step, x, z, z_next, tau, n, period, cycles,
                                                wake, ctl, plant, bound)
            fifo = False
            note = f"{why}; the loop ran in a Python thread instead (its timings include the interpreter)"
    finally:
        stop.set()
        if loader is not None:
            loader.join()
    allocs = _allocations() - allocs
    return RealtimeReport(int(done), period, ctl[:done] / 1e3, plant[:done] / 1e3, wake[:done] / 1e3, int(misses),
                          int(status), lib is not None, fifo, note, allocs / max(int(done), 1), counter[0],
                          os.getloadavg()[0], x, z)


#: the loops running now, with the memory they write (a loop outlives an early return of its caller)
_RUNNING: list = []


def _run_interruptibly(lib, L, memory: tuple) -> int:
    """The C loop, called from a helper thread so that this one can take Ctrl-C (or SIGTERM's
    exception) and stop the loop after its cycle.

    It waits on an event, not on ``Thread.join``: an interrupted ``join`` can mark a running
    thread as stopped (CPython's bpo-45274 handling releases the thread's own lock), and the
    arrays the loop writes would then be freed under it.  ``memory`` (those arrays and ``L``)
    is held until the loop has returned, whatever happens here."""
    finished, out = threading.Event(), []

    def call():
        try:
            out.append(lib.dualadapt_run_loop(ctypes.byref(L)))  # (ctypes lets go of the GIL for the call)
        finally:
            finished.set()
            _RUNNING.remove(entry)

    entry = (L, memory, finished)
    _RUNNING.append(entry)
    threading.Thread(target=call, daemon=True).start()
    try:
        while not finished.wait(0.05):
            pass
    except BaseException:
        L.stop = 1
        while not finished.wait(0.05):
            pass
        raise
    return out[0]


def _python_loop(controller_step, plant_step, x, z, z_next, tau, n, period, cycles, wake, ctl, plant, bound):
    ptr = ctypes.POINTER(ctypes.c_double)
    px, pq_dot, pz, pzn, pt = (a.ctypes.data_as(ptr) for a in (x, x[n:], z, z_next, tau))
    misses = status = 0
    clock = time.perf_counter_ns
    period_ns = int(round(period * 1e9))
    nxt = clock() + period_ns
    for k in range(cycles):
        delay = nxt - clock()
        if delay > 0:
            time.sleep(delay / 1e9)
        a = clock()
        code = controller_step(k * period, px, pq_dot, pz, pzn, pt)
        b = clock()
        wake[k], ctl[k] = a - nxt, b - a
        if code < 0:
            return k, misses, code
        misses += b > nxt + period_ns
        z[:] = z_next
        code = plant_step(k * period, px, pt)
        plant[k] = clock() - b
        if code == 0 and not np.all(np.abs(x) <= bound):
            code = 2 if np.all(np.isfinite(x)) else 1
        if code != 0:
            return k + 1, misses, 100 + code
        nxt += period_ns
    return cycles, misses, status
