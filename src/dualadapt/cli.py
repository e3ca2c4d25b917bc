"""The ``dualadapt`` command line (also ``python -m dualadapt``).

Exit status: 0 done; 1 a simulation diverged (the results written say which and when); 2 bad
input, nothing run (a destination that cannot be written included); 3 an environment or I/O
failure during the work (a disk that filled, memory that ran out: the message says which, and a
``run`` prints its metrics first); 130 interrupted (Ctrl-C); 143 terminated (``kill``).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import click

from ._forked import available_cpus
from ._version import __version__
from .report.output import default_folder

EXIT_OK, EXIT_DIVERGED, EXIT_BAD_INPUT, EXIT_ENVIRONMENT, EXIT_INTERRUPTED = 0, 1, 2, 3, 130

_EXIT_HELP = ("Exit status: 0 done, 1 a simulation diverged, 2 bad input (nothing run), 3 an environment or I/O "
              "failure during the work, 130 interrupted, 143 terminated.")


def _bad_input(message: str):
    raise click.UsageError(message)


class _Commands(click.Group):
    """The command group: an interrupt, a failing disk or exhausted memory end a command with
    one line and their own exit status, never a traceback (what was finished is kept, as each
    command says)."""

    def invoke(self, ctx):
        try:
            return super().invoke(ctx)
        except KeyboardInterrupt:
            click.echo("interrupted", err=True)
            sys.exit(EXIT_INTERRUPTED)
        except MemoryError:
            click.echo("error: out of memory (a shorter t_final, a longer control period or fewer controllers "
                       "need less)", err=True)
            sys.exit(EXIT_ENVIRONMENT)
        except OSError as exc:
            click.echo(f"error: {_os_error(exc)}", err=True)
            sys.exit(EXIT_ENVIRONMENT)


def _os_error(exc: OSError) -> str:
    where = f"{exc.filename}: " if getattr(exc, "filename", None) else ""
    return f"{where}{exc.strerror or exc}"


@click.group(cls=_Commands, context_settings={"help_option_names": ["-h", "--help"]}, epilog=_EXIT_HELP)
@click.version_option(__version__, prog_name="dualadapt")
@click.pass_context
def main(ctx):
    """Dual adaptive control of robot manipulators: run the paper's study, compare controllers,
    benchmark the simulator."""
    _exit_cleanly_on_sigterm(ctx)


def _check_out(out, *, need_bytes: int = 0) -> None:
    """A destination that cannot be written: exit 2 before any work."""
    from .report.output import DestinationError, check_destination

    try:
        check_destination(out, need_bytes=need_bytes)
    except DestinationError as exc:
        _bad_input(str(exc))


def _terminated(signum, frame):
    raise SystemExit(128 + signum)


def _exit_cleanly_on_sigterm(ctx) -> None:
    """``kill <pid>`` (SIGTERM) ends a command as Ctrl-C does: the result folder being written is
    removed, a study's finished rows are kept (exit status 143).  Restored when the command ends."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        return
    previous = signal.signal(signal.SIGTERM, _terminated)
    ctx.call_on_close(lambda: signal.signal(signal.SIGTERM, previous))


def _load(source, sets):
    from .config import ScenarioError, load_scenario

    try:
        return load_scenario(source, sets)
    except ScenarioError as exc:
        _bad_input(str(exc))


_SET_HELP = ("Change one value of the scenario, KEY=VALUE with a dotted key and a TOML value, e.g. "
             "t_final=5, controllers.dual.gains.kd=80, robot.physical.me=3.5 (repeatable).")


@main.command("scenarios")
def scenarios_cmd():
    """List the built-in scenarios."""
    from .config import SCENARIOS

    width = max(map(len, SCENARIOS))
    for name, (summary, _) in SCENARIOS.items():
        click.echo(f"{name:<{width}}  {summary}")


@main.command("show")
@click.argument("scenario")
@click.option("--set", "sets", multiple=True, metavar="KEY=VALUE", help=_SET_HELP)
def show_cmd(scenario, sets):
    """Print SCENARIO (a built-in name or a TOML file) fully resolved, as a file `run` accepts."""
    from .config import dumps

    _, doc = _load(scenario, sets)
    click.echo(dumps(doc), nl=False)


