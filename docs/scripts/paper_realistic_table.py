"""Regenerate the README's `paper-realistic` table: each controller's second-half RMS tracking
error per joint, over the sensor-noise seeds 0-9.  Where the outcome depends on the seed (the
plain dual law winds up under saturation, and where it ends up is chaotic) the table gives the
range; elsewhere one value, which every seed gives to three digits.

    python docs/scripts/paper_realistic_table.py        # prints the markdown table
"""

from __future__ import annotations

import numpy as np

from dualadapt.config import load_scenario
from dualadapt.metrics import compute_metrics

SEEDS = range(10)
LABELS = {"dual": "dual (anti-windup)", "dual_no_aw": "dual, plain law", "slotine_li": "slotine_li (anti-windup)",
          "fuzzy": "fuzzy (anti-windup)", "ctc": "ctc"}


def errors() -> dict[str, np.ndarray]:
    """``{controller: (seeds, joints)}`` second-half RMS errors."""
    out: dict[str, list] = {}
    for seed in SEEDS:
        sc, _ = load_scenario("paper-realistic", sets=[f"sensor.seed={seed}"])
        for c in sc.controllers:
            m = compute_metrics(sc.simulate(c.name))
            out.setdefault(c.name, []).append([j.rms_error_second_half for j in m.joints])
    return {k: np.array(v) for k, v in out.items()}


def cell(values: np.ndarray) -> str:
    """One value where the seeds agree to 1 %, else the range."""
    lo, hi = float(values.min()), float(values.max())
    if hi - lo <= 0.01 * hi:
        return f"{np.median(values):.2g}"
    return f"{lo:.3g} to {hi:.3g}"


def main() -> None:
    print(f"| controller | RMS e, 2nd half (j1, j2) [rad], sensor seeds {SEEDS.start}-{SEEDS.stop - 1} |")
    print("|---|---|")
    for name, e in errors().items():
        print(f"| {LABELS.get(name, name)} | {', '.join(cell(e[:, j]) for j in range(e.shape[1]))} |")


if __name__ == "__main__":
    main()
