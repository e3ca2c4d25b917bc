"""Regenerate the tables the README quotes, from runs, and check that the README holds them.

    python docs/scripts/readme_tables.py                      # print every table (minutes)
    python docs/scripts/readme_tables.py paper panda          # some of them
    python docs/scripts/readme_tables.py --check README.md    # exit 1 naming any table the file lacks

Tables: ``paper`` (the paper's study, every metric), ``paper-realistic`` (second-half error over
the sensor seeds 0-9, a range where the outcome is chaotic: ``paper_realistic_table.py``),
``montecarlo`` (``dualadapt montecarlo paper --n 1000``'s summary; about a minute on two cores),
``panda`` (the Panda's second-half error per joint; needs the robots extra) and ``timings`` (the
README's timing claims: the first ``run paper`` on a fresh cache, a cached one and the Monte-Carlo
command, each in a fresh process with the machine's load beside it; printed, not checked).  The test suite
checks the ``paper`` table on every run.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from dualadapt.config import load_scenario  # noqa: E402
from dualadapt.metrics import compute_metrics  # noqa: E402


def _g(v: float | None, unit: str = "") -> str:
    """Three significant digits, e-notation below 0.01."""
    if v is None:
        return "never"
    text = f"{v:.2e}".replace("e-0", "e-") if abs(v) < 0.01 else f"{v:.3g}"
    return text + unit


def paper() -> str:
    sc, _ = load_scenario("paper")
    lines = ["| controller | joint | RMS e [rad] | RMS e, 2nd half | max \\|e\\|, t > 5 s | settling (0.01 rad) | "
             "peak \\|tau\\| [N m] |", "|---|---|---|---|---|---|---|"]
    for c in sc.controllers:
        m = compute_metrics(sc.simulate(c.name))
        for j, jm in enumerate(m.joints, start=1):
            lines.append(f"| {c.name} | {j} | {_g(jm.rms_error)} | {_g(jm.rms_error_second_half)} | "
                         f"{_g(jm.max_error_after_5s)} | {_g(jm.settling_time, ' s')} | {jm.peak_torque:.0f} |")
    return "\n".join(lines)


def paper_realistic() -> str:
    import paper_realistic_table as t

    lines = [f"| controller | RMS e, 2nd half (j1, j2) [rad], sensor seeds {t.SEEDS.start}-{t.SEEDS.stop - 1} |",
             "|---|---|"]
    for name, e in t.errors().items():
        lines.append(f"| {t.LABELS.get(name, name)} | {', '.join(t.cell(e[:, j]) for j in range(e.shape[1]))} |")
    return "\n".join(lines)


def montecarlo() -> str:
    from dualadapt.studies import montecarlo as mc

    _, doc = load_scenario("paper")
    spec = mc.make_spec(doc, seed=0, n=1000, perturb=doc["montecarlo"]["perturb"])
    with tempfile.TemporaryDirectory() as tmp:
        table = mc.run_study(spec, Path(tmp) / "study")
    lines = ["| controller | RMS e, 2nd half [rad], joint 1: median [p5, p95] | joint 2 | diverged |",
             "|---|---|---|---|"]
    for e in mc.summarize(table, 2):
        cells = [f"{_g(float(e[f'rms_error_second_half_{j}_median']))} "
                 f"[{_g(float(e[f'rms_error_second_half_{j}_p5']))}, {_g(float(e[f'rms_error_second_half_{j}_p95']))}]"
                 for j in (1, 2)]
        lines.append(f"| {e['controller']} | {cells[0]} | {cells[1]} | {e['diverged']} |")
    return "\n".join(lines)


def panda() -> str:
    sc, _ = load_scenario("panda")
    n = sc.plant.n_joints
    lines = ["| | " + " | ".join(f"j{j}" for j in range(1, n + 1)) + " |", "|---" * (n + 1) + "|"]
    for c in sc.controllers:
        m = compute_metrics(sc.simulate(c.name))
        lines.append(f"| {c.name} | " + " | ".join(_g(j.rms_error_second_half) for j in m.joints) + " |")
    return "\n".join(lines)


def timings() -> str:
    """The README's timing claims, each command in a fresh process as a user runs it: the first
    ``dualadapt run paper`` on a fresh machine (an empty compilation cache), the same once the cache
    is filled, a first short study (which compiles the loops its samples run) and the Monte-Carlo
    command of the performance section (figures included), with the machine's load (1-minute
    average) before each."""
    import os
    import subprocess
    import time

    rows = [("`dualadapt run paper`, first run (empty compilation cache)", ["run", "paper", "--quiet"], "fresh"),
            ("`dualadapt run paper`, cache filled", ["run", "paper", "--quiet"], "cache"),
            ("`dualadapt montecarlo paper --n 4 --controllers dual,ctc`, first study (compiles the loops a "
             "sample runs)", ["montecarlo", "paper", "--n", "4", "--controllers", "dual,ctc", "--quiet"], "cache"),
            ("`dualadapt montecarlo paper --n 1000 --controllers dual,ctc` (figures included)",
             ["montecarlo", "paper", "--n", "1000", "--controllers", "dual,ctc", "--quiet"], "cache")]
    lines = [f"| command ({os.cpu_count()} CPUs) | wall time | load before it |", "|---|---|---|"]
    with tempfile.TemporaryDirectory() as tmp:
        for k, (label, args, cache) in enumerate(rows):
            env = dict(os.environ, NUMBA_CACHE_DIR=str(Path(tmp) / "cache"))
            load = os.getloadavg()[0]
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-m", "dualadapt", *args, "--out", str(Path(tmp) / f"out-{k}")], env=env,
                           check=True, capture_output=True)
            lines.append(f"| {label} | {time.perf_counter() - t0:.1f} s | {load:.2f} |")
    return "\n".join(lines)


TABLES = {"paper": paper, "paper-realistic": paper_realistic, "montecarlo": montecarlo, "panda": panda,
          "timings": timings}
#: tables of measured times: printed, never checked verbatim (no two runs give the same figures)
MEASURED = {"timings"}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("tables", nargs="*", choices=[[], *TABLES], help="which tables (default: all)")
    parser.add_argument("--check", metavar="FILE", type=Path, help="check that FILE holds each table verbatim")
    args = parser.parse_args(argv)
    names = args.tables or [t for t in TABLES if not (args.check and t in MEASURED)]
    text = args.check.read_text() if args.check else None
    missing = []
    for name in names:
        table = TABLES[name]()
        if text is None:
            print(f"{name}:\n{table}\n")
        elif name in MEASURED:
            print(f"{name} (measured, not checked):\n{table}\n")
        elif table not in text:
            missing.append(name)
            print(f"{args.check} lacks the {name} table as the runs give it:\n{table}\n", file=sys.stderr)
    if text is not None and not missing:
        print(f"{args.check} holds the {', '.join(names)} table{'s' if len(names) > 1 else ''} as the runs give them")
    return 1 if missing else 0


if __name__ == "__main__":
    sys.exit(main())
