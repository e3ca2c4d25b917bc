"""This checkout timed against another one (``dualadapt bench --baseline DIR``, a git worktree of
an earlier commit): the warm runs, the step API, the Panda run and the cold first ``dualadapt run
paper`` of each, in fresh processes, alternated; the ratios say what a change cost or gained."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

__all__ = ["compare_checkouts", "format_comparison", "check_checkout"]


# (written out, not imported from this module: it runs against the other checkout's API too)
_AB_SNIPPET = """
import json, statistics, sys, time
import numpy as np
import dualadapt as da
from dualadapt.config import load_scenario

out = {}
sc = da.paper_scenario()
for c in sc.controllers:
    sc.simulate(c.name)
    ts = []
    for _ in range(REPEAT):
        t0 = time.perf_counter()
        sc.simulate(c.name)
        ts.append(time.perf_counter() - t0)
    out["warm_" + c.name] = min(ts)
rt = da.RealTimeController(sc.controller("dual"), 1e-3, reference=sc.reference, torque_limit=200.0)
state = rt.initial_state()
q, dq = np.array([0.5, 0.5]), np.zeros(2)
rt.step(0.0, q, dq, state)
per = []
for r in range(5):
    t0 = time.perf_counter()
    for k in range(20000):
        rt.step((r * 20000 + k) * 1e-3, q, dq, state)
    per.append((time.perf_counter() - t0) / 20000)
out["step_api_two_link_dual"] = statistics.median(per)
if PANDA:
    p, _ = load_scenario("panda")
    p.simulate("dual", t_final=p.dt)
    ts = []
    for _ in range(3):
        t0 = time.perf_counter()
        p.simulate("dual")
        ts.append(time.perf_counter() - t0)
    out["panda_dual"] = min(ts)
