"""Scenarios: a plant, a reference, an initial state, a horizon and the controllers to compare
(:class:`Scenario`), built from a scenario document by :func:`dualadapt.config.build` or by hand;
the paper's own is :func:`dualadapt.paper.paper_scenario`."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ._validate import as_positive, as_vector, as_whole
from .controllers import Controller
from .plant import Plant
from .result import SimulationResult
from .sensors import Sensor
from .simulate import simulate
from .trajectories import Trajectory

__all__ = ["Scenario"]


@dataclass(frozen=True)
class Scenario:
    """Everything one comparison needs; :meth:`run` simulates every controller."""

    name: str
    plant: Plant
    reference: Trajectory
    controllers: tuple[Controller, ...]
    q0: np.ndarray
    dq0: np.ndarray
    t_final: float = 20.0
    dt: float = 1e-3
    notes: tuple[str, ...] = field(default=())
    divergence_bound: float = 1e6
    #: ``None``: the paper's continuous-time loop; else the digital controller's sample time
    control_period: float | None = None
    delay: bool = False
    sensor: Sensor | None = None
    #: keep every k-th step (or control sample) of each run; the metrics still use every step
    record_every: int = 1

    def __post_init__(self):
        t_final = as_positive("t_final", self.t_final)
        dt = as_positive("dt", self.dt)
        steps = round(t_final / dt)
        if steps < 1 or abs(steps * dt - t_final) > 1e-9 * max(1.0, t_final):
            raise ValueError(f"t_final / dt must be a whole number of steps >= 1, got t_final={t_final}, dt={dt}")
        every = as_whole("record_every", self.record_every)
        count = steps if self.control_period is None else round(t_final / self.control_period)
        if count % every:
            raise ValueError(f"record_every = {every} must divide the run's {count} "
                             f"{'steps' if self.control_period is None else 'control samples'} (T = {t_final:g} s)")
        n = self.plant.n_joints
        object.__setattr__(self, "q0", as_vector("q0", self.q0, n))
        object.__setattr__(self, "dq0", as_vector("dq0", self.dq0, n))
        names = [c.name for c in self.controllers]
        if len(set(names)) != len(names):
            raise ValueError(f"scenario {self.name!r}: controller names must be unique, got {names}")
        self._check_step_resolves_friction(dt, t_final)

    def _check_step_resolves_friction(self, dt: float, t_final: float) -> None:
        """Refuse a step too long for a dynamic friction model (LuGre's bristles), naming the
        step it needs: judged on the smallest inertia and the largest speed along the reference."""
        models = [self.plant.friction] + [ev.friction for ev in self.plant.events]
        models = [f for f in models if f is not None and hasattr(f, "largest_step")]
        if not models:
            return
        t = np.linspace(0.0, t_final, 2001)
        q, dq, _ = self.reference.sample(t)
        speed = 1.2 * max(float(np.max(np.abs(dq))), float(np.max(np.abs(self.dq0))))
        inertia = min(float(np.linalg.eigvalsh(self.plant.model.mass_matrix(qk))[0]) for qk in [self.q0, *q[::100]])
        need = min(f.largest_step(inertia, speed) for f in models)
        if dt > need:
            raise ValueError(f"scenario {self.name!r}: the plant's {type(models[0]).__name__} friction needs a step "
                             f"dt <= {need:.3g} s to resolve its bristle dynamics (smallest inertia {inertia:.3g} "
                             f"kg m^2, speeds up to {speed:.3g} rad/s); the scenario has dt = {dt:g} s")

    @property
    def n_steps(self) -> int:
        """A run's steps of ``dt``, or its control samples for a digital controller: the rows a
        full record holds, less the first (``record_every`` divides it)."""
        return int(round(self.t_final / (self.dt if self.control_period is None else self.control_period)))

    @property
    def record_step(self) -> float:
        """The time between a run's recorded rows: the control period of a digital controller,
        else the step ``dt``, times ``record_every``."""
        return (self.dt if self.control_period is None else self.control_period) * self.record_every

    def controller(self, name: str) -> Controller:
        for c in self.controllers:
            if c.name == name:
                return c
        raise KeyError(f"scenario {self.name!r} has no controller {name!r}; "
                       f"it has {[c.name for c in self.controllers]}")

    def simulate(self, controller: Controller | str, **overrides) -> SimulationResult:
        """Simulate one controller (a name of this scenario or a Controller)."""
        if isinstance(controller, str):
            controller = self.controller(controller)
        kw = dict(t_final=self.t_final, dt=self.dt, q0=self.q0, dq0=self.dq0, divergence_bound=self.divergence_bound,
                  record_every=self.record_every)
        if self.control_period is not None:
            kw.update(control_period=self.control_period, delay=self.delay, sensor=self.sensor)
        kw.update(overrides)
        return simulate(self.plant, controller, self.reference, **kw)

    def run(self, names=None, *, workers: int = 1, meanwhile=None, timings: dict | None = None,
            share_loops: bool = True, **overrides) -> dict[str, SimulationResult]:
        """Simulate the named controllers (all by default); the results in that order.
        ``overrides`` as in :meth:`simulate` (``t_final=...``); ``meanwhile()``, if given, runs in
        this process while the workers simulate.  ``timings``, if given, receives for each
        controller ``{"prepare_s", "simulate_s"}``: the seconds spent compiling (or loading from
        the cache) its closed loop, measured by a one-step run first, and those of the run itself.

        With ``workers > 1`` (on Linux) the controllers run at once in forked processes
        (:func:`dualadapt._forked.run_jobs`).  With ``share_loops`` (the default) the controllers
        one process runs share one compiled loop (:mod:`dualadapt.shared_loop`; the same numbers
        as each in a loop of its own): a first run, with nothing in the compilation cache,
        compiles one loop per worker rather than one per controller.  ``share_loops=False``
        compiles (or loads) each controller's own loop, the one :meth:`simulate` runs, the
        largest law first.  A MuJoCo plant's controllers have a loop each."""
        from ._forked import run_jobs, usable_workers
        from .shared_loop import loop_groups

        chosen = [c.name for c in self.controllers] if names is None else list(names)
        for name in chosen:
            self.controller(name)  # (an unknown name: KeyError here, not in a worker)
        # the longest compilation first: the law with the most terms and states
        order = sorted(chosen, key=lambda n: -(len(self.controller(n).terms) + self.controller(n).n_states))
        if share_loops and self.plant.engine is None:
            groups = loop_groups([self.controller(n) for n in order], usable_workers(workers, len(order)))
        else:
            groups = [(self.controller(n),) for n in order]
        jobs = [(f"controller{'s' * (len(g) > 1)} {', '.join(c.name for c in g)}", _simulate_group,
                 (self, g, overrides, timings is not None)) for g in groups]
        done = {name: run for group in run_jobs(jobs, workers, meanwhile) for name, run in group}
        if timings is not None:
            timings.update({n: {"prepare_s": done[n][1], "simulate_s": done[n][2]} for n in order})
        return {name: done[name][0] for name in chosen}

    def describe(self) -> str:
        """The scenario as run: plant, reference, start, horizon, every controller and its gains."""
        m = self.plant.model
        lines = [
            f"scenario {self.name}",
            f"  plant: {type(m).__name__} " + ", ".join(f"{k}={v:.6g}" for k, v in zip(m.param_names, m.params)),
        ]
        f = self.plant.friction
        if f is not None:
            lines.append(f"  friction: {f.describe()}")
        lines.append(f"  reference: {self.reference.describe()}")
        lines.append(f"  initial state: q0 = {self.q0.tolist()}, dq0 = {self.dq0.tolist()}")
        if self.plant.actuator is not None:
            act, n = self.plant.actuator, self.plant.n_joints
            lines.append(f"  torque limits: {act.limits(n).tolist()} N m")
            if act.rate_limited:
                lines.append(f"  torque-rate limits: {act.rate_limits(n).tolist()} N m/s")
        if getattr(m, "vendor_params", None) is not None:
            lines.append("  the robot adds its own gravity model to the command (vendor_gravity): "
                         + ", ".join(f"{k}={v:.6g}" for k, v in zip(m.param_names, m.vendor_params)))
        for ev in self.plant.events:
            what = []
            if ev.params is not None:
                what.append("params " + ", ".join(f"{k}={v:.6g}" for k, v in zip(m.param_names, ev.params)))
            if ev.friction is not None:
                what.append(f"friction {ev.friction.describe()}")
            late = f" -- after T = {self.t_final:g} s: never reached in this run" if ev.t > self.t_final else ""
            lines.append(f"  event at t = {ev.t:g} s{f' ({ev.label})' if ev.label else ''}: " + "; ".join(what) + late)
        if self.plant.engine is not None:
            lines.append(f"  plant engine: {self.plant.engine.describe(self.dt, self.plant.friction_model)}")
            lines.append(f"  T = {self.t_final:g} s, MuJoCo {self.plant.engine.integrator}, dt = {self.dt:g} s")
        else:
            lines.append(f"  T = {self.t_final:g} s, RK4, dt = {self.dt:g} s")
        if self.record_every > 1:
            what = "steps" if self.control_period is None else "control samples"
            lines.append(f"  recorded: one in {self.record_every} {what} (a row every {self.record_step:g} s); the "
                         f"metrics use every step")
        if self.control_period is None:
            lines.append("  control: continuous time (the law at every RK4 stage, as in the paper)")
        else:
            sn = self.sensor
            lines.append(f"  control: sampled every {self.control_period:g} s, zero-order hold"
                         + (", one-sample delay" if self.delay else ""))
            if sn is not None:
                lines.append(f"  sensor: {sn.describe()} (seed {sn.seed})")
        for c in self.controllers:
            lines.append("  " + c.describe())
            adapts = c.has_state("a_hat") or c.has_state("log_cholesky")
            lines.append(("    model a_hat(0): " if adapts else "    fixed model: ")
                         + ", ".join(f"{k}={v:.6g}" for k, v in zip(c.model.param_names, c.model.params)))
        lines += [f"  note: {n}" for n in self.notes]
        return "\n".join(lines)


def _simulate_group(scenario: Scenario, group: tuple, overrides: dict, timed: bool) -> list:
    """``[(name, (result, prepare_s, simulate_s)), ...]`` for the controllers of ``group``, in one
    loop where there are several.  Timed: one step first (compiles or loads the closed loop), then
    the run; untimed, the run alone (``prepare_s`` about 0)."""
    import time

    shared = dict(overrides, loop_with=group) if len(group) > 1 else overrides
    period = overrides.get("control_period", scenario.control_period)
    step = overrides.get("dt", scenario.dt) if period is None else period
    every = overrides.get("record_every", scenario.record_every)
    out = []
    for c in group:
        t0 = time.perf_counter()
        if timed:
            scenario.simulate(c, **{**shared, "t_final": step * every})  # (the loop of this recording)
        t1 = time.perf_counter()
        result = scenario.simulate(c, **shared)
        out.append((c.name, (result, t1 - t0, time.perf_counter() - t1)))
    return out
