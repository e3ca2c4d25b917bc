"""``dualadapt identify`` and ``dualadapt replay``: a robot learnt from its own log, in batch and online."""

from __future__ import annotations

import sys
from pathlib import Path

import click
import numpy as np

from ..report.output import default_folder
from .common import EXIT_ENVIRONMENT, SET_HELP, FiniteRange, bad_input, check_out, load, os_error

__all__ = ["identify_cmd", "replay_cmd"]


def _setup(command, robot, sets, log_path, friction, out, overwrite):
    """``(scenario, log, friction, out)`` of a command on a log; exit 2 on a fault."""
    try:
        import cvxpy  # noqa: F401
    except ImportError:
        bad_input("identification needs cvxpy: pip install 'dualadapt[identify]'")
    from ..friction import SigmoidFriction
    from ..identification import LogError, load_log

    sc, _ = load(robot, sets)
    model = sc.plant.model
    out = out if out is not None else default_folder(command, sc.name)
    if out.exists() and not overwrite:
        bad_input(f"--out {out} exists; choose another folder or pass --overwrite")
    check_out(out)
    if friction is None:
        friction = "sigmoid" if isinstance(sc.plant.friction, SigmoidFriction) else "viscous_coulomb"
    joints = getattr(model, "joint_names", None)
    if not joints or model.n_params % 10:
        bad_input(f"{robot}: identification needs a URDF robot (rigid bodies of 10 inertial parameters each); "
                  f"its model is {type(model).__name__}")
    pm = getattr(model, "pinocchio_model", None)
    revolute = None
    if pm is not None:  # (a prismatic or an unbounded joint may sweep more than a turn)
        kinds = [pm.joints[i].shortname() for i in range(1, pm.njoints)]
        revolute = [k.startswith("JointModelR") and "UB" not in k and "Unbounded" not in k for k in kinds]
    try:
        log = load_log(log_path, joints, revolute=revolute)
    except LogError as exc:
        bad_input(str(exc))
    click.echo(f"log: {log.describe()}", err=True)
    return sc, log, friction, out


@click.command("identify")
@click.argument("robot")
@click.option("--log", "log_path", required=True, type=click.Path(path_type=Path),
              help="The log: CSV or Parquet (columns t, q_1..q_n, optional dq_1..dq_n, tau_1..tau_n, or "
                   "q_<joint name>...), .npz (arrays t, q, tau, optional dq, joint_names), or a ROS 1 .bag or "
                   "ROS 2 bag folder of sensor_msgs/JointState (the logs extra).")
@click.option("--friction", type=click.Choice(["viscous_coulomb", "sigmoid"]), default=None,
              help="Friction columns per joint: viscous + Coulomb + offset, or the sigmoid of Gaz et al. (its "
                   "steepness and offset from ROBOT's [friction], amplitude fitted). Default: sigmoid where "
                   "ROBOT's friction is one, else viscous_coulomb.")
@click.option("--held-out", type=FiniteRange(0.05, 0.8), default=0.3, show_default=True,
              help="Fraction at the end of the log kept out of the fits, to judge them.")
@click.option("--cutoff", type=FiniteRange(0.0, min_open=True), default=None, metavar="HZ",
              help="Cut-off of the zero-phase low-pass (default: chosen from the log's spectrum, printed).")
@click.option("--prior-weight", type=FiniteRange(0.0, min_open=True), default=100.0, show_default=True,
              help="Weight of the consistent fit's log-det prior toward ROBOT's own parameters, in weighted "
                   "samples: it decides the directions the log leaves free.")
@click.option("--out", type=click.Path(path_type=Path), default=None,
              help="Output folder (default results/identify-<robot>/).")
