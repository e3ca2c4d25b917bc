"""Monte-Carlo studies and parameter sweeps of a scenario, on a process pool or a Dask cluster.

A **perturbation** ``KEY=DIST:SPREAD[:rel|abs]`` changes one value of the scenario document for
every sample (``KEY`` dotted as in ``--set``; a list value is perturbed element by element):

* ``normal:0.1:rel`` multiplies by ``1 + N(0, 0.1^2)``; ``normal:0.05:abs`` adds ``N(0, 0.05^2)``;
* ``uniform:0.2:rel`` multiplies by ``1 + U(-0.2, 0.2)``; ``uniform:0.1:abs`` adds ``U(-0.1, 0.1)``.

(``rel`` is the default.)  Sample ``i`` draws from ``numpy.random.default_rng([seed, i])``, so a
sample's values depend on the seed and its index only: the table is the same whatever the number
of workers or the order in which runs finish.  The perturbations apply to the true arm (plant,
friction, start); each controller keeps the model it had in the unperturbed scenario
(``model_scale`` is turned into explicit ``model_params`` first).

A **sweep** ``KEY=V1,V2,...`` (one or more keys) runs the grid of their values.

In a sweep, a controller that no swept key changes (a gain of another controller, say) is
simulated once, at the first grid point that gives it its settings, and its row is repeated for
the other points.

Rows (one per sample and controller) are kept in ``study.sqlite`` as runs finish
(:class:`~dualadapt.studies.table.StudyTable`: one transaction per sample under a unique key);
running the same command again, or a second command on the same folder at the same time, runs
only the samples nobody has run or is running.  At the end ``table.csv`` (and ``table.parquet``
where pyarrow is installed) holds the rows sorted by sample and controller, ``summary.csv`` the
median, 5th and 95th percentiles of every metric per controller and joint with the count of
diverged runs, and ``study.json`` the study's definition.
"""

from __future__ import annotations

import copy
import csv
import errno
import functools
import hashlib
import itertools
import json
import os
import sqlite3
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable

import numpy as np

from ..config import ScenarioError, apply_set, build, validate
from ..metrics import METRIC_NAMES, compute_metrics
from ..report.output import disk_full, folder_lock, write_whole
from .perturbations import (
    Perturbation,
    StudyError,
    get_key,
    has_key,
    parse_perturbation,
    parse_sweep,
    set_key,
    set_key_in_place,
)
from .pools import DaskPool, LocalPool, PoolError, keep_freed_memory
from .table import StudyTable

__all__ = ["Perturbation", "parse_perturbation", "parse_sweep", "StudySpec", "make_spec", "run_study", "run_sample",
           "summarize", "format_summary", "study_size_estimate", "StudyError", "LocalPool", "DaskPool", "PoolError",
           "keep_freed_memory"]



def _pin_controller_models(doc: dict) -> dict:
    """Controllers keep the unperturbed scenario's model: model_scale -> explicit model_params."""
    doc = copy.deepcopy(doc)
    arm = build(validate(doc)).plant.model
    params = dict(zip(arm.param_names, map(float, arm.params)))
    for c in doc["controllers"]:
        if "model_perturbation" in c or not hasattr(arm, "e1"):
            continue  # URDF robots: the controller model is stated by model_scale / model_perturbation
        scale = c.pop("model_scale", None)
        if "model_params" not in c:
            c["model_params"] = {k: float(1.0 if scale is None else scale) * v for k, v in params.items()}
        # the known constants too: a perturbed m1, l1, lc1, I1 or g must not reach the controller
        if hasattr(arm, "e1"):
            c.setdefault("model_constants", {"e1": float(arm.e1), "e2": float(arm.e2)})
    return doc


