"""Every built-in scenario reproduces the golden metrics and final estimates
(``tests/golden/<scenario>.json``, written by the commit named in each file with
``tests/golden/make_golden.py``) to 1e-12 relative."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from dualadapt.config import SCENARIOS, load_scenario
from dualadapt.metrics import compute_metrics

GOLDEN = Path(__file__).resolve().parent / "golden"
RTOL = 1e-12


def _close(a, b) -> bool:
    if a is None or b is None:
        return a is None and b is None
    return math.isclose(a, b, rel_tol=RTOL, abs_tol=1e-300)


@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_builtin_scenario_reproduces_its_golden_file(name):
    path = GOLDEN / f"{name}.json"
    assert path.exists(), f"no golden file for built-in scenario {name!r}"
    if name == "panda":
        pytest.importorskip("pinocchio")
    golden = json.loads(path.read_text())
    sc, _ = load_scenario(name)
    assert [c.name for c in sc.controllers] == list(golden["controllers"])
    for c in sc.controllers:
        want = golden["controllers"][c.name]
        r = sc.simulate(c.name)
        m = compute_metrics(r)
        assert m.status == want["status"], c.name
        for j, (got, exp) in enumerate(zip(m.joints, want["joints"])):
            for key, value in exp.items():
                assert _close(getattr(got, key), value), (c.name, j + 1, key, getattr(got, key), value)
        assert m.final_params.keys() == want["final_params"].keys()
        for key, value in want["final_params"].items():
            assert _close(m.final_params[key], value), (c.name, key, m.final_params[key], value)
        theta = np.asarray(want["theta_final"], dtype=float)
        if theta.size:
            np.testing.assert_allclose(r.theta[-1], theta, rtol=RTOL, atol=0, err_msg=c.name)
