"""A sweep's results by grid point: which value gave which result.

For each controller, the swept keys that change its run (a gain of another controller does not),
and one row per distinct run: the values of those keys, the second-half RMS error of every
joint, the worst joint's largest error after 5 s and peak torque, the status.  Rows are sorted by
the **score**, the second-half RMS error averaged over the joints (diverged and invalid runs
last), and the best is marked.  A controller that no swept key changes has a single row.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

from .montecarlo import StudySpec

__all__ = ["SweepRow", "ControllerSweep", "sweep_rows", "format_sweep", "short_keys"]


@dataclass(frozen=True)
class SweepRow:
    """One distinct run of a controller in a sweep."""

    sample: int
    values: dict  # swept key -> value, for the keys that change this controller's run
    rms_second_half: tuple[float | None, ...]  # per joint [rad]
    max_error_after_5s: float | None  # worst joint [rad]
    peak_torque: float | None  # worst joint [N m]
    status: str

    @property
    def ok(self) -> bool:
        return self.status == "ok" and all(v is not None for v in self.rms_second_half)

    @property
    def score(self) -> float:
        """The second-half RMS error averaged over the joints (inf for a run without one)."""
        return sum(self.rms_second_half) / len(self.rms_second_half) if self.ok else float("inf")


@dataclass(frozen=True)
class ControllerSweep:
    """A controller's rows in a sweep, best first; ``keys``: the swept keys that change its run."""

    controller: str
    keys: tuple[str, ...]
    rows: tuple[SweepRow, ...]

    @property
    def best(self) -> SweepRow | None:
        return self.rows[0] if self.rows and self.rows[0].ok else None


def _float(text: str) -> float | None:
    return None if text == "" else float(text)


def _keys_that_change(spec: StudySpec, name: str) -> tuple[str, ...]:
    """The swept keys whose value changes controller ``name``'s run: some two grid points that
    differ in that key only have different runs."""
    sizes = [len(v) for _, v in spec.grid]
    strides = [1] * len(sizes)
    for k in range(len(sizes) - 2, -1, -1):
        strides[k] = strides[k + 1] * sizes[k + 1]
    changing = []
    for k, (key, _) in enumerate(spec.grid):
        for i in range(spec.n_samples):
            digit = (i // strides[k]) % sizes[k]
            if digit and spec.source(i, name) != spec.source(i - digit * strides[k], name):
                changing.append(key)
                break
    return tuple(changing)


def sweep_rows(table: list[dict], spec: StudySpec, n_joints: int) -> list[ControllerSweep]:
    """Each controller's distinct runs in the sweep ``spec`` (whose ``table`` is
    :func:`~dualadapt.studies.montecarlo.run_study`'s), sorted by score, best first."""
    if not spec.grid:
        raise ValueError("sweep_rows: the study is not a sweep (it has no grid)")
    names = [c["name"] for c in spec.document["controllers"]]
    out = []
    for name in names:
        keys = _keys_that_change(spec, name)
        rows = []
        for r in table:
            i = int(r["sample"])
            if r["controller"] != name or spec.source(i, name) != i:
                continue
            rows.append(SweepRow(
                sample=i,
                values={k: json.loads(r[k]) for k in keys},
                rms_second_half=tuple(_float(r[f"rms_error_second_half_{j + 1}"]) for j in range(n_joints)),
                max_error_after_5s=_worst(r, "max_error_after_5s", n_joints),
                peak_torque=_worst(r, "peak_torque", n_joints),
                status=r["status"] + (f" at t = {float(r['diverged_at']):.4g} s" if r.get("diverged_at") else ""),
            ))
        rows.sort(key=lambda row: (row.score, row.sample))
        out.append(ControllerSweep(name, keys, tuple(rows)))
    return out


def _worst(row: dict, metric: str, n_joints: int) -> float | None:
    vals = [_float(row[f"{metric}_{j + 1}"]) for j in range(n_joints)]
    vals = [v for v in vals if v is not None]
    return max(vals) if vals else None


def short_keys(keys) -> dict[str, str]:
    """A column label for each swept key: its last part where that names it alone
    (``controllers.dual.gains.kd`` -> ``kd``), else the whole key."""
    keys = list(keys)
    last = [k.rsplit(".", 1)[-1] for k in keys]
    return {k: (s if last.count(s) == 1 else k) for k, s in zip(keys, last)}


def _cell(v) -> str:
    return "-" if v is None else f"{v:.3e}"


def format_sweep(sweeps: list[ControllerSweep], n_joints: int, *, limit: int = 15) -> str:
    """The sweep as text: a block per controller, one row per distinct run (at most ``limit``,
    best first, the best marked ``*``)."""
    blocks = []
    for cs in sweeps:
        if not cs.keys:
            r = cs.rows[0]
            blocks.append(f"{cs.controller}: no swept key changes it; run once: second-half RMS error "
                          f"{', '.join(_cell(v) for v in r.rms_second_half)} rad, {r.status}")
            continue
        labels = short_keys(cs.keys)
        widths = {k: max(len(labels[k]), *(len(json.dumps(r.values[k])) for r in cs.rows)) for k in cs.keys}
        head = ("   " + "  ".join(f"{labels[k]:>{widths[k]}}" for k in cs.keys) + "  "
                + "  ".join(f"{f'RMS e 2nd half {j + 1}':>16}" for j in range(n_joints))
                + f"  {'max |e| t>5s':>12}  {'peak |tau|':>10}  status")
        lines = [f"{cs.controller}: {len(cs.rows)} runs over {', '.join(cs.keys)}; sorted by the second-half RMS "
                 f"error averaged over the joints [rad], * the best", head]
        for n, r in enumerate(cs.rows[:limit]):
            mark = " * " if n == 0 and r.ok else "   "
            lines.append(mark + "  ".join(f"{json.dumps(r.values[k]):>{widths[k]}}" for k in cs.keys) + "  "
                         + "  ".join(f"{_cell(v):>16}" for v in r.rms_second_half)
                         + f"  {_cell(r.max_error_after_5s):>12}  {_cell(r.peak_torque):>10}  {r.status}")
        if len(cs.rows) > limit:
            lines.append(f"   ... and {len(cs.rows) - limit} more rows in table.csv")
        blocks.append("\n".join(lines))
    return "\n\n".join(blocks)
