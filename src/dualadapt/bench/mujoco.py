"""Benchmarks of the MuJoCo plant: ``paper-mujoco`` and ``panda-mujoco``, one 20 s run per
controller, beside MuJoCo stepping the same model alone (the same friction callback, the same
steps, no controller) in the same run: the controller's share of the loop is the run's time less
MuJoCo's own stepping.  Targets: ``paper-mujoco`` under 1 s, ``panda-mujoco`` under 5 s, and the
controller's share no larger than MuJoCo's stepping cost (on ``panda-mujoco``, with the compiled
dynamics, x0.3 of it; the controllers through Pinocchio's callbacks are timed beside them)."""

from __future__ import annotations

import time

__all__ = ["mujoco_benchmarks", "TARGETS_S"]

#: the 20 s run's target per scenario, seconds
TARGETS_S = {"paper-mujoco": 1.0, "panda-mujoco": 5.0}
#: the controller's share of a run, at most this times MuJoCo's own stepping
SHARE_TARGETS = {"paper-mujoco": 1.0, "panda-mujoco": 0.3}


def _stepping_alone(scenario, samples: int) -> float:
    """MuJoCo stepping the scenario's plant for ``samples`` control periods (the friction callback
    in place, the torque held at zero) as the closed loop steps it, from compiled code (or from
    Python where the closed loop does so too): seconds."""
    from ..mujoco.engine import engine_addresses, engine_hooks, engine_steps
    from ..mujoco.model import _mujoco, build_mujoco

    mj = _mujoco()
    system = build_mujoco(scenario.plant, scenario.dt)
    nsub = round(scenario.control_period / scenario.dt)
    d = system.new_data()
    d.qpos[:], d.qvel[:] = scenario.q0, scenario.dq0
    step, model = mj.mj_step, system.model
    engine = engine_addresses(model, d, scenario.plant.engine.friction == "exact")
    with engine_hooks(scenario.plant, d) as hooks:
        engine_steps(engine, 0, hooks.stop)  # (compiled or loaded from the cache, outside the timing)
        t0 = time.perf_counter()
        if engine[0] != 0:
            engine_steps(engine, samples * nsub, hooks.stop)
        else:
            for k in range(samples):
                d.time = k * scenario.control_period  # (as the closed loop sets it: the friction law's time)
                step(model, d, nsub)
        return time.perf_counter() - t0


def mujoco_benchmarks(repeat: int = 5) -> dict | None:
    """``{scenario: {"stepping_s", "runs": {controller: {"seconds", "status"}}, "target_s"}}``: the
    best of ``repeat`` rounds, each round timing MuJoCo alone and then every controller (so that a
    slow moment of the machine falls on both); None where the mujoco extra is not installed.  A
    scenario that needs another extra (the Panda: robots) is left out."""
    try:
        import mujoco  # noqa: F401
    except ImportError:
        return None
    from ..config import ScenarioError, load_scenario

    out = {}
    for name in TARGETS_S:
        try:
            sc, _ = load_scenario(name)
            # a URDF robot: its controllers through Pinocchio's callbacks too, beside the compiled ones
            paths = {"": sc} if sc.plant.model.__class__.__name__ != "PinocchioModel" else \
                {"": sc, " (callbacks)": load_scenario(name, ['robot.dynamics="pinocchio"'])[0]}
        except ScenarioError:  # (the Panda without the robots extra)
            continue
        samples = round(sc.t_final / sc.control_period)
        _stepping_alone(sc, 10)  # (the callback's kernel loaded, outside the timing)
        for s in paths.values():
            for c in s.controllers:
                s.simulate(c.name, t_final=s.control_period)  # compile or load from the cache, likewise
        alone = float("inf")
        runs = {c.name + suffix: {"seconds": float("inf")} for suffix in paths for c in sc.controllers}
        for _ in range(repeat):
            alone = min(alone, _stepping_alone(sc, samples))
            for suffix, s in paths.items():
                for c in s.controllers:
                    t0 = time.perf_counter()
                    res = s.simulate(c.name)
                    key = c.name + suffix
                    runs[key] = {"seconds": min(runs[key]["seconds"], time.perf_counter() - t0),
                                 "status": res.status.name}
        out[name] = {"stepping_s": alone, "runs": runs, "target_s": TARGETS_S[name],
                     "share_target": SHARE_TARGETS[name]}
    if "paper-mujoco" in out:
        out["paper-mujoco"]["native_friction"] = _native_against_exact()
    return out


def _native_against_exact() -> dict:
    """``paper-mujoco`` with MuJoCo's own damping and frictionloss against the exact law: per
    controller and joint, the relative change of the RMS error and of the RMS torque, and the
    largest friction-torque gap where the joint moves faster than 0.2 rad/s and anywhere."""
    from ..config import load_scenario
    from ..metrics import compute_metrics

    exact, _ = load_scenario("paper-mujoco")
    native, _ = load_scenario("paper-mujoco", sets=['plant.friction="native"'])
    out = {}
    for c in exact.controllers:
        a, b = exact.simulate(c.name), native.simulate(c.name)
        ma, mb = compute_metrics(a).joints, compute_metrics(b).joints
        gap = abs(a.friction - b.friction)
        out[c.name] = {"rms_error_change": [jb.rms_error / ja.rms_error - 1 for ja, jb in zip(ma, mb)],
                       "rms_torque_change": [jb.rms_torque / ja.rms_torque - 1 for ja, jb in zip(ma, mb)],
                       "friction_gap_moving": float(gap[abs(a.dq) > 0.2].max()), "friction_gap": float(gap.max())}
    return out


def format_mujoco(info: dict) -> list[str]:
    """The report's lines for :func:`mujoco_benchmarks`."""
    lines = ["", "MuJoCo as the plant (20 s, 1 kHz control, RK4 at 1 ms, friction by callback; best of runs):"]
    for name, v in info.items():
        step = v["stepping_s"]
        lines.append(f"  {name}: MuJoCo stepping alone {step:.3f} s; target per run < {v['target_s']:.0f} s")
        for c, r in v["runs"].items():
            share = r["seconds"] - step
            if c.endswith("(callbacks)"):
                verdict = "beside"
            else:
                cap = v.get("share_target", 1.0)
                met = r["seconds"] < v["target_s"] and share <= cap * step
                verdict = f"target x{cap:g}: {'met' if met else 'NOT met'}"
            lines.append(f"    {c:<16} {r['seconds']:.3f} s  controller's share {share:.3f} s = "
                         f"x{share / step:.2f} MuJoCo's stepping  [{verdict}]")
        nat = v.get("native_friction")
        if nat:
            lines.append("    native friction (damping + frictionloss) against the exact law, change of RMS error / "
                         "RMS torque per joint; largest friction gap at |dq| > 0.2 rad/s and anywhere:")
            for c, r in nat.items():
                lines.append(f"      {c:<12} " + ", ".join(f"{e:+.3%} / {t:+.3%}" for e, t in
                                                        zip(r["rms_error_change"], r["rms_torque_change"]))
                             + f"; {r['friction_gap_moving']:.2g} N m, {r['friction_gap']:.2g} N m")
    return lines