@dataclass(frozen=True)
class StudySpec:
    """What one study runs: a resolved scenario document and either perturbations or a grid."""

    document: dict
    seed: int = 0
    n: int = 0
    perturbations: tuple[Perturbation, ...] = ()
    grid: tuple[tuple[str, tuple], ...] = ()

    @functools.cached_property
    def _document_json(self) -> str:
        return json.dumps(self.document)

    @property
    def n_samples(self) -> int:
        if self.grid:
            return int(np.prod([len(v) for _, v in self.grid]))
        return self.n

    @property
    def columns(self) -> list[str]:
        return [p.key for p in self.perturbations] + [k for k, _ in self.grid]

    def fingerprint(self) -> str:
        return hashlib.sha1(json.dumps(self.definition(), sort_keys=True).encode()).hexdigest()[:16]

    def definition(self) -> dict:
        return {
            "document": self.document, "seed": self.seed, "n": self.n_samples,
            "perturbations": [p.text() for p in self.perturbations],
            "grid": [[k, list(v)] for k, v in self.grid],
        }

    @functools.cached_property
    def _combos(self) -> list[tuple]:
        return list(itertools.product(*[v for _, v in self.grid]))

    @functools.cached_property
    def _sources(self) -> list[dict[str, int]] | None:
        """For each grid point, each controller's point whose simulation it is: the first point that
        gives it the same document (the scenario but the other controllers).  None in a Monte-Carlo
        study, where every controller runs in every sample."""
        if not self.grid:
            return None
        first: dict[str, int] = {}
        out = []
        for i in range(self.n_samples):
            doc, _ = self.sample_document(i)
            rest = {k: v for k, v in doc.items() if k != "controllers"}
            here = {}
            for c in doc["controllers"]:
                key = json.dumps([c, rest], sort_keys=True)
                here[c["name"]] = first.setdefault(key, i)
            out.append(here)
        return out

    def source(self, index: int, name: str) -> int:
        """The sample whose run of controller ``name`` stands for sample ``index``."""
        return index if self._sources is None else self._sources[index][name]

    def runs_at(self, index: int) -> list[str]:
        """The controllers simulated for sample ``index`` (in a sweep, those no earlier grid point
        has run with the same settings)."""
        names = [c["name"] for c in self.document["controllers"]]
        return names if self._sources is None else [c for c in names if self._sources[index][c] == index]

    def sample_document(self, index: int) -> tuple[dict, dict]:
        """The document of sample ``index`` and the values it was given, by key."""
        doc = json.loads(self._document_json)  # a deep copy (5x faster than copy.deepcopy)
        values = {}
        if self.grid:
            combo = self._combos[index]
            for (key, _), v in zip(self.grid, combo):
                doc = apply_set(doc, f"{key}=0") if not has_key(doc, key) else doc
                doc = set_key(doc, key, v)
                values[key] = v
            return doc, values
        rng = np.random.default_rng([self.seed, index])
        for p in self.perturbations:
            base = np.asarray(get_key(doc, p.key), dtype=float)
            draw = rng.standard_normal(base.shape) * p.spread if p.dist == "normal" else \
                rng.uniform(-p.spread, p.spread, base.shape)
            new = base * (1.0 + draw) if p.mode == "rel" else base + draw
            value = new.tolist()
            # doc is this sample's own copy; the value goes in as a copy of its own, so that a later
            # key inside it (initial.q.0 after initial.q) does not change what `values` records
            doc = set_key_in_place(doc, p.key, copy.deepcopy(value))
            values[p.key] = value
        if "sensor" in doc:  # each sample its own noise, also a function of (seed, index) only
            doc["sensor"]["seed"] = int(np.random.default_rng([self.seed, index, 1]).integers(0, 2**31 - 1))
        return doc, values


#: the most samples (or grid points) a study takes
MAX_SAMPLES = 1_000_000


def study_size_estimate(spec: StudySpec, n_joints: int, *, figures: bool = True) -> int:
    """Bytes a study writes into its folder, about: a row per sample and controller in its table
    (SQLite, CSV and Parquet together, ~0.4 kB and ~1.8 kB a joint: measured on the paper's
    study, 9.2 MB for 1000 samples of two controllers) and, with figures, ~0.12 MB a figure and
    the report."""
    rows = spec.n_samples * len(spec.document["controllers"])
    return rows * (400 + 1800 * n_joints) + (14 * 120_000 + 100_000) * bool(figures)


