"""The benchmark command runs its baselines and reports the same answer for each (no timing
assertions: the figures are printed, not tested)."""

from __future__ import annotations

import numpy as np

from dualadapt.bench import format_report, run_benchmarks


def test_benchmark_baselines_agree_on_the_answer():
    data = run_benchmarks(repeat=1, numpy_seconds=20.0 / 400, cold=False)
    rows = {(r["name"], r["controller"]): r for r in data["rows"]}
    assert set(rows) >= {("compiled", c) for c in ("dual", "slotine_li", "fuzzy", "ctc")}
    compiled = rows[("compiled", "dual")]["rms_error_second_half"]
    # solve_ivp at rtol 1e-8 and fixed-step RK4 at 1 ms integrate the same closed loop
    np.testing.assert_allclose(rows[("solve_ivp", "dual")]["rms_error_second_half"], compiled, rtol=1e-3)
    assert rows[("compiled", "dual")]["ratio_to_baseline"] == 1.0
    assert all(r["seconds"] > 0 for r in data["rows"])
    text = format_report(data)
    assert "numpy-loop" in text and "solve_ivp" in text and "targets" in text


def test_numpy_loop_baseline_is_the_same_closed_loop():
    """The plain loop over the public API reproduces the simulator's error to round-off."""
    import dualadapt as da
    from dualadapt.bench import _numpy_loop, _second_half_rms

    sc = da.paper_scenario(controllers=("dual",), t_final=0.2)
    res = sc.simulate("dual")
    np.testing.assert_allclose(_numpy_loop(sc, "dual", 0.2), _second_half_rms(res.t, res.e), rtol=1e-9)
