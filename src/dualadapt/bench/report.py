"""The benchmark's figures as text (:func:`format_report`, with the targets they are held against)
and as a JSON file written whole (:func:`write_json`; ``docs/bench.json`` is one)."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from .identification import format_identification
from .mujoco import format_mujoco
from .realtime import format_realtime

__all__ = ["format_report", "check_json_path", "write_json"]


def _met(ok: bool) -> str:
    return ": met" if ok else ": NOT MET"


def format_report(data: dict) -> str:
    """The benchmark table as text."""
    lines = [f"dualadapt benchmark: {data['scenario']}  (python {data['machine']['python']}, "
             f"{data['machine']['cpu_count']} cpus)", ""]
    lines.append(f"{'path':<12} {'controller':<11} {'time':>10} {'x compiled dual':>16}  "
                 f"{'RMS e, 2nd half (j1, j2)':<28} note")
    for r in data["rows"]:
        e = ", ".join("-" if not np.isfinite(v) else f"{v:.3e}" for v in r["rms_error_second_half"])
        lines.append(f"{r['name']:<12} {r['controller']:<11} {r['seconds'] * 1e3:>8.1f}ms "
                     f"{r['ratio_to_baseline']:>16.2f}  {e:<28} {r['note']}")
    c = data.get("cold")
    if c:
        lines += ["", "cold start (fresh process: import + compile or load + one dual run):"]
        for key, label in (("empty_cache", "empty cache"), ("warm_cache", "second process")):
            v = c[key]
            lines.append(f"  {label:<15} import {v['import_s']:.2f} s, first result at {v['first_call_s']:.2f} s")
    if data.get("step_api_us"):
        lines += ["", f"real-time step API (RealTimeController.step, two-link dual): "
                  f"{data['step_api_us']['two_link_dual']:.1f} us per step "
                  f"(target {data['targets']['step_api_us']:.0f} us)"]
        su = data["step_api_us"]
        if "panda_dual" in su:
            want = data["targets"]["panda_step_api_us"]
            lines.append(f"  Panda (7 joints, 70 parameters), compiled dynamics: {su['panda_dual']:.1f} us per step "
                         f"(target {want:.0f} us{_met(su['panda_dual'] <= want)}); the law alone, called from "
                         f"compiled code as the closed loop calls it: {su['panda_law']:.1f} us")
        if "panda_dual_callbacks" in su:
            calls = su.get("panda_regressor_calls", float("nan"))
            lines.append(f"  Panda through Pinocchio's callbacks: {su['panda_dual_callbacks']:.1f} us per step "
                         f"(x{su['panda_dual_callbacks'] / su['panda_dual']:.1f}), the law from compiled code "
                         f"{su['panda_law_callbacks']:.1f} us, of which the regressor's two Pinocchio calls "
                         f"{calls:.1f} us")
    gs = data.get("geometry_step_us")
    if gs:
        us, extra = gs["us"], gs["natural_over_euclidean_us"]
        lines += ["", f"  Panda step API by adaptive law (best of {gs['rounds']} alternated rounds of {gs['steps']}): "
                  + ", ".join(f"{k} {v:.1f} us" for k, v in us.items()),
                  f"  natural law over the Euclidean gradient law: {extra:+.1f} us "
                  f"(target at most +{gs['target_us']:.0f} us{_met(extra <= gs['target_us'])})"]
    dc = data.get("dynamics_check")
    if dc:
        tg = data["targets"]["dynamics_check_rel"]
        lines += ["", "compiled rigid-body dynamics against Pinocchio: worst relative difference over random "
                      "states and parameters"]
        for robot, v in dc.items():
            worst = max(v["worst"].values())
            lines.append(f"  {robot:<10} ({v['joints']} joints, {v['states']} states): "
                         + ", ".join(f"{k} {x:.1e}" for k, x in v["worst"].items())
                         + f"  (target {tg:.0e}{_met(worst <= tg)})")
    m = data.get("montecarlo")
    if m:
        tg = data["targets"]
        lines += ["", f"Monte-Carlo, paper, dual + ctc, {m['samples']} samples "
                      f"({m['simulations']} simulations of 20 s), 1 and 2 workers alternated, best of "
                      f"{m.get('rounds', 1)} (machine load {m['load_1min'][0]:.2f}-{m['load_1min'][1]:.2f}, "
                      f"1-minute average, on {os.cpu_count()} CPUs):"]
        for w in (1, 2):
            w_key = w if w in m["seconds"] else str(w)
            lines.append(f"  {w} worker{'s' if w > 1 else ' '}: {m['seconds'][w_key]:.1f} s "
                         f"(1000 samples: {m['projected_1000_samples_s'][w_key]:.0f} s)")
        speedup, want = m["speedup_2_workers"], tg["montecarlo_speedup_2_workers"]
        lines.append(f"  speed-up with 2 workers: {speedup:.2f}x (target: {want:.1f}x{_met(speedup >= want)}; "
                     f"1000 samples in {tg['montecarlo_1000_samples_2_workers_s']:.0f} s)")
        lines.append(f"  a sample: {m['sample_s'] * 1e3:.1f} ms, its two simulations alone "
                     f"{m['sample_simulations_s'] * 1e3:.1f} ms: {100 * m['sample_overhead']:+.1f} % around them "
                     f"(target: at most {100 * tg['montecarlo_sample_overhead']:.0f} %"
                     f"{_met(m['sample_overhead'] <= tg['montecarlo_sample_overhead'])})")
    st = data.get("studies")
    if st:
        from ..learning.study import CASES, CONTROLLERS

        tg = data["targets"]
        lines += ["", "long commands (fresh processes):",
                  f"  study learning ({len(CASES) * len(CONTROLLERS)} runs of 20 s): "
                  f"{st['learning_empty_cache_s']:.0f} s with an empty compilation cache, "
                  f"{st['learning_warm_cache_s']:.0f} s with it filled (target: {tg['learning_study_s']:.0f} s)",
                  f"  tune paper --controller dual --trials 200: {st['tune_200_trials_s']:.0f} s "
                  f"(target: {tg['tune_200_trials_s']:.0f} s)"]
        if "panda_learning_s" in st:
            want = tg.get("panda_learning_s", 600.0)
            lines.append(f"  study learning --robot panda (12 runs of 60 s, 300 starts of 20 s): "
                         f"{st['panda_learning_s']:.0f} s (target: {want:.0f} s{_met(st['panda_learning_s'] <= want)})")
    if data.get("mujoco"):
        lines += format_mujoco(data["mujoco"])
    if data.get("realtime"):
        lines += format_realtime(data["realtime"])
    if data.get("identification"):
        lines += format_identification(data["identification"])
    t = data["targets"]
    ref = data.get("reference")
    scaled = ""
    if ref:
        im = ref["target_machine"]
        f_warm = ref["warm_s"] / im["warm_s"]
        s_warm = t["warm_dual_s"] * f_warm  # the warm target scaled to this machine
        scaled = (f"; {s_warm * 1e3:.0f} ms scaled to this machine: "
                  f"{'met' if data['baseline_s'] <= s_warm else 'not met'}")
        lines += ["", "calibration loop (computed torque, hand-written numba; same answer as compiled ctc "
                  f"to {ref['max_rel_error_vs_compiled_ctc']:.0e}):",
                  f"  warm {ref['warm_s'] * 1e3:.2f} ms here, {im['warm_s'] * 1e3:.1f} ms where the targets were set: "
                  f"this machine x{f_warm:.2f}; warm dual target scaled: {s_warm * 1e3:.0f} ms "
                  f"(now {data['baseline_s'] * 1e3:.1f} ms)"]
        if "compile_s" in ref:
            lines.append(f"  fresh process: first result at {ref['first_call_s']:.2f} s "
                         f"(compile {ref['compile_s']:.2f} s; "
                         f"{im['compile_s']:.1f} s there). Compile time follows the code more than the machine: "
                         "the cold target is not scaled")
    fd = data.get("fused_dual")
    if fd:
        lines += ["", f"fused dual loop (the dual law and its plant written out by hand; states agree to "
                  f"{fd['max_abs_state_difference']:.0e}): {fd['fused_min_s'] * 1e3:.1f} ms, the package's loop "
                  f"{fd['package_min_s'] * 1e3:.1f} ms: x{fd['ratio']:.2f} (goal: within x1.3)"]
    lines += ["", f"targets: warm dual <= {t['warm_dual_s'] * 1e3:.0f} ms "
              f"(now {data['baseline_s'] * 1e3:.1f} ms{scaled}); cold first call < {t['cold_first_call_s']:.0f} s"
              + (f" (now {c['empty_cache']['first_call_s']:.2f} s)" if c else "")]
    panda = {r["controller"]: r["seconds"] for r in data["rows"] if r["name"] == "panda"}
    callbacks = {r["controller"]: r["seconds"] for r in data["rows"] if r["name"] == "panda-callbacks"}
    for ctl, seconds in panda.items():
        want = t["panda_run_s"].get(ctl) if isinstance(t["panda_run_s"], dict) else t["panda_run_s"]
        beside = f"; through Pinocchio's callbacks {callbacks[ctl]:.2f} s, x{callbacks[ctl] / seconds:.1f}" \
            if ctl in callbacks else ""
        lines.append(f"         panda 20 s run, {ctl}: {seconds:.3f} s"
                     + (f" (target {want:g} s{_met(seconds <= want)})" if want is not None else "") + beside)
    return "\n".join(lines)


def check_json_path(path) -> Path:
    """``path`` as a Path, or ValueError if a JSON file cannot be written there (checked before
    minutes of timing, not after)."""
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"--json: {path} is a folder; give a file name")
    if not path.parent.is_dir():
        raise ValueError(f"--json: folder {path.parent} does not exist")
    if not os.access(path.parent, os.W_OK):
        raise ValueError(f"--json: folder {path.parent} is not writable")
    return path


def write_json(data: dict, path) -> Path:
    """Write the figures as JSON, whole or not at all: a previous file is replaced only by a
    complete one."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.part")
    try:
        tmp.write_text(json.dumps(data, indent=2))
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path
