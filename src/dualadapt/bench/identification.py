"""Identification in the bench (``identification`` in its JSON): ``dualadapt identify`` and
``dualadapt replay`` timed as whole commands in fresh processes on a simulated 20,000-sample
7-joint log (``panda-gaz``: a Fourier excitation, a 19-bit encoder, 0.05 N m of torque noise,
jittered stamps), and, where the user has converted it (``docs/scripts/gaz_log.py``), on the real
Panda log of Gaz et al., with its residuals (:func:`identification_benchmark`)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

__all__ = ["identification_benchmark", "format_identification", "TARGETS"]

#: the whole ``dualadapt identify`` on a 20,000-sample 7-joint log (s), and the online estimate's
#: held-out residual against the batch consistent fit's on the real log (per joint)
TARGETS = {"identify_20000_samples_s": 30.0, "replay_over_batch": 1.5}


def _simulated_log(path: Path) -> None:
    from ..config import load_scenario
    from ..config.builtin import _PANDA_Q0
    from ..identification import simulated_log
    from ..learning import ExcitationLimits, fourier_reference

    sc, _ = load_scenario("panda-gaz")
    ref = fourier_reference(7, limits=ExcitationLimits(centre=_PANDA_Q0, q_range=0.8, dq_max=1.0, ddq_max=3.0),
                            period=10.0, seed=1)
    simulated_log(sc.plant.model, sc.plant.friction, ref, t_final=19.999, encoder_bits=19, torque_noise=0.05,
                  jitter=0.2, seed=2).save_npz(path)


def _command(args, folder: Path) -> tuple[float, dict]:
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "dualadapt", *args, "--out", str(folder)], check=True, capture_output=True)
    seconds = time.perf_counter() - t0
    name = "identified.json" if args[0] == "identify" else "replay.json"
    return seconds, json.loads((folder / name).read_text())


def identification_benchmark(gaz_log: Path | None = None) -> dict | None:
    """``{"simulated": {...}, "gaz": {...}}`` (``gaz`` with ``gaz_log``); None without the robots
    and identify extras."""
    try:
        import cvxpy  # noqa: F401
        import pinocchio  # noqa: F401
    except ImportError:
        return None
    out: dict = {"targets": TARGETS}
    with tempfile.TemporaryDirectory(prefix="dualadapt-bench-identify-") as d:
        d = Path(d)
        _simulated_log(d / "log.npz")
        logs = {"simulated": (d / "log.npz", "0.3")}
        if gaz_log is not None:
            logs["gaz"] = (Path(gaz_log), "0.333")
        for key, (log, held) in logs.items():
            common = ["panda-gaz", "--log", str(log), "--held-out", held]
            t_id, ident = _command(["identify", *common], d / f"{key}-identify")
            t_rep, rep = _command(["replay", *common], d / f"{key}-replay")
            fits = ident["fits"]
            import numpy as np

            with np.load(log) as z:
                samples = int(z["t"].size)
            out[key] = {
                "samples": samples, "filtered_samples": ident["samples"]["fitted"] + ident["samples"]["held_out"],
                "identify_s": t_id, "replay_s": t_rep, "load_1min": os.getloadavg()[0],
                "held_out": {k: fits[k]["residual_rms"]["held_out"] for k in fits},
                "nonphysical": {k: len(fits[k]["nonphysical_bodies"]) for k in fits},
                "replay_held_out": rep["online"]["residual_rms"]["held_out"],
                "replay_nonphysical_samples": rep["online"]["nonphysical_samples"],
            }
    return out


def format_identification(info: dict) -> list[str]:
    """The report's lines for :func:`identification_benchmark`."""
    t = info["targets"]
    lines = ["", "identification (whole commands, fresh processes; panda-gaz):"]
    for key, v in info.items():
        if key == "targets":
            continue
        what = ("simulated log (20 s, 19-bit encoder, 0.05 N m torque noise, jittered)" if key == "simulated"
                else "the real Panda log of Gaz et al.")
        ok = v["identify_s"] <= t["identify_20000_samples_s"] if v["samples"] >= 20000 else None
        lines.append(f"  {what}: {v['samples']} samples ({v['filtered_samples']} after filtering); identify "
                     f"{v['identify_s']:.1f} s"
                     + ("" if ok is None else f" (target {t['identify_20000_samples_s']:.0f} s on 20,000 samples: "
                                              f"{'met' if ok else 'NOT MET'})")
                     + f", replay {v['replay_s']:.1f} s (load {v['load_1min']:.2f})")
        h = v["held_out"]
        ratio = [a / b for a, b in zip(v["replay_held_out"], h["consistent"])]
        fmt = lambda xs: " ".join(f"{x:.3f}" for x in xs)  # noqa: E731
        met = "met" if max(ratio) <= t["replay_over_batch"] else "NOT MET"
        lines += [f"    held-out residual RMS per joint (N m): robot's own {fmt(h['urdf'])}",
                  f"      unconstrained {fmt(h['unconstrained'])} ({v['nonphysical']['unconstrained']} bodies "
                  f"non-physical)",
                  f"      consistent    {fmt(h['consistent'])} ({v['nonphysical']['consistent']} non-physical)",
                  f"      replay        {fmt(v['replay_held_out'])} (x{max(ratio):.2f} of the consistent fit at worst"
                  + (f"; target x{t['replay_over_batch']:g}: {met}" if key == "gaz" else "")
                  + f"; {v['replay_nonphysical_samples']} non-physical samples)"]
    return lines
