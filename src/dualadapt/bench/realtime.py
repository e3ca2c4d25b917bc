"""The real-time harness in the bench (``realtime`` in its JSON): the dual controller's C step
and the compiled plant at 1 kHz in their POSIX thread, on the two-link arm and the Panda, while
the Python side makes garbage (:func:`realtime_benchmarks`)."""

from __future__ import annotations

__all__ = ["realtime_benchmarks", "format_realtime", "TARGETS"]

#: per case: the controller's p99.99 and max compute latency (us) allowed, and no deadline miss or
#: allocation
TARGETS = {"two_link_dual": {"p99_99_us": 20.0}, "panda_dual": {"p99_99_us": 100.0, "max_us": 500.0}}


def realtime_benchmarks(seconds: float = 60.0) -> dict:
    """``{case: RealtimeReport.as_dict() + {"targets"}}`` for the paper's arm and (robots extra)
    the Panda, each ``seconds`` long."""
    from ..config import ScenarioError, load_scenario
    from ..harness import run_realtime, scenario_steps

    out = {}
    for case, scenario in (("two_link_dual", "paper"), ("panda_dual", "panda")):
        try:
            sc, _ = load_scenario(scenario)
        except ScenarioError:  # (the Panda without the robots extra)
            continue
        step, plant, x0, z0 = scenario_steps(sc, sc.controller("dual"), 1e-3, min(sc.dt, 1e-3))
        report = run_realtime(step, plant, x0=x0, z0=z0, seconds=seconds, python_load=True)
        out[case] = {**report.as_dict(), "targets": TARGETS[case]}
    return out


def _met(v: dict) -> bool:
    t = v["targets"]
    return (v["deadline_misses"] == 0 and v["allocations_per_step"] == 0 and v["status"] == 0
            and all(v[k] <= lim for k, lim in t.items()))


def format_realtime(info: dict) -> list[str]:
    """The report's lines for :func:`realtime_benchmarks`."""
    lines = ["", "real-time harness (C steps in a POSIX thread at 1 kHz, the Python side collecting garbage "
                 "meanwhile):"]
    for case, v in info.items():
        want = ", ".join(f"{k[:-3].replace('_', '.')} <= {lim:g} us" for k, lim in v["targets"].items())
        w = v["wake_jitter_us"]
        lines.append(f"  {case:<14} {v['cycles']} cycles ({v['note']}; load {v['load_1min']:.2f}): controller "
                     f"p50 {v['p50_us']:.1f} / p99 {v['p99_us']:.1f} / p99.9 {v['p99_9_us']:.1f} / p99.99 "
                     f"{v['p99_99_us']:.1f} / max {v['max_us']:.1f} us; wake-up jitter p50 {w['p50']:.0f} / p99.99 "
                     f"{w['p99_99']:.0f} / max {w['max']:.0f} us; {v['deadline_misses']} deadline misses, "
                     f"{v['allocations_per_step']:g} allocations a step (target {want}, no miss, no allocation: "
                     f"{'met' if _met(v) else 'NOT MET'})")
    return lines
