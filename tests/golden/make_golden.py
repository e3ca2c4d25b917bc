"""Write the golden metrics of every built-in scenario (``tests/golden/<scenario>.json``).

The files hold, for each controller of the scenario: its status, every metric of every joint,
the final parameter estimates (or the fixed model) and the final fuzzy weights, at full
precision.  They were written by the commit named in each file: the first three before the
control law was opened up into terms that own their kernels, the MuJoCo scenarios' by the commit
that added them; ``tests/test_golden.py`` checks that every later version reproduces them to
1e-12 relative.  Run from the repository root::

    python tests/golden/make_golden.py            # all built-in scenarios
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from dualadapt.config import SCENARIOS, load_scenario
from dualadapt.metrics import compute_metrics

HERE = Path(__file__).resolve().parent


def golden(name: str) -> dict:
    sc, _ = load_scenario(name)
    out = {}
    for c in sc.controllers:
        r = sc.simulate(c.name)
        m = compute_metrics(r)
        out[c.name] = {
            "status": m.status,
            "joints": [j.__dict__ for j in m.joints],
            "final_params": m.final_params,
            "theta_final": r.states["theta"][-1].tolist() if "theta" in r.states else [],
        }
    return out


def main(names) -> None:
    commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, check=True).stdout.strip()
    for name in names:
        doc = {"scenario": name, "commit": commit, "controllers": golden(name)}
        (HERE / f"{name}.json").write_text(json.dumps(doc, indent=1) + "\n")
        print(f"wrote {HERE / f'{name}.json'}")


if __name__ == "__main__":
    main(sys.argv[1:] or list(SCENARIOS))
