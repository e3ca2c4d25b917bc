"""``dualadapt realtime``: a scenario's controller and plant as C steps in a fixed-period POSIX
thread (:mod:`dualadapt.harness`), with its latency and jitter."""

from __future__ import annotations

import sys

import click

from .common import EXIT_DIVERGED, EXIT_ENVIRONMENT, SET_HELP, FiniteRange, bad_input, load, os_error

__all__ = ["realtime_cmd"]


def _row(label: str, p: dict) -> str:
    return (f"  {label:<26} p50 {p['p50']:7.1f} us   p99 {p['p99']:7.1f}   p99.9 {p['p99_9']:7.1f}   "
            f"p99.99 {p['p99_99']:7.1f}   max {p['max']:7.1f}")


@click.command("realtime")
@click.argument("scenario")
@click.option("--controller", "name", default=None, help="The scenario's controller to run (default: its first).")
@click.option("--seconds", type=FiniteRange(min=0.001, max=3600.0), default=10.0, show_default=True,
              help="How long the loop runs (wall clock).")
@click.option("--period", type=FiniteRange(min=1e-5, max=1.0), default=None,
              help="Control period in seconds (default: the scenario's control.period, else 0.001).")
@click.option("--no-python-load", is_flag=True,
              help="Leave the Python side idle (by default it allocates and collects garbage all along).")
@click.option("--set", "sets", multiple=True, metavar="KEY=VALUE", help=SET_HELP)
def realtime_cmd(scenario, name, seconds, period, no_python_load, sets):
    """Run SCENARIO's controller and its simulated robot in a real-time loop of their own thread.

    Both are C functions (the controller's step of RealTimeController.compiled(), the plant's
    RK4 over one period), called every period from a POSIX thread at absolute wake-up times,
    SCHED_FIFO where permitted, with no Python and no GIL; while the Python side of the process
    makes garbage on purpose. Prints the controller's compute latency (p50 to max), the plant
    step's, the wake-up jitter and the missed deadlines."""
    from .._forked import signals_held
    from ..harness import run_realtime, scenario_steps

    sc, _ = load(scenario, sets)
    names = [c.name for c in sc.controllers]
    name = name or names[0]
    if name not in names:
        bad_input(f"no controller {name!r} in {sc.name}; it has {names}")
    if sc.plant.engine is not None:
        bad_input(f"{sc.name}: the harness simulates the robot with the package's own dynamics, not MuJoCo's; "
                  "run the scenario without [plant] engine")
    if sc.sensor is not None or sc.delay:
        click.echo("note: the harness measures q and dq exactly: the scenario's sensor noise, velocity filter and "
                   "delay are not simulated", err=True)
    period = period or sc.control_period or 1e-3
    dt = min(sc.dt, period)
    c = sc.controller(name)
    try:
        click.echo(f"compiling the C steps of {sc.name} / {name} ...", err=True)
        with signals_held():  # (a Ctrl-C here ends the command once the compiler is done, not inside it)
            step, plant, x0, z0 = scenario_steps(sc, c, period, dt)
        report = run_realtime(step, plant, x0=x0, z0=z0, seconds=seconds, python_load=not no_python_load)
    except ValueError as exc:
        bad_input(str(exc))
    except OSError as exc:
        click.echo(f"error: {os_error(exc)}", err=True)
        sys.exit(EXIT_ENVIRONMENT)
    d = report.as_dict()
    click.echo(f"realtime: {sc.name}, controller {name}, period {period * 1e3:g} ms (plant RK4 at {dt * 1e3:g} ms), "
               f"{report.cycles} cycles; {report.note}; machine load {report.load_1min:.2f} (1 min)")
    click.echo(_row("controller step (compute)", report.percentiles(report.controller_us)))
    click.echo(_row("plant step (the robot)", d["plant_us"]))
    click.echo(_row("wake-up jitter", d["wake_jitter_us"]))
    click.echo(f"  deadline misses: {report.misses} of {report.cycles} cycles; allocations per step: "
               f"{report.allocations_per_step:g}; the Python side ran {report.collections} garbage collections "
               "meanwhile" if not no_python_load else
               f"  deadline misses: {report.misses} of {report.cycles} cycles; allocations per step: "
               f"{report.allocations_per_step:g}")
    if report.status != 0:
        why = _STOPS.get(report.status, f"code {report.status}")
        click.echo(f"error: the run stopped after {report.cycles} cycles: {why}: it diverged", err=True)
        sys.exit(EXIT_DIVERGED)


#: why a harness run stopped (RealtimeReport.status)
_STOPS = {101: "the robot's state was not finite", 102: "the robot's state went beyond the divergence bound",
          103: "the robot's inertia matrix was not positive definite", -1: "the measured q was not finite",
          -2: "the measured dq was not finite", -3: "the controller's state was not finite",
          -4: "the reference was not finite", -5: "the reference was not finite", -6: "the reference was not finite"}
