"""The commands on one scenario: ``scenarios`` (the built-in ones), ``show``, ``validate`` and
``run`` (every controller simulated, its folder written)."""

from __future__ import annotations

import sys
import time
from pathlib import Path

import click

from ..report.output import default_folder
from .common import (
    EXIT_DIVERGED,
    EXIT_ENVIRONMENT,
    EXIT_OK,
    SET_HELP,
    WORKERS,
    FiniteRange,
    bad_input,
    check_out,
    fewer_rows,
    load,
    os_error,
)

__all__ = ["scenarios_cmd", "show_cmd", "validate_cmd", "run_cmd"]


@click.command("scenarios")
def scenarios_cmd():
    """List the built-in scenarios."""
    from ..config import SCENARIOS

    width = max(map(len, SCENARIOS))
    for name, (summary, _) in SCENARIOS.items():
        click.echo(f"{name:<{width}}  {summary}")


@click.command("show")
@click.argument("scenario")
@click.option("--set", "sets", multiple=True, metavar="KEY=VALUE", help=SET_HELP)
def show_cmd(scenario, sets):
    """Print SCENARIO (a built-in name or a TOML file) fully resolved, as a file `run` accepts."""
    from ..config import dumps

    _, doc = load(scenario, sets)
    click.echo(dumps(doc), nl=False)


@click.command("validate")
@click.argument("file")
@click.option("--set", "sets", multiple=True, metavar="KEY=VALUE", help=SET_HELP)
def validate_cmd(file, sets):
    """Check a scenario FILE (or built-in name) without running it; print what a run of it would
    hold in memory and write."""
    from ..report.output import default_series_format, run_memory_estimate, run_size_estimate, size_text

    sc, _ = load(file, sets)
    click.echo(f"{file}: valid scenario {sc.name!r}: {sc.plant.n_joints} joints, "
               f"{len(sc.controllers)} controllers ({', '.join(c.name for c in sc.controllers)}), "
               f"T = {sc.t_final:g} s, dt = {sc.dt:g} s")
    names = [c.name for c in sc.controllers]
    series = default_series_format()
    click.echo(f"a run of every controller: about {size_text(run_memory_estimate(sc, names))} in memory, "
               f"{size_text(run_size_estimate(sc, names, series=series))} written (with the figures, the time "
               f"series as {series})")
    for ev in sc.plant.events:
        if ev.t > sc.t_final:
            click.echo(f"note: the event at t = {ev.t:g} s is after T = {sc.t_final:g} s and never happens in this run")


@click.command("run")
@click.argument("scenario")
@click.option("--out", "out", type=click.Path(path_type=Path), default=None,
              help="Folder to write (default results/<scenario>-<timestamp>/); must not exist.")
@click.option("--controllers", default=None, metavar="NAMES",
              help="Comma-separated subset of the scenario's controllers (default: all).")
@click.option("--set", "sets", multiple=True, metavar="KEY=VALUE", help=SET_HELP)
@click.option("--overwrite", is_flag=True, help="Replace an existing output folder (once the new one is complete).")
@click.option("--no-figures", is_flag=True, help="Skip figures and report.html (faster).")
@click.option("--max-memory", type=FiniteRange(min=0, min_open=True), default=None, metavar="GB",
              help="Refuse a run estimated to need more memory than this (default: half this machine's, "
                   "at most 8 GB; `dualadapt validate` prints the estimate).")
@click.option("--series", type=click.Choice(["parquet", "csv"]), default=None,
              help="Format of the time series (default: parquet where pyarrow is installed, else csv).")