@click.option("--no-figures", is_flag=True, help="Skip torque.png.")
@click.option("--overwrite", is_flag=True, help="Replace an existing output folder.")
@click.option("--set", "sets", multiple=True, metavar="KEY=VALUE", help=SET_HELP)
def identify_cmd(robot, log_path, friction, held_out, cutoff, prior_weight, out, no_figures, overwrite, sets):
    """Identify ROBOT (a built-in scenario or a scenario file with a URDF robot) from a log of its
    joint positions and torques: the identifiable parameters (rank and condition number of the
    stacked regressor), an unconstrained least-squares fit, and a physically consistent fit (every
    body's pseudo-inertia positive definite, a log-det prior toward ROBOT's own parameters; cvxpy
    with Clarabel), each judged by its residual torque on the held-out end of the log.

    Writes identified.json, residuals.csv, identified.toml (the consistent fit as model_params and a
    [friction] table), identified.urdf and identified.xml (the robot with the consistent fit's
    inertials, as a URDF and as the MuJoCo plant's MJCF), torque.png and report.html to --out.

    Exit status: 0 done, 2 bad input or a log that cannot identify the robot (nothing written),
    3 the results could not be written, 4 an unexpected error, 130 interrupted."""
    from ..identification import LogError, identify
    from ..identification.output import residual_table, write_identification

    sc, log, friction, out = _setup("identify", robot, sets, log_path, friction, out, overwrite)
    model = sc.plant.model
    try:
        ident = identify(model, log, friction=friction, plant_friction=sc.plant.friction, held_out=held_out,
                         cutoff=cutoff, prior_weight=prior_weight, robot=sc.name)
    except (LogError, ValueError) as exc:
        bad_input(str(exc))
    click.echo(f"signals: {ident.signals.describe()}", err=True)
    click.echo(f"stacked regressor: rank {ident.rank} of {len(ident.fits['urdf'].x)} columns (the robot's "
               f"{ident.structural_rank}), condition number {ident.condition_number:.4g}; consistent fit by "
               f"{ident.solver}")
    click.echo("residual torque RMS, N m:")
    click.echo(residual_table(ident))
    try:
        notes = write_identification(ident, out, overwrite=overwrite, figures=not no_figures, model=model)
    except OSError as exc:
        click.echo(f"error: cannot write {out}: {os_error(exc)}", err=True)
        sys.exit(EXIT_ENVIRONMENT)
    for note in notes:
        click.echo(f"note: {note}", err=True)
    click.echo(f"wrote {out}")


@click.command("replay")
@click.argument("robot")
@click.option("--log", "log_path", required=True, type=click.Path(path_type=Path),
              help="The log, as for dualadapt identify.")
@click.option("--controller", default=None, metavar="NAME",
              help="Start from this controller's model and, where it has a composite_adaptation term, take its "
                   "filter, weight, gain and forgetting (default: ROBOT's own parameters, no forgetting).")
@click.option("--friction", type=click.Choice(["viscous_coulomb", "sigmoid"]), default=None,
              help="Friction columns per joint, as for dualadapt identify.")
@click.option("--held-out", type=FiniteRange(0.05, 0.8), default=0.3, show_default=True,
              help="Fraction at the end of the log the estimate at its start is judged on.")
@click.option("--filter", "lamf", type=FiniteRange(0.0, min_open=True), default=None, metavar="RAD_S",
              help="The momentum filter's lambda_f (default 10, or the controller's).")
@click.option("--initial-gain", type=FiniteRange(0.0, min_open=True), default=None,
              help="P(0) = this times I (default 1, or the controller's).")
@click.option("--forgetting", type=FiniteRange(0.0), default=None, metavar="PER_S",
              help="lambda_0 of bounded-gain forgetting (default 0, or the controller's).")
@click.option("--prior", type=FiniteRange(0.0, min_open=True), default=0.01, show_default=True, metavar="NM2",
              help="Weight of the log-det prior toward ROBOT's own parameters: the variance of the prediction "
                   "error (N^2 m^2) one sample of the prior is worth; of the order of the log's (0.01 for 0.1 N m).")
