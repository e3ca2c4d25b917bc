"""Writing a run's results to a folder, all or nothing.

Layout of the folder::

    scenario.txt          the scenario as run (plant, reference, gains, every default)
    metrics.json          {"scenario", "version", "elapsed_s", "timings_s": {name: {"prepare_s",
                          "simulate_s"}}, "controllers": {name: {"joints": [{metric: value, ...},
                          ...], "status", "diverged_at", "final_params", "true_params"}}}
                          (elapsed_s: the simulations on the clock; prepare_s: compiling or
                          loading a controller's closed loop; simulate_s: its run)
    metrics.csv           one row per controller and joint
    timeseries/<name>.parquet (or .csv)
                          every recorded signal of each controller, columns named; Parquet
                          where pyarrow is installed, CSV without it or when asked

The folder is first written under a hidden temporary name next to it and renamed when complete,
so an interrupted run never leaves a folder that looks finished; an existing folder is replaced
only when asked, and only after the new one is complete.
"""

from __future__ import annotations

import csv
import errno
import glob
import json
import math
import os
import re
import shutil
import sys
import tempfile
import uuid
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from .._version import __version__
from ..layout import SPARSE_EVERY
from ..metrics import METRIC_NAMES, Metrics, compute_metrics
from ..result import SimulationResult
from ..scenario import Scenario

__all__ = ["RunSummary", "write_run", "SERIES_FORMATS", "default_series_format", "folder_size", "folder_lock",
           "memory_limit", "prepare", "metrics_document", "staged_folder", "safe_folder_name", "default_folder"]


def safe_folder_name(name: str) -> str:
    """``name`` (a scenario's or a controller's, from a file a user may not have written) as one
    folder name: every character but letters, digits, ``.``, ``_`` and ``-`` becomes ``_``,
    leading dots go (no ``..``, no hidden folder), at most 64 characters, never empty."""
    safe = re.sub(r"[^A-Za-z0-9._-]", "_", str(name)).lstrip(".")[:64]
    return safe or "scenario"


def default_folder(*parts: str) -> Path:
    """``results/<parts joined by '-'>``, each part made safe: where a command writes when not
    given ``--out`` (always inside ``results/``)."""
    return Path("results") / "-".join(safe_folder_name(p) for p in parts)


class RunConflict(FileExistsError):
    """Another run published the same folder meanwhile; this run's results were kept beside it."""


class DestinationError(ValueError):
    """A destination that cannot take what a command will write (checked before the work)."""


def check_destination(path, *, need_bytes: int = 0) -> None:
    """Refuse, before any work, a destination this process cannot write: the nearest folder of
    ``path`` that exists must be a folder in which a file can be created, with at least
    ``need_bytes`` free (an estimate of what the command writes).  Raises
    :class:`DestinationError` naming the path, the reason and, for space, both sizes."""
    path = Path(path)
    anc = path
    while not anc.exists() and anc != anc.parent:
        anc = anc.parent
    if not anc.is_dir():
        raise DestinationError(f"--out {path}: {anc} is a file, not a folder")
    try:
        fd, name = tempfile.mkstemp(dir=anc, prefix=".dualadapt-write-check-")
        os.close(fd)
        os.unlink(name)
    except OSError as exc:
        raise DestinationError(f"--out {path}: cannot write in {anc} ({exc.strerror or exc})") from None
    free = shutil.disk_usage(anc).free
    if need_bytes and free < need_bytes:
        raise DestinationError(f"--out {path}: {size_text(free)} free on its disk, and this needs about "
                               f"{size_text(need_bytes)}; free some space or choose another folder")