def make_spec(document: dict, *, seed: int = 0, n: int = 0, perturb: Iterable[str] = (),
              vary: Iterable[str] = ()) -> StudySpec:
    """Check the perturbations / sweep against the document; raises :class:`StudyError`."""
    perts = tuple(parse_perturbation(t) for t in perturb)
    grid = tuple((k, tuple(v)) for k, v in (parse_sweep(t) for t in vary))
    # a Monte-Carlo study varies the true arm under fixed controllers; a sweep is a grid of `--set`s
    try:
        doc = _pin_controller_models(document) if perts else copy.deepcopy(document)
    except ScenarioError as exc:
        raise StudyError(str(exc)) from None
    if perts and grid:
        raise StudyError("give perturbations (montecarlo) or --vary (sweep), not both")
    keys = [p.key for p in perts] + [k for k, _ in grid]
    dup = sorted({k for k in keys if keys.count(k) > 1})
    if dup:
        raise StudyError(f"keys given twice: {dup}")
    urdf = (document.get("robot") or {}).get("model", "two_link") != "two_link"
    for p in perts:
        if urdf and p.key.startswith("robot"):
            raise StudyError(f"perturbation {p.text()}: a URDF robot's own parameters cannot be perturbed here "
                             f"(its controllers would follow them); perturb friction, initial or events")
        if p.key.startswith("controllers") or p.key in ("t_final", "dt", "name"):
            raise StudyError(f"perturbation {p.text()}: perturb the true arm (robot, friction, initial, events), "
                             f"not {p.key!r}; use a sweep (--vary) for gains and settings")
        try:
            value = get_key(doc, p.key)
        except KeyError:
            raise StudyError(f"perturbation {p.text()}: the scenario has no value at {p.key!r} "
                             f"(see `dualadapt show`)") from None
        arr = np.asarray(value, dtype=object)
        if isinstance(value, (bool, str, dict)) or not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                                           for v in arr.reshape(-1)):
            raise StudyError(f"perturbation {p.text()}: {p.key} is {value!r}, not a number or a list of numbers")
        if p.mode == "rel" and np.any(np.asarray(value, dtype=float) == 0.0):
            raise StudyError(f"perturbation {p.text()}: {p.key} is {value!r}; a relative spread of zero is zero, "
                             f"use {p.key}={p.dist}:SPREAD:abs")
    spec = StudySpec(doc, seed=int(seed), n=int(n), perturbations=perts, grid=grid)
    if not grid and n < 1:
        raise StudyError(f"--n must be >= 1, got {n}")
    if spec.n_samples > MAX_SAMPLES:
        what = f"--n {n}" if not grid else f"the grid's {spec.n_samples} points"
        raise StudyError(f"{what}: a study keeps each sample's rows in memory and in its table; at most "
                         f"{MAX_SAMPLES:,} samples (split a larger one into studies with other seeds)")
    # every sample must be a valid scenario: check the first (and, for a grid, every point)
    for i in range(spec.n_samples if grid else 1):
        try:
            d, _ = spec.sample_document(i)
            build(validate(d, "sample"))
        except ScenarioError as exc:
            raise StudyError(f"sample {i} is not a valid scenario: {exc}") from None
        except KeyError as exc:
            raise StudyError(f"sample {i}: no value at {exc} in the scenario (see `dualadapt show`)") from None
    return spec


