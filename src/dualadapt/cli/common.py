"""What the commands share: their exit statuses, a refusal of bad input (exit 2), the loading of a
scenario, the check of a destination, the ``--set`` help and the worker count of a run."""

from __future__ import annotations

import math

import click

from .._forked import available_cpus

EXIT_OK, EXIT_DIVERGED, EXIT_BAD_INPUT, EXIT_ENVIRONMENT, EXIT_INTERNAL, EXIT_INTERRUPTED = 0, 1, 2, 3, 4, 130


class FiniteRange(click.FloatRange):
    """``click.FloatRange`` that also refuses ``nan`` and ``inf`` (which pass its comparisons:
    ``--max-memory nan`` would turn the memory guard off)."""

    name = "finite float range"

    def convert(self, value, param, ctx):
        v = super().convert(value, param, ctx)
        if not math.isfinite(v):
            self.fail(f"{value!r} is not a finite number", param, ctx)
        return v


def bad_input(message: str):
    """Refuse the command line (exit 2, nothing run), saying why."""
    raise click.UsageError(message)


def os_error(exc: OSError) -> str:
    """An environment failure in one line: the file, then what the system said."""
    where = f"{exc.filename}: " if getattr(exc, "filename", None) else ""
    return f"{where}{exc.strerror or exc}"


def check_out(out, *, need_bytes: int = 0) -> None:
    """A destination that cannot be written: exit 2 before any work."""
    from ..report.output import DestinationError, check_destination

    try:
        check_destination(out, need_bytes=need_bytes)
    except DestinationError as exc:
        bad_input(str(exc))


def load(source, sets):
    """``(scenario, document)`` of a built-in name or a file with ``--set`` applied; exit 2 on a fault."""
    from ..config import ScenarioError, load_scenario

    try:
        sc, doc = load_scenario(source, sets, (click.get_current_context().find_root().obj or {}).get("imports", ()))
    except ScenarioError as exc:
        bad_input(str(exc))
    models = (sc.plant.model, *(c.model for c in sc.controllers))
    notes = dict.fromkeys(getattr(m, "dynamics_note", None) for m in models)  # (once each, in order)
    for note in filter(None, notes):
        click.echo(f"note: {note}", err=True)
    return sc, doc


SET_HELP = ("Change one value of the scenario, KEY=VALUE with a dotted key and a TOML value, e.g. "
            "t_final=5, controllers.dual.gains.kd=80, robot.physical.me=3.5 (repeatable).")


#: worker processes for a run's simulations and files (time series, figures): every CPU this process may use, at
#: most 8 (each worker holds ~90 MB)
WORKERS = min(available_cpus(), 8)


def fewer_rows(sc, names, limit: float) -> str:
    """The advice of a refusal for memory: the smallest ``record_every`` that fits, if one does."""
    from ..report.output import record_every_to_fit

    k = record_every_to_fit(sc, names, limit)
    return "" if k is None else f"record fewer rows (--set record_every={k}: the metrics still use every step), "
