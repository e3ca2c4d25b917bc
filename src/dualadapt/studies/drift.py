"""The long-horizon drift study, run by ``dualadapt study drift`` (not by the default tests):
the dual adaptive controller on the paper's arm under sensor noise for a long time
(300 s by default), with the paper's plain laws against each safeguard -- sigma-modification,
a dead zone, projection -- and all of them together.  Under noise the plain gradient laws keep
integrating ``Y^T s`` driven by noise, and nothing pulls the estimates back: they drift.  The
study writes, for each noise level, the estimates over time, the tracking error in 10 s windows,
and a table (``drift.csv``, ``drift.md``) of the final and largest estimates and the late
tracking error.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..controllers import DEFAULT_GAINS, Safeguards, dual_adaptive
from ..friction import ViscousCoulomb
from ..models import TwoLinkArm
from ..plant import Plant
from ..plant_parts import Actuator
from ..report.output import staged_folder
from ..sensors import Sensor
from ..simulate import simulate
from ..trajectories import Sinusoid

__all__ = ["DriftCase", "drift_cases", "run_drift_study"]

#: (q noise rad, dq noise rad/s): none (the reference), a good encoder with a differentiated velocity, a poor one
NOISE_LEVELS = ((0.0, 0.0), (1e-3, 1e-2), (3e-3, 3e-2))


@dataclass(frozen=True)
class DriftCase:
    name: str
    safeguards: Safeguards


def drift_cases(arm: TwoLinkArm, q_noise: float, dq_noise: float) -> list[DriftCase]:
    """The variants compared; the dead zone is three standard deviations of the noise in ``s``."""
    lam = float(DEFAULT_GAINS.lam)
    dz = 3.0 * float(np.hypot(dq_noise, lam * q_noise)) or 0.01
    box = (0.5 * arm.params - 0.5, 1.5 * arm.params + 0.5)
    return [
        DriftCase("plain", Safeguards()),
        DriftCase("sigma", Safeguards(sigma=0.05, fuzzy_sigma=0.05)),
        DriftCase("dead_zone", Safeguards(dead_zone=dz, fuzzy_dead_zone=dz)),
        DriftCase("projection", Safeguards(bounds=box)),
        DriftCase("all", Safeguards(sigma=0.05, fuzzy_sigma=0.05, dead_zone=dz, fuzzy_dead_zone=dz, bounds=box)),
    ]


def _window_rms(t, e, width):
    edges = np.arange(0.0, t[-1] + 1e-9, width)
    mids, vals = [], []
    for a, b in zip(edges[:-1], edges[1:]):
        sel = (t >= a) & (t < b)
        mids.append(0.5 * (a + b))
        vals.append(np.sqrt(np.mean(e[sel] ** 2, axis=0)))
    return np.array(mids), np.array(vals)


def run_drift_study(out, *, t_final: float = 300.0, seed: int = 3, overwrite: bool = False,
                    progress=None) -> list[dict]:
    """Run the study and write ``out`` (all or nothing, like a run folder); returns the table rows."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    arm = TwoLinkArm.paper()
    plant = Plant(arm, ViscousCoulomb(0.5, 0.2, n=2), actuator=Actuator(200.0))
    nominal = arm.with_params(0.7 * arm.params)
    ref = Sinusoid(2)
    rows = []
    with staged_folder(out, overwrite=overwrite) as tmp:
        for level, (qn, dqn) in enumerate(NOISE_LEVELS):
            cases = drift_cases(arm, qn, dqn)
            fig, axes = plt.subplots(len(arm.params) + 1, 1, figsize=(8, 11), sharex=True)
            fig.suptitle(f"estimate drift under noise (q {qn:g} rad, dq {dqn:g} rad/s), {t_final:g} s at 1 kHz")
            for ci, case in enumerate(cases):
                c = dual_adaptive(nominal, safeguards=case.safeguards, name=case.name)
                r = simulate(plant, c, ref, t_final=t_final, q0=[0.5, 0.5], control_period=1e-3,
                             sensor=Sensor(q_noise=qn, dq_noise=dqn, seed=seed))
                if progress:
                    progress(f"noise {level + 1}/{len(NOISE_LEVELS)}: {case.name}")
                late = r.t >= t_final - 50.0
                k = slice(None, None, 100)
                for j, name in enumerate(arm.param_names):
                    axes[j].plot(r.t[k], r.a_hat[k, j], lw=1.0, color=f"C{ci}", label=case.name)
                    if ci == 0:
                        axes[j].axhline(arm.params[j], color="k", ls="--", lw=0.8, label="true")
                    axes[j].set_ylabel(f"{name}^")
                mids, win = _window_rms(r.t, r.e, 10.0)
                axes[-1].semilogy(mids, win.max(axis=1), "o-", ms=3, lw=1.0, color=f"C{ci}", label=case.name)
                rows.append({
                    "q_noise": qn, "dq_noise": dqn, "variant": case.name, "status": r.status.value,
                    **{f"a_hat_{n}": float(v) for n, v in zip(arm.param_names, r.a_hat[-1])},
                    "max_abs_a_hat": float(np.abs(r.a_hat).max()),
                    "max_abs_a_hat_last_half": float(np.abs(r.a_hat[r.t >= t_final / 2]).max()),
                    "max_abs_theta": float(np.abs(r.theta).max()),
                    "param_error_final": float(np.linalg.norm(r.a_hat[-1] - arm.params)),
                    "rms_e1_last_50s": float(np.sqrt(np.mean(r.e[late, 0] ** 2))),
                    "rms_e2_last_50s": float(np.sqrt(np.mean(r.e[late, 1] ** 2))),
                })
            axes[-1].set_ylabel("RMS e, 10 s windows\n(worse joint) [rad]")
            axes[-1].set_xlabel("t [s]")
            for ax in axes:
                ax.grid(alpha=0.3)
            axes[0].legend(fontsize=7, ncol=3, loc="upper right")
            fig.tight_layout()
            for ext in ("png", "svg"):
                fig.savefig(tmp / f"drift-noise{level + 1}.{ext}", dpi=100)
            plt.close(fig)
        with open(tmp / "drift.csv", "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
        (tmp / "drift.md").write_text(format_table(rows, t_final))
    return rows


def format_table(rows: list[dict], t_final: float) -> str:
    head = ("| noise q / dq | variant | a^(T) | max abs a^ (2nd half) | max abs Theta | abs(a^(T) - a) "
            "| RMS e, last 50 s (j1, j2) |\n|---|---|---|---|---|---|---|\n")
    lines = []
    for r in rows:
        a = ", ".join(f"{r[k]:.2f}" for k in r if k.startswith("a_hat_"))
        lines.append(f"| {r['q_noise']:g} / {r['dq_noise']:g} | {r['variant']} | {a} | "
                     f"{r['max_abs_a_hat_last_half']:.2f} | {r['max_abs_theta']:.2f} | {r['param_error_final']:.2f} | "
                     f"{r['rms_e1_last_50s']:.2e}, {r['rms_e2_last_50s']:.2e} |")
    return (f"Drift study, {t_final:g} s, dual adaptive controller at 1 kHz, true a = [6.73, 3.4, 3, 0]\n\n"
            + head + "\n".join(lines) + "\n")