def run_sample(spec_json: str, index: int) -> list[dict]:
    """Simulate every controller of sample ``index``; one row per controller (runs in a worker)."""
    spec = _spec_from_json(spec_json)
    doc, values = spec.sample_document(index)
    row_base = {"sample": index}
    for k in spec.columns:
        row_base[k] = json.dumps(values[k])
    try:
        sc = build(validate(doc, f"sample {index}"))
    except ScenarioError as exc:  # a perturbation made the arm impossible (inertia not PD, say)
        return [dict(row_base, controller=c, status=f"invalid sample: {exc}".replace("\n", " "),
                     diverged_at="") for c in spec.runs_at(index)]
    rows = []
    run = set(spec.runs_at(index))
    for c in sc.controllers:
        if c.name not in run:
            continue
        m = compute_metrics(sc.simulate(c.name, record_every=sc.n_steps))  # (metrics only: see _warm_up)
        row = dict(row_base, controller=c.name, status=m.status,
                   diverged_at="" if m.diverged_at is None else repr(m.diverged_at))
        for j, jm in enumerate(m.joints):
            for k in METRIC_NAMES:
                v = getattr(jm, k)
                row[f"{k}_{j + 1}"] = "" if v is None else repr(v)
        rows.append(row)
    return rows


_SPEC_CACHE: dict[str, StudySpec] = {}


def _spec_from_json(text: str) -> StudySpec:
    spec = _SPEC_CACHE.get(text)
    if spec is None:
        d = json.loads(text)
        spec = StudySpec(d["document"], d["seed"], d["n"], tuple(parse_perturbation(p) for p in d["perturbations"]),
                         tuple((k, tuple(v)) for k, v in d["grid"]))
        _SPEC_CACHE.clear()
        _SPEC_CACHE[text] = spec
    return spec


def _spec_json(spec: StudySpec) -> str:
    d = spec.definition()
    d["n"] = spec.n
    return json.dumps(d, sort_keys=True)


def _fieldnames(spec: StudySpec, n_joints: int) -> list[str]:
    cols = ["sample", "controller", *spec.columns, "status", "diverged_at"]
    cols += [f"{k}_{j + 1}" for j in range(n_joints) for k in METRIC_NAMES]
    return cols


def run_study(spec: StudySpec, out, *, pool=None, workers: int | None = None,
              progress: Callable[[int, int], None] | None = None, max_new: int | None = None) -> list[dict]:
    """Run (or resume) ``spec`` into folder ``out``; returns the sorted table rows.

    ``pool``: an executor with ``submit``/``as_completed``/``close`` (default :class:`LocalPool`
    of ``workers``, all cores).  ``max_new`` stops after that many new samples (for tests of
    interruption); ``progress(done, total)`` is called as samples finish (here or in another
    command working on the same folder).  Samples another live command is running are waited
    for, so that every command on a folder ends with the whole table.
    """
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with folder_lock(out.parent):  # (two commands starting on one folder: one makes it, the other finds it)
        _set_up_folder(out, spec)
    n_joints = build(validate(spec.document)).plant.n_joints
    fields = _fieldnames(spec, n_joints)
    numeric = fields[fields.index("diverged_at"):]  # (diverged_at and the metrics)
    try:
        table = StudyTable(out, fields, numeric=numeric)
    except ValueError as exc:
        raise StudyError(f"{exc}; use another --out") from None
    except sqlite3.Error as exc:
        _raise_if_disk_full(exc, out)
        raise StudyError(f"{out / 'study.sqlite'} cannot be opened as a study's table ({exc}); use another --out") \
            from None
    try:
        return _run_on_table(spec, out, table, fields, numeric, n_joints, pool, workers, progress, max_new)
    except sqlite3.OperationalError as exc:
        _raise_if_disk_full(exc, out)
        raise


def _raise_if_disk_full(exc: sqlite3.Error, out: Path) -> None:
    """A full disk (SQLite's own words for it) as the OSError it is: the command's environment
    failure, the samples already in the table kept."""
    if disk_full(exc):
        raise OSError(errno.ENOSPC, f"the disk is full ({exc}); the samples finished are kept in study.sqlite: "
                                    f"free some space and run the same command again to go on",
                      str(out)) from None


