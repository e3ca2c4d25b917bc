"""The command group ``dualadapt`` and its commands: an interrupt, a failing disk or exhausted
memory end any of them with one line and their own exit status (:class:`_Commands`); each command
lives in the module of its kind (:mod:`~dualadapt.cli.run`, :mod:`~dualadapt.cli.studies`,
:mod:`~dualadapt.cli.tools`)."""

from __future__ import annotations

import sys

import click

from .._version import __version__
from .common import EXIT_ENVIRONMENT, EXIT_INTERNAL, EXIT_INTERRUPTED, os_error
from .logs import identify_cmd, replay_cmd
from .realtime import realtime_cmd
from .run import run_cmd, scenarios_cmd, show_cmd, validate_cmd
from .studies import montecarlo_cmd, study_group, sweep_cmd
from .tools import bench_cmd, excite_cmd, tune_cmd

__all__ = ["main"]

_EXIT_HELP = ("Exit status: 0 done, 1 a simulation diverged, 2 bad input (nothing run), 3 an environment or I/O "
              "failure during the work, 4 an unexpected error (a bug, of dualadapt or of a plugin: one line, the "
              "traceback saved to the file it names), 130 interrupted, 143 terminated.")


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
            click.echo(f"error: {os_error(exc)}", err=True)
            sys.exit(EXIT_ENVIRONMENT)
        except (click.exceptions.ClickException, click.exceptions.Abort, click.exceptions.Exit):
            raise
        except Exception as exc:  # (not the input's fault, and not a divergence: its own status)
            click.echo(f"error: unexpected {type(exc).__name__}: {exc} (not a fault of the input: a bug, of "
                       f"dualadapt or of a plugin; {_saved_traceback()})", err=True)
            sys.exit(EXIT_INTERNAL)


def _saved_traceback() -> str:
    """Write the traceback being handled to a file of its own; say where (or show it, where no
    file can be written)."""
    import tempfile
    import time
    import traceback

    text = traceback.format_exc()
    try:
        fd, path = tempfile.mkstemp(prefix=time.strftime("dualadapt-error-%Y%m%d-%H%M%S-"), suffix=".txt")
        with open(fd, "w", encoding="utf-8") as f:
            f.write(text)
        return f"the traceback is in {path}"
    except OSError:
        return "traceback:\n" + text


@click.group(cls=_Commands, context_settings={"help_option_names": ["-h", "--help"]}, epilog=_EXIT_HELP)
@click.version_option(__version__, prog_name="dualadapt")
@click.option("--import", "imports", multiple=True, metavar="MODULE",
              help="Import MODULE (a module name, or a path to a .py file) before the command, so that the terms, "
                   "friction models, references and robots it registers can be named in scenario files; "
                   "repeatable.  A file's own `plugins` list does the same from inside the file.")
@click.pass_context
def main(ctx, imports):
    """Dual adaptive control of robot manipulators: run the paper's study, compare controllers,
    benchmark the simulator."""
    _signals_end_the_command(ctx)
    if imports:
        from ..plugins import PluginError, canonical, load_plugin

        try:
            for ref in imports:
                load_plugin(canonical(ref))  # (as the documents will name it: imported once)
        except PluginError as exc:
            raise click.UsageError(f"--import: {exc}") from None
        ctx.obj = {"imports": imports}


def _terminated(signum, frame):
    raise SystemExit(128 + signum)


def _signals_end_the_command(ctx) -> None:
    """``kill <pid>`` (SIGTERM) ends a command as Ctrl-C does: the result folder being written is
    removed, a study's finished rows are kept (exit status 143).  And neither is lost where it
    lands in code that cannot raise it (Python reports such an exception and drops it: a handler
    of ``os.fork``, a callback from C such as the compiler's): it is delivered again, to stop the
    command at its next step.  Both restored when the command ends."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        return
    previous = signal.signal(signal.SIGTERM, _terminated)
    hook = sys.unraisablehook

    main_thread = threading.main_thread().ident

    def deliver_again(unraisable):
        # (sent from another thread, a moment later: raised in here, it would be dropped once
        # more; should it land in such code again, it comes back here)
        exc = unraisable.exc_value
        if isinstance(exc, KeyboardInterrupt):
            threading.Timer(0.01, signal.pthread_kill, (main_thread, signal.SIGINT)).start()
        elif isinstance(exc, SystemExit) and exc.code == 128 + signal.SIGTERM:
            threading.Timer(0.01, signal.pthread_kill, (main_thread, signal.SIGTERM)).start()
        else:
            hook(unraisable)

    sys.unraisablehook = deliver_again

    def restore():
        signal.signal(signal.SIGTERM, previous)
        sys.unraisablehook = hook

    ctx.call_on_close(restore)


for _command in (scenarios_cmd, show_cmd, validate_cmd, run_cmd, montecarlo_cmd, sweep_cmd, study_group, tune_cmd,
                 excite_cmd, bench_cmd, realtime_cmd, identify_cmd, replay_cmd):
    main.add_command(_command)