def write_whole(path: Path, write) -> None:
    """``write(tmp)`` into a temporary file beside ``path``, which then takes ``path``'s place: a
    failed write (a full disk) leaves neither a half-written file nor its temporary."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.part")
    try:
        write(tmp)
        tmp.replace(path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def disk_full(exc: BaseException | None) -> bool:
    """Whether ``exc``, or an exception it was raised from (Optuna and SQLAlchemy wrap SQLite's),
    is a full disk: ENOSPC, or SQLite's own words for it."""
    while exc is not None:
        if (isinstance(exc, OSError) and exc.errno == errno.ENOSPC) or any(
                words in str(exc) for words in ("database or disk is full", "disk I/O error")):
            return True
        exc = exc.__cause__ or exc.__context__
    return False


def size_text(nbytes: float) -> str:
    """``1.2 MB``: a size for a message."""
    for unit in ("B", "kB", "MB", "GB", "TB"):
        if nbytes < 1000 or unit == "TB":
            return f"{nbytes:.0f} {unit}" if unit == "B" else f"{nbytes:.1f} {unit}"
        nbytes /= 1000.0
    raise AssertionError("unreachable")  # pragma: no cover


#: the formats of a run's time series
SERIES_FORMATS = ("parquet", "csv")

#: bytes a value takes in each format, about (measured on the paper's study: CSV at full
#: precision ~22, Parquet with zstd ~6)
_BYTES_A_VALUE = {"csv": 22, "parquet": 8}


def default_series_format() -> str:
    """``"parquet"`` where pyarrow is installed, else ``"csv"``."""
    import importlib.util

    return "parquet" if importlib.util.find_spec("pyarrow") is not None else "csv"


def run_size_estimate(scenario: Scenario, names, *, figures: bool = True, series: str = "csv") -> int:
    """Bytes a ``run`` of the controllers ``names`` writes, about: the time series (a row a step
    or control sample; ``_BYTES_A_VALUE`` a value in the ``series`` format) and, with figures,
    ~0.3 MB a figure."""
    rows, cols = _rows_and_columns(scenario, names, written=True)
    return rows * sum(cols) * _BYTES_A_VALUE[series] + (len(names) * 7 + 3) * 300_000 * bool(figures)


def folder_size(folder) -> int:
    """Bytes of the files under ``folder``."""
    return sum(p.stat().st_size for p in Path(folder).rglob("*") if p.is_file())


def _rows_and_columns(scenario: Scenario, names, written: bool = False):
    rows = int(round(scenario.t_final / scenario.record_step)) + 1
    n = scenario.plant.n_joints
    plant_states = sum(spec.size for spec in scenario.plant.state_specs)
    return rows, [1 + 9 * n + _recorded_states(scenario.controller(name), written) + plant_states for name in names]


def _recorded_states(c, written: bool = False) -> float:
    """Values a row of a run records of the controller's states, on average: the sparse ones at
    one row in :data:`~dualadapt.layout.SPARSE_EVERY` (none in the files: only ``result.sparse_states``
    holds them), and what its terms report beside them."""
    sparse = sum(s.size for s in c.state_specs if s.sparse)
    reported = sum(c.model.n_params for lt in c.lowered if lt.reports is not None)
    return c.n_states - sparse + (0.0 if written else sparse / SPARSE_EVERY) + reported


#: bytes a ``run`` holds per recorded value (8, about 3.2 times over) and for the process itself
_HELD_A_VALUE, _PROCESS_BYTES = 3.2 * 8, 150_000_000


def run_memory_estimate(scenario: Scenario, names) -> int:
    """Bytes a ``run`` of the controllers ``names`` holds in memory at its peak, about: each
    result's record (8 bytes a value, a row a step or control sample) about three times over (the
    worker's, the copy it sends back, the files' buffers), and ~150 MB for the process itself
    (measured on the paper's study: 370 MB at T = 100 s, 616 MB at 200 s)."""
    rows, cols = _rows_and_columns(scenario, names)
    return int(_HELD_A_VALUE * rows * sum(cols)) + _PROCESS_BYTES


def memory_limit(max_memory_gb: float | None) -> float:
    """The memory a command may use, bytes: ``max_memory_gb`` where given, else half this
    machine's, at most 8 GB."""
    return max_memory_gb * 1e9 if max_memory_gb is not None else min(8e9, 0.5 * (physical_memory() or 8e9))


def record_every_to_fit(scenario: Scenario, names, limit: float) -> int | None:
    """The smallest ``record_every`` (a divisor of the run's steps or samples, a multiple of the
    scenario's own) whose run of ``names`` :func:`run_memory_estimate` puts under ``limit`` bytes;
    None if no recording fits (the process alone is over it)."""
    _, cols = _rows_and_columns(scenario, names)
    room = (limit - _PROCESS_BYTES) / (_HELD_A_VALUE * sum(cols))
    base = scenario.record_step / scenario.record_every
    count = int(round(scenario.t_final / base))
    if room < 2:
        return None
    least = max(scenario.record_every, math.ceil(count / (room - 1)))
    for k in range(least, count + 1):
        if count % k == 0 and k % scenario.record_every == 0:
            return k
    return None


def physical_memory() -> int | None:
    """This machine's memory in bytes (None where it cannot be read)."""
    try:
        return int(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):  # pragma: no cover - not POSIX
        return None


@contextmanager
def folder_lock(parent: Path):
    """An exclusive lock on the folder ``parent`` (POSIX ``flock`` on the folder itself) while a
    result folder in it is repaired or published, or a study's folder is set up, so that two
    commands writing the same folder never act on each other's half-done renames.  Where
    ``flock`` does not exist (Windows) there is no lock."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - Windows
        yield
        return
    fd = os.open(parent, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # releases the lock


def _recover_interrupted(out: Path) -> None:
    """Finish what a killed :func:`staged_folder` left beside ``out`` (under the folder lock).

    Replacing a folder renames ``out`` to a hidden ``.old``, the new folder to ``out``, and the
    ``.old`` to a ``.trash``, which is then deleted; a ``.old`` is thus always a complete
    folder.  Killed before the new folder took its place, ``out`` is missing and the previous
    results sit in the ``.old``: they are put back (the replacement is rolled back).  Killed
    after, the ``.old`` is a replaced folder: it goes, as do ``.trash`` leftovers.  A
    ``.partial`` folder goes when the process that was writing it (its name says which) no longer
    runs on this machine; one of a live process, or of an unknown one, stays.  That holds for every
    ``.partial`` beside ``out``, not only ``out``'s own: a killed run with the default ``--out``
    (a new timestamped name each time) leaves one no later run would otherwise meet."""
    name = glob.escape(out.name)
    for trash in out.parent.glob(f".{name}.trash-*"):
        shutil.rmtree(trash, ignore_errors=True)
    for partial in out.parent.glob(".*.partial-*"):
        if _writer_is_gone(partial.name.rsplit(".partial-", 1)[1]):
            shutil.rmtree(partial, ignore_errors=True)
    olds = []
    for old in out.parent.glob(f".{name}.old-*"):
        try:
            olds.append((old.stat().st_mtime, str(old)))
        except FileNotFoundError:
            pass
    olds.sort()
    if olds and not out.exists():
        os.replace(olds.pop()[1], out)  # the newest: the last results that were published
    for _, old in olds:
        shutil.rmtree(old, ignore_errors=True)


def _writer_is_gone(tag: str) -> bool:
    """Whether the process named in a ``.partial`` folder's ``<host>-<pid>-<id>`` tag is known
    to have ended (False when in doubt: another machine, an unreadable tag, a live pid)."""
    if sys.platform == "win32":  # (os.kill there terminates the process: never ask)
        return False
    parts = tag.split("-")
    if len(parts) < 3 or not parts[-2].isdigit() or "-".join(parts[:-2]) != _HOST:
        return False
    try:
        os.kill(int(parts[-2]), 0)
    except ProcessLookupError:
        return True
    except (OverflowError, OSError):  # (PermissionError: alive, another user's)
        pass
    return False


#: this machine's name as it appears in a .partial folder's tag (no "-" or path characters)
_HOST = "".join(ch if ch.isalnum() else "_" for ch in os.uname().nodename) if hasattr(os, "uname") else "host"


@contextmanager
def staged_folder(out: Path, *, overwrite: bool = False):
    """Yield a hidden temporary folder beside ``out``; on success publish it as ``out`` (an
    existing ``out`` is replaced only if ``overwrite``, and only now), on failure remove it.

    A replacement killed half-way by an earlier run is repaired first (see
    :func:`_recover_interrupted`): previous results are never left under a hidden name.  If
    another run publishes ``out`` meanwhile (and ``overwrite`` is not given), this run's results
    are kept beside it under a visible ``<name>.conflict-<id>`` name, and FileExistsError says
    so."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise FileExistsError(f"{out} exists and is not a folder; it is not replaced")
    out.parent.mkdir(parents=True, exist_ok=True)
    with folder_lock(out.parent):
        _recover_interrupted(out)
        if out.exists() and not overwrite:
            raise FileExistsError(f"{out} exists; pass overwrite=True to replace it")
    tag = uuid.uuid4().hex[:8]
    # (the writer's host and pid in the name: a later run removes it once that process is gone)
    tmp = out.parent / f".{out.name}.partial-{_HOST}-{os.getpid()}-{tag}"
    tmp.mkdir()
    trash = None
    try:
        yield tmp
        with folder_lock(out.parent):
            if out.exists() and not overwrite:
                kept = out.parent / f"{out.name}.conflict-{tag}"
                os.replace(tmp, kept)
                raise RunConflict(f"{out} was written by another run meanwhile; this run's results are in {kept}")
            if out.exists():
                old = out.parent / f".{out.name}.old-{tag}"
                os.replace(out, old)
                os.replace(tmp, out)
                trash = out.parent / f".{out.name}.trash-{tag}"
                os.replace(old, trash)
            else:
                os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    if trash is not None:
        shutil.rmtree(trash, ignore_errors=True)


@dataclass(frozen=True)
class RunSummary:
    path: Path
    metrics: dict[str, Metrics]
    table: str
    #: why the figures and report were not written ("" when they were, or were not asked for)
    skipped: str = ""
    report: Path | None = None


def metrics_document(scenario: Scenario, metrics: dict[str, Metrics], elapsed: float | None = None,
                     timings: dict | None = None) -> dict:
    """The ``metrics.json`` document (layout in the module docstring)."""
    return {
        "scenario": scenario.name,
        "version": __version__,
        "elapsed_s": elapsed,
        "timings_s": timings or {},
        "controllers": {
            name: {
                "joints": m.to_dict()["joints"],
                "status": m.status,
                "diverged_at": m.diverged_at,
                "final_params": m.final_params,
                "true_params": m.true_params,
            }
            for name, m in metrics.items()
        },
    }


def _table(metrics: dict[str, Metrics]) -> str:
    short = {
        "rms_error": "RMS e", "rms_error_second_half": "RMS e 2nd half", "max_error_after_5s": "max|e| t>5",
        "settling_time": "settle [s]", "rms_velocity_error": "RMS de", "rms_torque": "RMS tau",
        "peak_torque": "peak tau", "torque_variation_per_s": "TV(tau)/s",
    }
    head = f"{'controller':<11} {'joint':>5} " + " ".join(f"{short[k]:>14}" for k in METRIC_NAMES) + "  status"
    lines = [head, "-" * len(head)]
    for name, m in metrics.items():
        for i, j in enumerate(m.joints):
            vals = [getattr(j, k) for k in METRIC_NAMES]
            cells = " ".join(f"{'-' if v is None else f'{v:.4g}':>14}" for v in vals)
            status = m.status + (f" at t = {m.diverged_at:.4g} s" if m.diverged_at is not None else "")
            lines.append(f"{name:<11} {i + 1:>5} {cells}  {status}")
    return "\n".join(lines)


def write_run(out, scenario: Scenario, results: dict[str, SimulationResult], *, document: dict | None = None,
              figures: bool = True, elapsed: float | None = None, overwrite: bool = False,
              workers: int = 1, timings: dict | None = None, series: str | None = None) -> RunSummary:
    """Write ``results`` of ``scenario`` into the folder ``out`` (layout in the module docstring).

    ``document``: the resolved scenario document, written as ``scenario.toml`` (re-runs to the
    same numbers).  ``figures``: also the figures and ``report.html`` (needs matplotlib; without
    it they are skipped and :attr:`RunSummary.skipped` says why).  ``series``: the time series'
    format, ``"parquet"`` or ``"csv"`` (default :func:`default_series_format`).  ``workers > 1`` writes the
    time series and draws the figures in that many forked processes on Linux (formatting a float
    at full precision costs ~1 us, and matplotlib lays out text in Python:
    ``docs/performance.md``).
    """
    from .._forked import run_jobs

    out = Path(out)
    series = series or default_series_format()
    if series not in SERIES_FORMATS:
        raise ValueError(f"series={series!r}: allowed {', '.join(SERIES_FORMATS)}")
    metrics = {name: compute_metrics(r) for name, r in results.items()}
    draw, skipped = _figure_writer(figures)
    with staged_folder(out, overwrite=overwrite) as tmp:
        (tmp / "scenario.txt").write_text(scenario.describe() + "\n")
        if document is not None:
            from ..config import dumps

            (tmp / "scenario.toml").write_text(dumps(document))
        doc = metrics_document(scenario, metrics, elapsed, timings)
        (tmp / "metrics.json").write_text(json.dumps(doc, indent=2) + "\n")
        with open(tmp / "metrics.csv", "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["controller", "joint", *METRIC_NAMES, "status", "diverged_at"])
            for name, m in metrics.items():
                for i, j in enumerate(m.joints):
                    w.writerow([name, i + 1,
                                *("" if getattr(j, k) is None else repr(getattr(j, k)) for k in METRIC_NAMES),
                                m.status, "" if m.diverged_at is None else repr(m.diverged_at)])
        (tmp / "timeseries").mkdir()
        run_jobs([(f"time series {name}", getattr(r, f"to_{series}"), (tmp / "timeseries" / f"{name}.{series}",))
                  for name, r in results.items()], workers)
        if draw is not None:
            draw(tmp, scenario, results, metrics, elapsed, workers, timings)
    return RunSummary(out, metrics, _table(metrics), skipped, out / "report.html" if draw is not None else None)


def prepare(figures: bool = True) -> None:
    """What :func:`write_run` will need that no result does, done ahead (while the simulations run
    elsewhere): the metrics' kernel compiled or loaded, and matplotlib imported for the figures
    (where it is installed)."""
    from ..metrics import compile_ahead

    compile_ahead()
    _figure_writer(figures)


def _figure_writer(wanted: bool):
    """``(draw, why skipped)``: the function that writes the figures and the report, or None."""
    if not wanted:
        return None, ""
    try:
        from .figures import write_figures
    except ImportError:
        return None, "figures and report.html skipped: they need matplotlib (pip install 'dualadapt[plot]')"
    from .page import write_report

    def draw(tmp, scenario, results, metrics, elapsed, workers, timings=None):
        figs = write_figures(tmp / "figures", scenario, results, workers=workers)
        notes, captions = [], {}
        if scenario.plant.engine is not None:  # MuJoCo's picture of the arm, where it can render
            from .filmstrip import RenderingUnavailable, write_filmstrip

            first = next(iter(results.values()))
            try:
                figs = {"filmstrip": write_filmstrip(tmp / "figures" / "filmstrip.png", scenario, first), **figs}
                captions["filmstrip"] = (f"filmstrip: the arm under {first.controller_name} from t = 0 to "
                                         f"{first.t[-1]:g} s, as MuJoCo renders its plant")
            except RenderingUnavailable as exc:
                notes.append(f"No filmstrip of the arm: {exc}.")
        write_report(tmp / "report.html", scenario, metrics, figs, elapsed=elapsed, notes=notes, captions=captions,
                     timings=timings, results=results)

    return draw, ""