def _run_on_table(spec: StudySpec, out: Path, table: StudyTable, fields, numeric, n_joints: int, pool, workers,
                  progress, max_new) -> list[dict]:
    total = spec.n_samples
    own_pool = pool is None
    with table:
        done = table.rows()
        needed = [i for i in range(total) if spec.runs_at(i)]
        pending = [i for i in needed if i not in done]
        count = total - len(pending)
        if progress:
            progress(count, total)
        new = 0
        batch = max(256, 16 * (workers or os.cpu_count() or 1))
        sj = _spec_json(spec)
        try:
            while pending and (max_new is None or new < max_new):
                limit = batch if max_new is None else min(batch, max_new - new)
                taken, settled = table.claim(pending, limit)
                if settled or taken:
                    gone = settled | set(taken)
                    pending = [i for i in pending if i not in gone]
                if settled:  # run by another command meanwhile
                    count += len(settled)
                    if progress:
                        progress(count, total)
                if not taken:
                    if pending:  # the rest is being run by another command: wait for its rows
                        time.sleep(0.5)
                    continue
                if pool is None:
                    _warm_up(spec)  # compile (or load) the loops here, so forked workers inherit them
                    pool = LocalPool(workers or os.cpu_count() or 1)
                try:
                    for fut in pool.as_completed([pool.submit(run_sample, sj, i) for i in taken]):
                        rows = fut.result()
                        table.add(rows)  # one transaction per sample: all of its rows or none
                        taken.remove(int(rows[0]["sample"]))
                        new += 1
                        count += 1
                        if progress:
                            progress(count, total)
                finally:
                    if taken:
                        table.release(taken)
        finally:
            if own_pool and pool is not None:
                pool.close()
        done = table.rows()
    rows = _table_rows(spec, done, fields)
    if len(rows) == total * len(spec.document["controllers"]):
        _write_csv(out / "table.csv", fields, rows)
        _write_parquet(out / "table.parquet", fields, rows, numeric=numeric)
        summary = summarize(rows, n_joints)
        _write_csv(out / "summary.csv", list(summary[0]) if summary else ["controller"], summary)
    return rows


def _set_up_folder(out: Path, spec: StudySpec) -> None:
    """Make ``out`` a study's folder holding ``spec``'s definition, or check that it is one."""
    definition = out / "study.json"
    if out.exists() and (not out.is_dir() or (any(out.iterdir()) and not definition.exists())):
        raise StudyError(f"{out} exists and holds no study (a run's folder, or other files); a study writes only "
                         f"into a folder it made: use another --out")
    out.mkdir(exist_ok=True)
    if definition.exists():
        old = json.loads(definition.read_text())
        if old.get("fingerprint") != spec.fingerprint():
            raise StudyError(f"{out} holds another study (different scenario, perturbations, seed or n); "
                             f"use another --out")
    else:
        text = json.dumps({"fingerprint": spec.fingerprint(), **spec.definition()}, indent=2)
        write_whole(definition, lambda tmp: tmp.write_text(text))


def _warm_up(spec: StudySpec) -> None:
    """Compile (or load) every controller's closed loop in this process, so that forked workers
    inherit them.  With an empty cache the loops are first compiled side by side in forked
    processes (each writes its own to the disk cache), then loaded here.

    A sample keeps its runs' metrics and nothing else, so it runs the loop that accumulates the
    metrics over every step and records one row in ``record_every`` (here every step but the
    first and last: :func:`run_sample`), the loop a two-step run with ``record_every=2`` compiles.
    """
    from .._forked import available_cpus

    sc = build(validate(spec.document))
    short = dict(t_final=2 * (sc.dt if sc.control_period is None else sc.control_period), record_every=2)
    names = [c.name for c in sc.controllers]
    if len(names) > 1:
        sc.run(names, workers=available_cpus(), share_loops=False, **short)
    for name in names:
        sc.simulate(name, **short)