@click.option("--quiet", "-q", is_flag=True, help="Print nothing but errors.")
def run_cmd(scenario, out, controllers, sets, overwrite, no_figures, max_memory, series, quiet):
    """Run SCENARIO (a built-in name, see `dualadapt scenarios`, or a TOML scenario file).

    Writes report.html, the figures (PNG and SVG, in figures/), metrics.json, metrics.csv, one
    time series per controller (timeseries/, Parquet or CSV), and scenario.toml (the resolved scenario: `dualadapt run
    scenario.toml` re-runs it to the same numbers) into the output folder, which appears only
    once complete.  Prints the metrics table and the report's path.

    Exit status: 0 done, 1 a simulation diverged, 2 bad input (nothing run), 3 the results could
    not be written (the metrics are printed), 4 an unexpected error, 130 interrupted.
    """
    from ..report.output import prepare as prepare_output
    from ..report.output import write_run

    sc, doc = load(scenario, sets)
    names = [c.name for c in sc.controllers]
    if controllers is not None:
        chosen = [c.strip() for c in controllers.split(",") if c.strip()]
        unknown = [c for c in chosen if c not in names]
        if unknown or not chosen:
            bad_input(f"--controllers: unknown {unknown or chosen!r}; scenario {sc.name!r} has {', '.join(names)}")
        names = chosen
        doc = dict(doc, controllers=[c for c in doc["controllers"] if c["name"] in chosen])
    if out is None:
        out = default_folder(sc.name, time.strftime('%Y%m%d-%H%M%S'))
    if out.exists() and not overwrite:
        bad_input(f"--out {out} exists; choose another folder or pass --overwrite")
    if out.exists() and not out.is_dir():
        bad_input(f"--out {out} is a file, not a folder; it is not replaced")
    if out.exists() and overwrite:
        here, target = Path.cwd().resolve(), out.resolve()
        if here == target or target in here.parents:
            bad_input(f"--out {out} is the folder you are in, or holds it: --overwrite would replace it; choose a "
                       f"folder of its own")
    from ..report.output import default_series_format, memory_limit, run_memory_estimate, run_size_estimate, size_text

    if series == "parquet" and default_series_format() != "parquet":
        bad_input("--series parquet needs pyarrow: pip install 'dualadapt[parquet]' (or --series csv)")
    series = series or default_series_format()
    need = run_memory_estimate(sc, names)
    limit = memory_limit(max_memory)
    if need > limit:
        bad_input(f"this run would hold about {size_text(need)} in memory (T = {sc.t_final:g} s, "
                   f"{len(names)} controllers, a row every "
                   f"{sc.record_step:g} s); the limit is "
                   f"{size_text(limit)}: {fewer_rows(sc, names, limit)}shorten t_final, run fewer --controllers, or "
                   f"raise --max-memory")
    check_out(out, need_bytes=run_size_estimate(sc, names, figures=not no_figures, series=series))

    echo = (lambda *a, **k: None) if quiet else click.echo
    echo(sc.describe())
    t0 = time.perf_counter()
    if not quiet:
        click.echo(f"simulating {', '.join(names)} ...", err=True)
    timings: dict = {}
    results = sc.run(names, workers=WORKERS, meanwhile=lambda: prepare_output(not no_figures), timings=timings)
    elapsed = time.perf_counter() - t0
    prepare_s = sum(t["prepare_s"] for t in timings.values())
    simulate_s = sum(t["simulate_s"] for t in timings.values())
    if not no_figures and not quiet:
        click.echo("drawing figures and the report ...", err=True)
    try:
        summary = write_run(out, sc, results, document=doc, figures=not no_figures, elapsed=elapsed,
                            overwrite=overwrite, workers=WORKERS, timings=timings, series=series)
    except OSError as exc:  # (the partial folder is gone, or kept beside a racing run's; the numbers are not lost)
        from ..metrics import compute_metrics
        from ..report.output import RunConflict, _table

        click.echo(_table({name: compute_metrics(r) for name, r in results.items()}))
        if isinstance(exc, RunConflict):
            click.echo(f"error: {exc}", err=True)
        else:
            click.echo(f"error: the results could not be written to {out}: {os_error(exc)}; the metrics are "
                       f"above, and nothing was left half-written", err=True)
        sys.exit(EXIT_ENVIRONMENT)
    echo("")
    echo(summary.table)
    from .._forked import usable_workers
    from ..report.output import folder_size

    side = usable_workers(WORKERS, len(names))
    how = f"{len(names)} controllers side by side in {side} processes" if side > 1 else \
        (f"{len(names)} controllers one after the other" if len(names) > 1 else "1 controller")
    echo(f"\nwrote {out}, {size_text(folder_size(out))} in {time.perf_counter() - t0:.1f} s on the clock; the runs "
         f"took {elapsed:.1f} s of it ({how}: compiling or loading their closed loops {prepare_s:.2f} s and "
         f"simulating {simulate_s:.2f} s, each summed over the controllers)")
    if summary.skipped:
        echo(summary.skipped)
    elif summary.report is not None:
        echo(f"report: {summary.report}")
    diverged = [r.message for r in results.values() if not r.ok]
    for msg in diverged:
        click.echo(f"error: {msg}", err=True)
    sys.exit(EXIT_DIVERGED if diverged else EXIT_OK)