@main.command("validate")
@click.argument("file")
@click.option("--set", "sets", multiple=True, metavar="KEY=VALUE", help=_SET_HELP)
def validate_cmd(file, sets):
    """Check a scenario FILE (or built-in name) without running it; print what a run of it would
    hold in memory and write."""
    from .report.output import default_series_format, run_memory_estimate, run_size_estimate, size_text

    sc, _ = _load(file, sets)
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


@main.command("run")
@click.argument("scenario")
@click.option("--out", "out", type=click.Path(path_type=Path), default=None,
              help="Folder to write (default results/<scenario>-<timestamp>/); must not exist.")
@click.option("--controllers", default=None, metavar="NAMES",
              help="Comma-separated subset of the scenario's controllers (default: all).")
@click.option("--set", "sets", multiple=True, metavar="KEY=VALUE", help=_SET_HELP)
@click.option("--overwrite", is_flag=True, help="Replace an existing output folder (once the new one is complete).")
@click.option("--no-figures", is_flag=True, help="Skip figures and report.html (faster).")
@click.option("--max-memory", type=click.FloatRange(min=0, min_open=True), default=None, metavar="GB",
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
    not be written (the metrics are printed), 130 interrupted.
    """
    from .report.output import prepare as prepare_output
    from .report.output import write_run

    sc, doc = _load(scenario, sets)
    names = [c.name for c in sc.controllers]
    if controllers is not None:
        chosen = [c.strip() for c in controllers.split(",") if c.strip()]
        unknown = [c for c in chosen if c not in names]
        if unknown or not chosen:
            _bad_input(f"--controllers: unknown {unknown or chosen!r}; scenario {sc.name!r} has {', '.join(names)}")
        names = chosen
        doc = dict(doc, controllers=[c for c in doc["controllers"] if c["name"] in chosen])
    if out is None:
        out = default_folder(sc.name, time.strftime('%Y%m%d-%H%M%S'))
    if out.exists() and not overwrite:
        _bad_input(f"--out {out} exists; choose another folder or pass --overwrite")
    if out.exists() and not out.is_dir():
        _bad_input(f"--out {out} is a file, not a folder; it is not replaced")
    if out.exists() and overwrite:
        here, target = Path.cwd().resolve(), out.resolve()
        if here == target or target in here.parents:
            _bad_input(f"--out {out} is the folder you are in, or holds it: --overwrite would replace it; choose a "
                       f"folder of its own")
    from .report.output import default_series_format, memory_limit, run_memory_estimate, run_size_estimate, size_text

    if series == "parquet" and default_series_format() != "parquet":
        _bad_input("--series parquet needs pyarrow: pip install 'dualadapt[parquet]' (or --series csv)")
    series = series or default_series_format()
    need = run_memory_estimate(sc, names)
    limit = memory_limit(max_memory)
    if need > limit:
        _bad_input(f"this run would hold about {size_text(need)} in memory (T = {sc.t_final:g} s, "
                   f"{len(names)} controllers, a row every "
                   f"{sc.record_step:g} s); the limit is "
                   f"{size_text(limit)}: {_fewer_rows(sc, names, limit)}shorten t_final, run fewer --controllers, or "
                   f"raise --max-memory")
    _check_out(out, need_bytes=run_size_estimate(sc, names, figures=not no_figures, series=series))

    echo = (lambda *a, **k: None) if quiet else click.echo
    echo(sc.describe())
    t0 = time.perf_counter()
    if not quiet:
        click.echo(f"simulating {', '.join(names)} ...", err=True)
    timings: dict = {}
    results = sc.run(names, workers=_WORKERS, meanwhile=lambda: prepare_output(not no_figures), timings=timings)
    elapsed = time.perf_counter() - t0
    prepare_s = sum(t["prepare_s"] for t in timings.values())
    simulate_s = sum(t["simulate_s"] for t in timings.values())
    if not no_figures and not quiet:
        click.echo("drawing figures and the report ...", err=True)
    try:
        summary = write_run(out, sc, results, document=doc, figures=not no_figures, elapsed=elapsed,
                            overwrite=overwrite, workers=_WORKERS, timings=timings, series=series)
    except OSError as exc:  # (the partial folder is gone, or kept beside a racing run's; the numbers are not lost)
        from .metrics import compute_metrics
        from .report.output import RunConflict, _table

        click.echo(_table({name: compute_metrics(r) for name, r in results.items()}))
        if isinstance(exc, RunConflict):
            click.echo(f"error: {exc}", err=True)
        else:
            click.echo(f"error: the results could not be written to {out}: {_os_error(exc)}; the metrics are "
                       f"above, and nothing was left half-written", err=True)
        sys.exit(EXIT_ENVIRONMENT)
    echo("")
    echo(summary.table)
    from .report.output import folder_size

    echo(f"\nwrote {out}, {size_text(folder_size(out))}  (simulating {simulate_s:.2f} s, after {prepare_s:.2f} s "
         f"compiling or loading the closed loops; summed over the controllers, {elapsed:.2f} s on the clock)")
    if summary.skipped:
        echo(summary.skipped)
    elif summary.report is not None:
        echo(f"report: {summary.report}")
    diverged = [r.message for r in results.values() if not r.ok]
    for msg in diverged:
        click.echo(f"error: {msg}", err=True)
    sys.exit(EXIT_DIVERGED if diverged else EXIT_OK)


#: worker processes for a run's simulations and files (time series, figures): every CPU this process may use, at
#: most 8 (each worker holds ~90 MB)
_WORKERS = min(available_cpus(), 8)


def _study_options(fn):
    for opt in reversed([
        click.option("--set", "sets", multiple=True, metavar="KEY=VALUE", help=_SET_HELP),
        click.option("--controllers", default=None, metavar="NAMES",
                     help="Comma-separated subset of the scenario's controllers (default: all)."),
        click.option("--out", type=click.Path(path_type=Path), default=None,
                     help="Folder (default results/<kind>-<scenario>-...); the same command resumes there."),
        click.option("--workers", type=click.IntRange(min=1), default=None,
                     help="Local worker processes (default: all cores)."),
        click.option("--scheduler", default=None, metavar="ADDRESS",
                     help="Run on this Dask scheduler (tcp://host:8786) instead of local processes."),
        click.option("--dask-local", type=click.IntRange(min=1), default=None, metavar="N",
                     help="Start a local Dask cluster of N workers and run on it."),
        click.option("--no-figures", is_flag=True, help="Skip figures and report.html."),
        click.option("--max-memory", type=click.FloatRange(min=0, min_open=True), default=None, metavar="GB",
                     help="Refuse a study whose local workers are estimated to need more memory than this "
                          "together (default: half this machine's, at most 8 GB)."),
        click.option("--quiet", "-q", is_flag=True, help="Print nothing but errors."),
    ]):
        fn = opt(fn)
    return fn


def _fewer_rows(sc, names, limit: float) -> str:
    """The advice of a refusal for memory: the smallest ``record_every`` that fits, if one does."""
    from .report.output import record_every_to_fit

    k = record_every_to_fit(sc, names, limit)
    return "" if k is None else f"record fewer rows (--set record_every={k}: the metrics still use every step), "


def _check_study_memory(sc, workers: int, max_memory: float | None) -> None:
    """Refuse (exit 2) a study on local workers that would hold more than the limit: each worker
    holds one run at a time (the largest controller's, about as a ``run`` of it would)."""
    from .report.output import memory_limit, run_memory_estimate, size_text

    names = [c.name for c in sc.controllers]
    largest = max(names, key=lambda name: run_memory_estimate(sc, [name]))
    each = run_memory_estimate(sc, [largest])
    limit = memory_limit(max_memory)
    if workers * each <= limit:
        return
    _bad_input(f"this study's {workers} workers would hold about {size_text(workers * each)} in memory (each runs "
               f"one sample at a time, {largest} the largest: about {size_text(each)}, T = {sc.t_final:g} s, a row "
               f"every {sc.record_step:g} s); the limit is {size_text(limit)}: "
               f"{_fewer_rows(sc, [largest], limit / workers)}use fewer --workers, shorten t_final, or raise "
               f"--max-memory")


def _run_study(kind, scenario, sets, controllers, out, workers, scheduler, dask_local, no_figures, quiet, make,
               max_memory=None):
    from .studies import montecarlo as mc

    mc.keep_freed_memory()  # this process is ours: with one worker, the runs happen here

    sc, doc = _load(scenario, sets)
    if controllers is not None:
        chosen = [c.strip() for c in controllers.split(",") if c.strip()]
        names = [c["name"] for c in doc["controllers"]]
        unknown = [c for c in chosen if c not in names]
        if unknown or not chosen:
            _bad_input(f"--controllers: unknown {unknown or chosen!r}; scenario {sc.name!r} has {', '.join(names)}")
        doc = dict(doc, controllers=[c for c in doc["controllers"] if c["name"] in chosen])
    if scheduler and dask_local:
        _bad_input("give --scheduler or --dask-local, not both")
    from .config import ScenarioError

    try:
        spec = make(mc, doc)
    except (mc.StudyError, ScenarioError) as exc:
        _bad_input(str(exc))
    if out is None:
        out = default_folder(kind, sc.name, spec.fingerprint())
    if not (scheduler or dask_local):
        from .config import build, validate

        _check_study_memory(build(validate(spec.document)), min(workers or available_cpus(), spec.n_samples),
                            max_memory)
    _check_out(out)
    pool = None
    try:
        if scheduler or dask_local:
            pool = mc.DaskPool(scheduler, dask_local)
    except (mc.StudyError, mc.PoolError) as exc:
        _bad_input(str(exc))
    t0 = time.perf_counter()
    bar = None
    state = {"start": None}

    def progress(done, total):
        nonlocal bar
        if quiet:
            return
        if bar is None:
            bar = click.progressbar(length=total, label=f"{kind} {sc.name}", show_eta=True, show_pos=True,
                                    file=sys.stderr)
            bar.__enter__()
            state["start"] = done
            bar.update(done)
        else:
            bar.update(done - bar.pos)

    try:
        table = mc.run_study(spec, out, pool=pool, workers=workers, progress=progress)
    except mc.StudyError as exc:
        _bad_input(str(exc))
    finally:
        if bar is not None:
            bar.__exit__(None, None, None)
        if pool is not None:
            pool.close()
    elapsed = time.perf_counter() - t0
    n_joints = sc.plant.n_joints
    summary = mc.summarize(table, n_joints)
    if not no_figures:
        try:
            from .studies.figures import write_study_figures
        except ImportError:
            click.echo("figures and report.html skipped: they need matplotlib (pip install 'dualadapt[plot]')",
                       err=True)
        else:
            from .report.output import folder_lock
            from .studies.report import write_study_report

            with folder_lock(out):  # (two commands ending on one folder draw one after the other)
                figs = write_study_figures(out, table, spec, n_joints)
                write_study_report(out, spec, summary, figs, n_joints, elapsed, table)
    if not quiet:
        if spec.grid:
            from .studies.sweeps import format_sweep, sweep_rows

            click.echo(format_sweep(sweep_rows(table, spec, n_joints), n_joints))
        else:
            click.echo(mc.format_summary(summary, n_joints))
        from .report.output import folder_size, size_text

        runs = sum(len(spec.runs_at(i)) for i in range(spec.n_samples))
        click.echo(f"\n{spec.n_samples} {'grid points' if spec.grid else 'samples'} x {len(doc['controllers'])} "
                   f"controllers ({runs} simulations) in {out}, {size_text(folder_size(out))}  ({elapsed:.1f} s)")


@main.command("montecarlo")
@click.argument("scenario")
@click.option("--n", "n", type=click.IntRange(min=1), required=True, help="Number of samples.")
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True, help="Seed of the draws.")
@click.option("--perturb", multiple=True, metavar="KEY=DIST:SPREAD[:rel|abs]",
              help="Perturb one value of the true arm, e.g. robot.physical.me=normal:0.2:rel or "
                   "initial.q=uniform:0.1:abs (repeatable; default: the scenario's [montecarlo] perturb list).")
@_study_options
def montecarlo_cmd(scenario, n, seed, perturb, sets, controllers, out, workers, scheduler, dask_local, no_figures,
                   max_memory, quiet):
    """Run every controller of SCENARIO on N perturbed arms; stream a table, resume, summarise.

    Keeps every row in study.sqlite as runs finish; at the end writes table.csv (and table.parquet
    with pyarrow), summary.csv, study.json, figures/ and report.html.  Running the same command
    again resumes, and two commands on one folder share the work: no sample is run twice.
    """
    def make(mc, doc):
        pert = list(perturb) or list((doc.get("montecarlo") or {}).get("perturb", []))
        if not pert:
            raise mc.StudyError("no perturbation: give --perturb KEY=DIST:SPREAD or a [montecarlo] perturb list")
        return mc.make_spec(doc, seed=seed, n=n, perturb=pert)

    _run_study("montecarlo", scenario, sets, controllers, out, workers, scheduler, dask_local, no_figures, quiet, make,
               max_memory)


@main.command("sweep")
@click.argument("scenario")
@click.option("--vary", multiple=True, required=True, metavar="KEY=V1,V2,...",
              help="Values of one key, e.g. controllers.dual.gains.kd=20,50,100 (repeat for a grid).")
@_study_options
def sweep_cmd(scenario, vary, sets, controllers, out, workers, scheduler, dask_local, no_figures, max_memory, quiet):
    """Run every controller of SCENARIO over the grid of the --vary values.

    Prints one row per grid point and controller (the swept values that change it, the
    second-half error per joint, the worst error after 5 s and peak torque), sorted, the best
    marked; plots each metric against the swept value (a heat map for two keys).  A controller
    that no swept key changes is run once.  Same files and resuming as montecarlo.
    """
    _run_study("sweep", scenario, sets, controllers, out, workers, scheduler, dask_local, no_figures, quiet,
               lambda mc, doc: mc.make_spec(doc, vary=vary), max_memory)


@main.group("study")
def study_group():
    """Long studies (minutes), written to a folder like `run`."""


@study_group.command("drift")
@click.option("--out", type=click.Path(path_type=Path), default=None,
              help="Folder to write (default results/drift-<timestamp>/); must not exist.")
@click.option("--t-final", type=click.FloatRange(min=10.0), default=300.0, show_default=True,
              help="Simulated time of each run, s.")
@click.option("--seed", type=click.IntRange(min=0), default=3, show_default=True, help="Sensor noise seed.")
@click.option("--overwrite", is_flag=True, help="Replace an existing output folder.")
def drift_cmd(out, t_final, seed, overwrite):
    """Estimate drift under sensor noise: the plain adaptive laws against sigma-modification, a dead
    zone, projection and all three, on the paper's arm at 1 kHz for a long horizon."""
    try:
        from .studies.drift import run_drift_study
    except ImportError:
        _bad_input("the study draws figures: pip install 'dualadapt[plot]'")
    if out is None:
        out = Path("results") / f"drift-{time.strftime('%Y%m%d-%H%M%S')}"
    if out.exists() and not overwrite:
        _bad_input(f"--out {out} exists; choose another folder or pass --overwrite")
    _check_out(out)
    rows = run_drift_study(out, t_final=t_final, seed=seed, overwrite=overwrite,
                           progress=lambda msg: click.echo(msg, err=True))
    from .studies.drift import format_table

    click.echo(format_table(rows, t_final))
    click.echo(f"wrote {out}")


@study_group.command("learning")
@click.option("--out", type=click.Path(path_type=Path), default=None,
              help="Folder to write (default results/learning-<timestamp>/); must not exist.")
@click.option("--t-final", type=click.FloatRange(min=2.0), default=20.0, show_default=True,
              help="Simulated time of each run, s.")
@click.option("--workers", type=click.IntRange(min=1), default=None,
              help="Processes to run on (default: every CPU this process may use).")
@click.option("--overwrite", is_flag=True, help="Replace an existing output folder.")
def learning_cmd(out, t_final, workers, overwrite):
    """Which law learns the arm and its friction: the gradient (Slotine-Li) and dual laws against
    composite adaptation and friction columns, on the paper's reference and an exciting one, with
    and without friction, and in a realistic digital loop with LuGre friction.  Writes
    learning.json, learning.md, the figures and report.html."""
    try:
        import matplotlib  # noqa: F401

        from .learning.report import format_table
        from .learning.study import run_learning_study
    except ImportError:
        _bad_input("the study draws figures: pip install 'dualadapt[plot]'")
    if out is None:
        out = Path("results") / f"learning-{time.strftime('%Y%m%d-%H%M%S')}"
    if out.exists() and not overwrite:
        _bad_input(f"--out {out} exists; choose another folder or pass --overwrite")
    _check_out(out)
    t0 = time.perf_counter()
    doc = run_learning_study(out, t_final=t_final, workers=workers or available_cpus(), overwrite=overwrite,
                             progress=lambda msg: click.echo(msg, err=True))
    click.echo(format_table(doc), nl=False)
    click.echo(f"wrote {out / 'report.html'} ({time.perf_counter() - t0:.0f} s)")


@main.command("tune")
@click.argument("scenario")
@click.option("--controller", "controller", required=True, metavar="NAME", help="The scenario's controller to tune.")
@click.option("--trials", type=click.IntRange(min=1), default=200, show_default=True,
              help="Finished trials to reach (a resumed study counts those it has).")
@click.option("--out", type=click.Path(path_type=Path), default=None,
              help="Study folder (default results/tune-<scenario>-<controller>/); the same folder resumes the study.")
@click.option("--workers", type=click.IntRange(min=1), default=None,
              help="Processes running trials (default: every CPU this process may use).")
@click.option("--robust", type=click.IntRange(min=0), default=0, show_default=True, metavar="M",
              help="Score each trial on the scenario and M arms perturbed by its [montecarlo] perturbations, by a "
                   "quantile of the runs ([tune] quantile, default 0.9).")
@click.option("--objective", "objectives", multiple=True, metavar="METRIC",
              help="An objective (a metric name, worst joint), repeatable; default rms_error_second_half and "
                   "rms_torque.")
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the sampler and the perturbed arms.")
@click.option("--scheduler", default=None, metavar="ADDRESS",
              help="Run the trials on this Dask scheduler (tcp://host:8786), --workers at a time (default 8).")
@click.option("--dask-local", type=click.IntRange(min=1), default=None, metavar="N",
              help="Run the trials on a local Dask cluster of N worker processes.")
@click.option("--set", "sets", multiple=True, metavar="KEY=VALUE", help=_SET_HELP)
def tune_cmd(scenario, controller, trials, out, workers, robust, objectives, seed, scheduler, dask_local, sets):
    """Tune CONTROLLER's gains on SCENARIO: a multi-objective Optuna study (tracking against torque by
    default) over every gain, log-scaled from a tenth to ten times the scenario's value unless the
    scenario's [tune] table gives ranges.  Writes the study (study.db, resumable: run the same
    command again), trials.csv, the Pareto front (pareto.csv, pareto.png), best.toml (the scenario
    with the chosen gains: `dualadapt run best.toml` re-runs them) and report.html.

    Exit status: 0 done, 2 bad input (nothing run)."""
    try:
        import optuna  # noqa: F401
    except ImportError:
        _bad_input("tuning needs Optuna: pip install 'dualadapt[tune]'")
    from .tuning.report import format_summary
    from .tuning.setup import TuneError, make_setup
    from .tuning.study import run_tuning

    sc, doc = _load(scenario, sets)
    try:
        setup = make_setup(doc, controller, robust=robust, objectives=objectives or None, seed=seed)
    except TuneError as exc:
        _bad_input(str(exc))
    if out is None:
        out = default_folder("tune", sc.name, controller)
    if out.exists() and (not out.is_dir() or (any(out.iterdir()) and not (out / "study.db").exists())):
        _bad_input(f"--out {out} exists and holds no tuning study; choose another folder")
    _check_out(out)
    click.echo(f"tuning {controller} on {sc.name}: " + ", ".join(f"{g.name} in [{g.low:.3g}, {g.high:.3g}]"
                                                           + (" (x the scenario's)" if g.factor else "")
                                                           for g in setup.gains), err=True)
    if scheduler and dask_local:
        _bad_input("give --scheduler or --dask-local, not both")
    pool = None
    if scheduler or dask_local:
        from .studies.pools import DaskPool, PoolError

        try:
            pool = DaskPool(scheduler, dask_local)
        except PoolError as exc:
            _bad_input(str(exc))
        workers = workers or (dask_local or 8)
    try:
        summary = run_tuning(out, setup, trials=trials, workers=workers or available_cpus(), seed=seed,
                             progress=lambda line: click.echo("\r" + line, nl=False, err=True), original=doc,
                             pool=pool)
    except TuneError as exc:
        _bad_input(str(exc))
    finally:
        if pool is not None:
            pool.close()
    click.echo("", err=True)
    click.echo(format_summary(summary))
    click.echo(f"wrote {out / 'best.toml'} and {out / 'report.html'}")


@main.command("excite")
@click.argument("scenario")
@click.option("--out", "out", type=click.Path(path_type=Path), required=True,
              help="Scenario file to write (TOML): SCENARIO with the exciting reference; must not exist.")
@click.option("--harmonics", default=5, show_default=True, type=click.IntRange(1, 20),
              help="Harmonics of the Fourier series.")
@click.option("--period", default=10.0, show_default=True, type=click.FloatRange(min=0.0, min_open=True),
              help="Fundamental period (s).")
@click.option("--q-range", default=1.0, show_default=True, type=click.FloatRange(min=0.0, min_open=True),
              help="Largest |q - centre| (rad); the centre is the mean of SCENARIO's reference.")
@click.option("--dq-max", default=1.5, show_default=True, type=click.FloatRange(min=0.0, min_open=True),
              help="Largest |dq| (rad/s).")
@click.option("--ddq-max", default=3.0, show_default=True, type=click.FloatRange(min=0.0, min_open=True),
              help="Largest |ddq| (rad/s^2).")
@click.option("--friction", is_flag=True, help="Also excite the viscous and Coulomb friction columns.")
@click.option("--seed", default=0, show_default=True, type=int, help="Seed of the optimiser's starts.")
@click.option("--set", "sets", multiple=True, metavar="KEY=VALUE", help=_SET_HELP)
@click.option("--overwrite", is_flag=True, help="Replace an existing --out file.")
def excite_cmd(scenario, out, harmonics, period, q_range, dq_max, ddq_max, friction, seed, sets, overwrite):
    """Write SCENARIO with a reference that excites its arm's parameters: the finite Fourier series
    of Swevers et al. (1997) whose coefficients minimise the condition number of the stacked
    regressor within the position, velocity and acceleration limits (SciPy).  The initial state is
    set on the new reference.  Prints the condition number of SCENARIO's reference and of the
    new one over the horizon.

    Exit status: 0 done, 2 bad input (nothing written), 3 the file could not be written."""
    import numpy as np

    from .config import dumps
    from .learning.excitation import ExcitationLimits, condition_number, exciting_reference

    if out.exists() and not overwrite:
        _bad_input(f"--out {out} exists; choose another file or pass --overwrite")
    if out.exists() and out.is_dir():
        _bad_input(f"--out {out} is a folder; give a file name such as {out / 'exciting.toml'}")
    if not out.parent.is_dir():
        _bad_input(f"--out {out}: the folder {out.parent} does not exist")
    _check_out(out.parent)
    sc, doc = _load(scenario, sets)
    model, horizon = sc.plant.model, sc.t_final
    samples = max(200, int(20 * horizon))
    centre = sc.reference.sample(np.linspace(0.0, horizon, samples))[0].mean(axis=0)
    limits = ExcitationLimits(centre=centre, q_range=q_range, dq_max=dq_max, ddq_max=ddq_max)
    before = condition_number(model, sc.reference, period=horizon, samples=samples, friction=friction)
    click.echo(f"optimising {2 * model.n_joints * harmonics} Fourier coefficients ...", err=True)
    ref, _ = exciting_reference(model, limits=limits, harmonics=harmonics, period=period, friction=friction,
                                seed=seed)
    after = condition_number(model, ref, period=horizon, samples=samples, friction=friction)
    q, dq, _ = ref(0.0)
    doc = dict(doc, name=f"{doc['name']}-exciting",
               reference={"kind": "sum_of_sines", "amplitudes": ref.amplitudes.tolist(),
                          "frequencies": ref.frequencies.tolist(), "phases": ref.phases.tolist(),
                          "offset": ref.offset.tolist()},
               initial={"q": q.tolist(), "dq": dq.tolist()})
    text = (f"# {sc.name} with an exciting reference (dualadapt excite): condition number "
            f"{after:.4g} against {before:.4g}\n" + dumps(doc))
    tmp = out.with_name(f".{out.name}.partial")
    try:
        tmp.write_text(text, encoding="utf-8")
        tmp.replace(out)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        click.echo(f"error: cannot write {out}: {exc.strerror or exc}", err=True)
        sys.exit(EXIT_ENVIRONMENT)
    what = "stacked regressor" + (" with friction columns" if friction else "")
    click.echo(f"condition number of the {what} over {horizon:g} s: {sc.reference.describe()}: {before:.4g}; "
               f"exciting reference: {after:.4g}")
    click.echo(f"wrote {out}")


@main.command("bench")
@click.option("--repeat", type=click.IntRange(1, 1000), default=7, show_default=True,
              help="Timed runs per controller.")
@click.option("--json", "json_path", type=click.Path(path_type=Path), default=None,
              help="Also write the figures as JSON to this file.")
@click.option("--no-cold", is_flag=True, help="Skip the fresh-process (cold start) measurements.")
@click.option("--montecarlo", "mc_samples", type=click.IntRange(min=0), default=200, show_default=True,
              help="Monte-Carlo samples of the paper (dual + ctc) timed on 1 and 2 workers; 0 skips.")
@click.option("--baseline", type=click.Path(path_type=Path), default=None, metavar="DIR",
              help="Also time this checkout against another one (e.g. `git worktree add ../baseline <commit>`): "
                   "warm runs, step API, Panda and the cold first `run paper`, in fresh processes, alternated.")
@click.option("--rounds", type=click.IntRange(1, 100), default=3, show_default=True,
              help="With --baseline: fresh processes per side (the best of each is compared).")
@click.option("--studies", is_flag=True,
              help="Also time `dualadapt study learning` (with an empty compilation cache and a filled one) and "
                   "`dualadapt tune paper --controller dual --trials 200` in fresh processes (a few minutes).")
def bench_cmd(repeat, json_path, no_cold, mc_samples, baseline, rounds, studies):
    """Time the simulator against a NumPy loop, solve_ivp and two hand-written numba loops (the
    calibration loop and the fused dual law), measured in the same run."""
    from .bench.compare import check_checkout, compare_checkouts, format_comparison
    from .bench.report import check_json_path, format_report, write_json
    from .bench.run import run_benchmarks

    try:
        if json_path is not None:
            check_json_path(json_path)
        if baseline is not None:
            check_checkout(baseline)
    except ValueError as err:
        _bad_input(str(err))
    data = run_benchmarks(repeat=repeat, cold=not no_cold, mc_samples=mc_samples, studies=studies)
    click.echo(format_report(data))  # first: a failed write below does not lose the figures
    if baseline is not None:
        data["comparison"] = compare_checkouts(baseline, rounds=rounds, repeat=repeat, cold=not no_cold)
        click.echo("\n" + format_comparison(data["comparison"]))
    if json_path is not None:
        click.echo(f"wrote {write_json(data, json_path)}")