def _table_rows(spec: StudySpec, done: dict[int, dict[str, dict]], fields) -> list[dict]:
    """The table: for each sample with its runs, a row per controller in the scenario's order; in
    a sweep, a controller run once stands for the grid points that share its settings (with their
    own values in the varied columns)."""
    names = [c["name"] for c in spec.document["controllers"]]
    rows = []
    for i in range(spec.n_samples):
        found = [done.get(spec.source(i, c), {}).get(c) for c in names]
        if any(r is None for r in found):
            continue
        own = done.get(i, {})
        values = None
        for c, r in zip(names, found):
            row = {k: str(r.get(k, "")) for k in fields}
            if c not in own:  # a sweep point that shares another point's run
                values = values or {k: json.dumps(v) for k, v in spec.sample_document(i)[1].items()}
                row.update(values, sample=str(i))
            rows.append(row)
    return rows


def _write_csv(path: Path, fields, rows):
    def write(tmp):
        with open(tmp, "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=fields, lineterminator="\n")
            w.writeheader()
            w.writerows(rows)

    write_whole(path, write)


def _write_parquet(path: Path, fields, rows, *, numeric) -> bool:
    """The table as Parquet, where pyarrow is installed (metrics as float64, null where none)."""
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return False
    numeric = set(numeric)
    cols = {}
    for f in fields:
        vals = [r[f] for r in rows]
        if f == "sample":
            cols[f] = pa.array([int(v) for v in vals], pa.int64())
        elif f in numeric:
            cols[f] = pa.array([None if v == "" else float(v) for v in vals], pa.float64())
        else:
            cols[f] = pa.array(vals, pa.string())
    write_whole(path, lambda tmp: pq.write_table(pa.table(cols), tmp))
    return True


def summarize(table: list[dict], n_joints: int) -> list[dict]:
    """Median, 5th and 95th percentile of every metric, per controller and joint; diverged count."""
    out = []
    names = list(dict.fromkeys(r["controller"] for r in table))
    for name in names:
        rows = [r for r in table if r["controller"] == name]
        ok = [r for r in rows if r["status"] == "ok"]
        invalid = sum(r["status"].startswith("invalid sample") for r in rows)
        entry = {"controller": name, "runs": len(rows), "diverged": len(rows) - len(ok) - invalid, "invalid": invalid}
        for j in range(n_joints):
            for k in METRIC_NAMES:
                vals = np.array([float(r[f"{k}_{j + 1}"]) for r in ok if r[f"{k}_{j + 1}"] != ""])
                for q, label in ((50, "median"), (5, "p5"), (95, "p95")):
                    entry[f"{k}_{j + 1}_{label}"] = "" if vals.size == 0 else repr(float(np.percentile(vals, q)))
                entry[f"{k}_{j + 1}_count"] = int(vals.size)
        out.append(entry)
    return out


def format_summary(summary: list[dict], n_joints: int,
                   metrics=("rms_error_second_half", "max_error_after_5s", "peak_torque")) -> str:
    head = f"{'controller':<12} {'runs':>5} {'diverged':>8} {'invalid':>7}  " + "  ".join(
        f"{m + f'_{j + 1}':>34}" for j in range(n_joints) for m in metrics)
    lines = [head, f"{'':<12} {'':>5} {'':>8} {'':>7}  " + "  ".join(
        f"{'median [p5, p95]':>34}" for _ in range(n_joints * len(metrics)))]
    for e in summary:
        cells = []
        for j in range(n_joints):
            for m in metrics:
                md, lo, hi = (e[f"{m}_{j + 1}_{s}"] for s in ("median", "p5", "p95"))
                cells.append(f"{'-':>34}" if md == ""
                             else f"{float(md):.3e} [{float(lo):.2e}, {float(hi):.2e}]".rjust(34))
        lines.append(f"{e['controller']:<12} {e['runs']:>5} {e['diverged']:>8} {e['invalid']:>7}  " + "  ".join(cells))
    return "\n".join(lines)


def wall_clock_estimate(start: float, done: int, new_done: int, total: int) -> float | None:
    """Seconds left, from the rate of the samples run in this invocation."""
    if new_done <= 0:
        return None
    rate = (time.perf_counter() - start) / new_done
    return rate * (total - done)