print(json.dumps(out))
"""

#: what the comparison with another checkout measures, and how each is reported
_AB_ROWS = (("warm_dual", "warm paper run, dual", 1e3, "ms"),
            ("warm_slotine_li", "warm paper run, slotine_li", 1e3, "ms"),
            ("warm_fuzzy", "warm paper run, fuzzy", 1e3, "ms"), ("warm_ctc", "warm paper run, ctc", 1e3, "ms"),
            ("step_api_two_link_dual", "step API, two-link dual", 1e6, "us"),
            ("panda_dual", "panda 20 s run, dual", 1.0, "s"),
            ("cold_run_paper", "cold `dualadapt run paper`", 1.0, "s"),
            ("montecarlo_command", "`dualadapt montecarlo paper`", 1.0, "s"))

#: the Monte-Carlo command timed whole (start-up, samples, table, figures, report), as a user runs it
MONTECARLO_ARGS = ("montecarlo", "paper", "--controllers", "dual,ctc", "--quiet")


def _this_checkout() -> Path:
    """The source checkout this package runs from, or ValueError (an installed copy)."""
    root = Path(__file__).resolve().parents[3]  # (src/dualadapt/bench/compare.py)
    if not (root / "src" / "dualadapt" / "__init__.py").is_file():
        raise ValueError("--baseline compares two source checkouts, and this dualadapt is not run from one "
                         "(install it with pip install -e from a clone)")
    return root


def check_checkout(path) -> Path:
    """``path`` as the root of a dualadapt source checkout (``src/dualadapt`` in it), or
    ValueError saying what is missing (also when this package is not run from a checkout)."""
    _this_checkout()
    root = Path(path)
    if not (root / "src" / "dualadapt" / "__init__.py").is_file():
        raise ValueError(f"--baseline: {root} is not a dualadapt checkout (no src/dualadapt/__init__.py); "
                         "make one with: git worktree add ../baseline <commit>")
    return root.resolve()


def _checkout_label(root: Path) -> str:
    try:
        out = subprocess.run(["git", "-C", str(root), "log", "-1", "--format=%h %s"], capture_output=True,
                             text=True, check=True, timeout=30)
        return out.stdout.strip()[:72]
    except (OSError, subprocess.SubprocessError):
        return str(root)


def _in_checkout(src: Path, args: list, env: dict | None = None) -> str:
    env = dict(os.environ if env is None else env, PYTHONPATH=str(src))
    out = subprocess.run([sys.executable, *args], env=env, check=True, capture_output=True, text=True)
    return out.stdout


def compare_checkouts(baseline, *, rounds: int = 3, repeat: int = 7, cold: bool = True, panda: bool = True,
                      montecarlo: int = 1000) -> dict:
    """The same measurements of this checkout and of ``baseline`` (another checkout, e.g. a git
    worktree of an earlier commit), each in fresh processes, the two alternated ``rounds``
    times; the best of each.  With ``montecarlo`` (samples; 0: not) also the whole command
    ``dualadapt montecarlo paper --n N --controllers dual,ctc`` with its figures, each side's loops
    loaded from its own cache (filled by a short study first), and the machine's load (1-minute
    average) read before each of them.  Returns ``{"baseline": label, "this": label, "rows": {key:
    {"baseline": s, "this": s, "ratio": this / baseline}}, "load_1min": [min, max]}``."""
    base_root = check_checkout(baseline)
    this_root = _this_checkout()
    try:
        import pinocchio  # noqa: F401
    except ImportError:
        panda = False
    snippet = _AB_SNIPPET.replace("REPEAT", str(int(repeat))).replace("PANDA", str(bool(panda)))
    best: dict = {"baseline": {}, "this": {}}
    loads = []
    with tempfile.TemporaryDirectory(prefix="dualadapt-bench-ab-") as tmp:
        if montecarlo:  # (each side compiles the loops its studies run, untimed)
            for side, root in (("baseline", base_root), ("this", this_root)):
                _in_checkout(root / "src", ["-m", "dualadapt", *MONTECARLO_ARGS, "--n", "4", "--out",
                                            str(Path(tmp) / f"mc-warm-{side}")],
                             dict(os.environ, NUMBA_CACHE_DIR=str(Path(tmp) / f"cache-{side}")))
        for r in range(rounds):
            for side, root in (("baseline", base_root), ("this", this_root)):
                src = root / "src"
                # each side's own compilation cache: loaded, not compiled, in the timed processes
                env = dict(os.environ, NUMBA_CACHE_DIR=str(Path(tmp) / f"cache-{side}"))
                values = json.loads(_in_checkout(src, ["-c", snippet], env).strip().splitlines()[-1])
                if cold:
                    cache = Path(tmp) / f"cold-{side}-{r}"
                    t0 = time.perf_counter()
                    _in_checkout(src, ["-m", "dualadapt", "run", "paper", "--quiet", "--out", str(cache / "run")],
                                 dict(os.environ, NUMBA_CACHE_DIR=str(cache / "numba")))
                    values["cold_run_paper"] = time.perf_counter() - t0
                if montecarlo:
                    loads.append(os.getloadavg()[0])
                    t0 = time.perf_counter()
                    _in_checkout(src, ["-m", "dualadapt", *MONTECARLO_ARGS, "--n", str(int(montecarlo)), "--out",
                                       str(Path(tmp) / f"mc-{side}-{r}")], env)
                    values["montecarlo_command"] = time.perf_counter() - t0
                for k, v in values.items():
                    best[side][k] = min(v, best[side].get(k, math.inf))
    rows = {k: {"baseline": best["baseline"][k], "this": best["this"][k],
                "ratio": best["this"][k] / best["baseline"][k]}
            for k, *_ in _AB_ROWS if k in best["baseline"] and k in best["this"]}
    return {"baseline": _checkout_label(base_root), "this": _checkout_label(this_root), "rounds": rounds, "rows": rows,
            "montecarlo_samples": int(montecarlo), "load_1min": [min(loads), max(loads)] if loads else None}


def format_comparison(ab: dict) -> str:
    """The comparison of two checkouts as text."""
    lines = [f"this checkout ({ab['this']}) against {ab['baseline']}: best of {ab['rounds']} fresh processes each, "
             "alternated", f"  {'measurement':<30} {'baseline':>11} {'this':>11} {'this/baseline':>14}"]
    for key, label, scale, unit in _AB_ROWS:
        if key in ab["rows"]:
            r = ab["rows"][key]
            lines.append(f"  {label:<30} {r['baseline'] * scale:>8.2f} {unit:<2} {r['this'] * scale:>8.2f} {unit:<2} "
                         f"{r['ratio']:>13.3f}x")
    if ab.get("load_1min"):
        lo, hi = ab["load_1min"]
        lines.append(f"  (montecarlo: --n {ab['montecarlo_samples']} --controllers dual,ctc, figures included; machine "
                     f"load {lo:.2f}-{hi:.2f} before those runs, 1-minute average, on {os.cpu_count()} CPUs)")
    return "\n".join(lines)


