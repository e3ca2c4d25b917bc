"""The commands that improve or measure: ``tune`` (a controller's gains, an Optuna study),
``excite`` (a reference that excites the arm's parameters) and ``bench`` (the simulator timed
against baselines)."""

from __future__ import annotations

import sys
from pathlib import Path

import click

from .._forked import available_cpus
from ..report.output import default_folder
from .common import EXIT_ENVIRONMENT, SET_HELP, FiniteRange, bad_input, check_out, load

__all__ = ["tune_cmd", "excite_cmd", "bench_cmd"]


@click.command("tune")
@click.argument("scenario")
@click.option("--controller", "controller", required=True, metavar="NAME", help="The scenario's controller to tune.")
@click.option("--trials", type=click.IntRange(min=1, max=1_000_000), default=200, show_default=True,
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
@click.option("--set", "sets", multiple=True, metavar="KEY=VALUE", help=SET_HELP)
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
        bad_input("tuning needs Optuna: pip install 'dualadapt[tune]'")
    from ..tuning.report import format_summary
    from ..tuning.setup import TuneError, make_setup
    from ..tuning.study import run_tuning

    sc, doc = load(scenario, sets)
    try:
        setup = make_setup(doc, controller, robust=robust, objectives=objectives or None, seed=seed)
    except TuneError as exc:
        bad_input(str(exc))
    if out is None:
        out = default_folder("tune", sc.name, controller)
    if out.exists() and (not out.is_dir() or (any(out.iterdir()) and not (out / "study.db").exists())):
        bad_input(f"--out {out} exists and holds no tuning study; choose another folder")
    check_out(out, need_bytes=300_000 + 10_000 * trials)  # (the study, ~10 kB a trial, its figures and report)
    click.echo(f"tuning {controller} on {sc.name}: " + ", ".join(f"{g.name} in [{g.low:.3g}, {g.high:.3g}]"
                                                           + (" (x the scenario's)" if g.factor else "")
                                                           for g in setup.gains), err=True)
    if scheduler and dask_local:
        bad_input("give --scheduler or --dask-local, not both")
    pool = None
    if scheduler or dask_local:
        from ..studies.pools import DaskPool, PoolError

        try:
            pool = DaskPool(scheduler, dask_local)
        except PoolError as exc:
            bad_input(str(exc))
        workers = workers or (dask_local or 8)
    try:
        summary = run_tuning(out, setup, trials=trials, workers=workers or available_cpus(), seed=seed,
                             progress=lambda line: click.echo("\r" + line, nl=False, err=True), original=doc,
                             pool=pool)
    except TuneError as exc:
        bad_input(str(exc))
    finally:
        click.echo("", err=True)  # (ends the progress line, also before an error)
        if pool is not None:
            pool.close()
    click.echo(format_summary(summary))
    click.echo(f"wrote {out / 'best.toml'} and {out / 'report.html'}")


@click.command("excite")
@click.argument("scenario")
@click.option("--out", "out", type=click.Path(path_type=Path), required=True,
              help="Scenario file to write (TOML): SCENARIO with the exciting reference; must not exist.")
@click.option("--harmonics", default=5, show_default=True, type=click.IntRange(1, 20),
              help="Harmonics of the Fourier series.")
@click.option("--period", default=10.0, show_default=True, type=FiniteRange(min=0.0, min_open=True),
              help="Fundamental period (s).")
@click.option("--q-range", default=1.0, show_default=True, type=FiniteRange(min=0.0, min_open=True),
              help="Largest |q - centre| (rad); the centre is the mean of SCENARIO's reference.")
@click.option("--dq-max", default=1.5, show_default=True, type=FiniteRange(min=0.0, min_open=True),
              help="Largest |dq| (rad/s).")
@click.option("--ddq-max", default=3.0, show_default=True, type=FiniteRange(min=0.0, min_open=True),
              help="Largest |ddq| (rad/s^2).")
@click.option("--friction", is_flag=True, help="Also excite the viscous and Coulomb friction columns.")
@click.option("--seed", default=0, show_default=True, type=int, help="Seed of the optimiser's starts.")
@click.option("--set", "sets", multiple=True, metavar="KEY=VALUE", help=SET_HELP)
@click.option("--overwrite", is_flag=True, help="Replace an existing --out file.")
def excite_cmd(scenario, out, harmonics, period, q_range, dq_max, ddq_max, friction, seed, sets, overwrite):
    """Write SCENARIO with a reference that excites its arm's parameters: the finite Fourier series
    of Swevers et al. (1997) whose coefficients minimise the condition number of the stacked
    regressor within the position, velocity and acceleration limits (SciPy).  The initial state is
    set on the new reference.  Prints the condition number of SCENARIO's reference and of the
    new one over the horizon.

    Exit status: 0 done, 2 bad input (nothing written), 3 the file could not be written."""
    import numpy as np

    from ..config import dumps
    from ..learning.excitation import ExcitationLimits, condition_number, exciting_reference, structural_rank

    if out.exists() and not overwrite:
        bad_input(f"--out {out} exists; choose another file or pass --overwrite")
    if out.exists() and out.is_dir():
        bad_input(f"--out {out} is a folder; give a file name such as {out / 'exciting.toml'}")
    if not out.parent.is_dir():
        bad_input(f"--out {out}: the folder {out.parent} does not exist")
    check_out(out.parent)
    sc, doc = load(scenario, sets)
    model, horizon = sc.plant.model, sc.t_final
    samples = max(200, int(20 * horizon))
    centre = sc.reference.sample(np.linspace(0.0, horizon, samples))[0].mean(axis=0)
    limits = ExcitationLimits(centre=centre, q_range=q_range, dq_max=dq_max, ddq_max=ddq_max)
    rank = structural_rank(model, friction=friction)
    before = condition_number(model, sc.reference, period=horizon, samples=samples, friction=friction, rank=rank)
    click.echo(f"optimising {2 * model.n_joints * harmonics} Fourier coefficients ...", err=True)
    try:
        ref, _ = exciting_reference(model, limits=limits, harmonics=harmonics, period=period, friction=friction,
                                    seed=seed)
    except ValueError as exc:  # (limits no reference meets)
        bad_input(str(exc))
    after = condition_number(model, ref, period=horizon, samples=samples, friction=friction, rank=rank)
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
    columns = model.n_params + (2 * model.n_joints if friction else 0)
    what = "stacked regressor" + (" with friction columns" if friction else "") + (
        f" over the {rank} of its {columns} directions a motion can excite" if rank < columns else "")
    click.echo(f"condition number of the {what} over {horizon:g} s: {sc.reference.describe()}: {before:.4g}; "
               f"exciting reference: {after:.4g}")
    click.echo(f"wrote {out}")


@click.command("bench")
@click.option("--repeat", type=click.IntRange(1, 1000), default=7, show_default=True,
              help="Timed runs per controller.")
@click.option("--json", "json_path", type=click.Path(path_type=Path), default=None,
              help="Also write the figures as JSON to this file.")
@click.option("--no-cold", is_flag=True, help="Skip the fresh-process (cold start) measurements.")
@click.option("--montecarlo", "mc_samples", type=click.IntRange(min=0), default=200, show_default=True,
              help="Monte-Carlo samples of the paper (dual + ctc) timed on 1 and 2 workers (alternated, best of "
                   "3, with the machine's load), and a sample's cost against its simulations'; 0 skips.")
@click.option("--baseline", type=click.Path(path_type=Path), default=None, metavar="DIR",
              help="Also time this checkout against another one (e.g. `git worktree add ../baseline <commit>`): "
                   "warm runs, step API, Panda and the cold first `run paper`, in fresh processes, alternated.")
@click.option("--rounds", type=click.IntRange(1, 100), default=3, show_default=True,
              help="With --baseline: fresh processes per side (the best of each is compared).")
@click.option("--ab-montecarlo", "ab_samples", type=click.IntRange(0, 100_000), default=1000, show_default=True,
              help="With --baseline: also time the whole `dualadapt montecarlo paper --n N --controllers dual,ctc` "
                   "(figures included) on each side, alternated, with the machine's load; 0 skips.")
@click.option("--realtime-seconds", type=click.FloatRange(0, 3600), default=60.0, show_default=True,
              help="Each run of the real-time harness (the dual controller's C step and the compiled plant at "
                   "1 kHz in a POSIX thread, on the two-link arm and the Panda); 0 skips them.")
@click.option("--studies", is_flag=True,
              help="Also time `dualadapt study learning` (with an empty compilation cache and a filled one) and "
                   "`dualadapt tune paper --controller dual --trials 200` in fresh processes (a few minutes).")
@click.option("--no-identification", is_flag=True,
              help="Skip `dualadapt identify` and `replay` on a simulated 20,000-sample Panda log.")
@click.option("--gaz-log", type=click.Path(exists=True, dir_okay=False, path_type=Path), default=None,
              help="Also identify and replay the real Panda log of Gaz et al. (converted to .npz by "
                   "docs/scripts/gaz_log.py; docs/identification.md).")
@click.option("--no-geometry", is_flag=True,
              help="Skip the Panda's step API for each adaptive law (Euclidean, natural, log-Cholesky).")
def bench_cmd(repeat, json_path, no_cold, mc_samples, baseline, rounds, ab_samples, realtime_seconds, studies,
              no_identification, gaz_log, no_geometry):
    """Time the simulator against a NumPy loop, solve_ivp and two hand-written numba loops (the
    calibration loop and the fused dual law), measured in the same run."""
    from ..bench.compare import check_checkout, compare_checkouts, format_comparison
    from ..bench.report import check_json_path, format_report, write_json
    from ..bench.run import run_benchmarks

    try:
        if json_path is not None:
            check_json_path(json_path)
        if baseline is not None:
            check_checkout(baseline)
    except ValueError as err:
        bad_input(str(err))
    data = run_benchmarks(repeat=repeat, cold=not no_cold, mc_samples=mc_samples, studies=studies,
                          realtime_seconds=realtime_seconds, identification=not no_identification, gaz_log=gaz_log,
                          geometry=not no_geometry)
    click.echo(format_report(data))  # first: a failed write below does not lose the figures
    if baseline is not None:
        data["comparison"] = compare_checkouts(baseline, rounds=rounds, repeat=repeat, cold=not no_cold,
                                               montecarlo=ab_samples)
        click.echo("\n" + format_comparison(data["comparison"]))
    if json_path is not None:
        click.echo(f"wrote {write_json(data, json_path)}")