@click.option("--out", type=click.Path(path_type=Path), default=None,
              help="Output folder (default results/replay-<robot>/).")
@click.option("--no-figures", is_flag=True, help="Skip replay.png.")
@click.option("--overwrite", is_flag=True, help="Replace an existing output folder.")
@click.option("--set", "sets", multiple=True, metavar="KEY=VALUE", help=SET_HELP)
def replay_cmd(robot, log_path, controller, friction, held_out, lamf, initial_gain, forgetting, prior, out,
               no_figures, overwrite, sets):
    """Stream a log of ROBOT through the composite law's online estimator, sample by sample as if it
    ran live (its filtered torque prediction error, least squares, every body kept physical by a
    log-Cholesky retraction), and identify the same log in batch: the prediction error and the
    estimates against time, and the held-out residual of the online estimate at the end of the fitted
    part beside the batch consistent fit's.

    Writes replay.json, residuals.csv and replay.png to --out.

    Exit status: 0 done, 2 bad input or a log that cannot identify the robot (nothing written),
    3 the results could not be written, 4 an unexpected error, 130 interrupted."""
    from ..controllers.terms.composite_adaptation import CompositeAdaptation
    from ..identification import LogError
    from ..identification.output import replay_table, write_replay
    from ..identification.replay import OnlineSettings, replay

    sc, log, friction, out = _setup("replay", robot, sets, log_path, friction, out, overwrite)
    model = sc.plant.model
    settings = dict(prior=prior)
    initial = None
    if controller is not None:
        names = [c.name for c in sc.controllers]
        if controller not in names:
            bad_input(f"--controller {controller}: {robot} has no such controller; it has {', '.join(names)}")
        c = sc.controllers[names.index(controller)]
        initial = c.model.params
        term = c.term(CompositeAdaptation)
        if term is not None:
            if term.geometry != "euclidean":
                bad_input(f"--controller {controller}: its composite term moves the estimate by the {term.geometry} "
                          f"law; replay runs the Euclidean least squares with its own log-Cholesky retraction: "
                          f"give a controller with geometry = 'euclidean' (or none)")
            if not term.weight > 0:
                bad_input(f"--controller {controller}: its composite term has weight 0 (no prediction error): "
                          f"there is no online estimator to replay")
            n, g = model.n_joints, np.asarray(term.gamma, dtype=float)
            inertial = np.diag(g) if g.ndim == 2 else np.broadcast_to(g, (model.n_params,))
            per_joint = 3 if friction == "viscous_coulomb" else 1  # (the replay's own friction columns)
            fr = float(np.mean(term.friction.gains(n))) if term.friction is not None else 1.0
            diag = np.concatenate([inertial, np.full(n * per_joint, fr)])
            least = term.gain == "least_squares"
            settings.update(filter=float(term.filter), weight=float(term.weight), initial_gain=tuple(diag),
                            forgetting=float(term.forgetting) if least else 0.0)
            if least:  # (the composite law's bound: its own, or the norm of its initial gain)
                settings["gain_bound"] = float(term.gain_bound) if term.gain_bound is not None else \
                    float(np.linalg.norm(np.diag(diag)))
    for key, value in (("filter", lamf), ("initial_gain", initial_gain), ("forgetting", forgetting)):
        if value is not None:
            settings[key] = value
    try:
        rep = replay(model, log, friction=friction, plant_friction=sc.plant.friction, held_out=held_out,
                     settings=OnlineSettings(**settings), initial=initial, robot=sc.name)
    except (LogError, ValueError) as exc:
        bad_input(str(exc))
    click.echo(replay_table(rep))
    try:
        write_replay(rep, out, overwrite=overwrite, figures=not no_figures)
    except OSError as exc:
        click.echo(f"error: cannot write {out}: {os_error(exc)}", err=True)
        sys.exit(EXIT_ENVIRONMENT)
    click.echo(f"wrote {out}")
