"""The benchmark command runs its baselines and reports the same answer for each (no timing
assertions: the figures are printed, not tested)."""

from __future__ import annotations

import json

import numpy as np

from dualadapt.bench import format_report, run_benchmarks


def test_benchmark_baselines_agree_on_the_answer():
    data = run_benchmarks(repeat=1, numpy_seconds=20.0 / 400, cold=False, dynamics_states=20, realtime_seconds=0.2,
                          identification=False)
    rows = {(r["name"], r["controller"]): r for r in data["rows"]}
    assert set(rows) >= {("compiled", c) for c in ("dual", "slotine_li", "fuzzy", "ctc")}
    compiled = rows[("compiled", "dual")]["rms_error_second_half"]
    # solve_ivp at rtol 1e-8 and fixed-step RK4 at 1 ms integrate the same closed loop
    np.testing.assert_allclose(rows[("solve_ivp", "dual")]["rms_error_second_half"], compiled, rtol=1e-3)
    # the hand-written calibration loop is the same computed-torque closed loop
    np.testing.assert_allclose(rows[("reference", "ctc")]["rms_error_second_half"],
                               rows[("compiled", "ctc")]["rms_error_second_half"], rtol=1e-9)
    assert data["reference"]["max_rel_error_vs_compiled_ctc"] < 1e-9
    assert rows[("compiled", "dual")]["ratio_to_baseline"] == 1.0
    assert all(r["seconds"] > 0 for r in data["rows"])
    text = format_report(data)
    assert "numpy-loop" in text and "solve_ivp" in text and "targets" in text
    assert "calibration loop" in text and "warm dual target scaled" in text
    # the fused dual loop is the same dual closed loop
    assert data["fused_dual"]["max_abs_state_difference"] < 1e-9
    np.testing.assert_allclose(rows[("fused", "dual")]["rms_error_second_half"], compiled, rtol=1e-9)
    assert "fused dual loop" in text
    mj = data["mujoco"]
    if mj is not None:  # (the mujoco extra): both scenarios beside MuJoCo stepping alone, every run ok
        assert set(mj) == {"paper-mujoco", "panda-mujoco"} or set(mj) == {"paper-mujoco"}
        for v in mj.values():
            assert v["stepping_s"] > 0 and all(r["status"] == "OK" and r["seconds"] > 0 for r in v["runs"].values())
        native = mj["paper-mujoco"]["native_friction"]
        assert set(native) == {"dual", "slotine_li", "fuzzy", "ctc"}
        assert all(abs(c) < 0.03 for r in native.values() for c in r["rms_error_change"] + r["rms_torque_change"])
        assert "MuJoCo as the plant" in text and "controller's share" in text
    if ("panda", "dual") in rows:  # (the robots extra): both dynamics paths, the same run, the same answer
        for ctl in ("dual", "ctc"):
            np.testing.assert_allclose(rows[("panda", ctl)]["rms_error_second_half"],
                                       rows[("panda-callbacks", ctl)]["rms_error_second_half"], rtol=1e-9)
        su = data["step_api_us"]
        assert su["panda_dual"] > 0 and su["panda_dual_callbacks"] > 0 and su["panda_law"] > 0
        assert set(data["dynamics_check"]) == {"panda", "ur5", "talos_arm", "z1"}
        for v in data["dynamics_check"].values():
            assert v["states"] == 20 and max(v["worst"].values()) <= 1e-12
        assert "compiled rigid-body dynamics against Pinocchio" in text and "panda 20 s run, dual" in text
        gs = data["geometry_step_us"]  # the step of each adaptive law, the natural law's extra cost beside it
        assert set(gs["us"]) == {"slotine_li_euclidean", "slotine_li_natural", "slotine_li_log_cholesky",
                                 "composite_ls_euclidean", "composite_ls_log_cholesky"}
        assert all(v > 0 for v in gs["us"].values()) and "natural law over the Euclidean gradient law" in text
    rt = data["realtime"]  # the harness's runs: every cycle, nothing allocated
    assert "two_link_dual" in rt and all(v["cycles"] == 200 and v["status"] == 0 and v["allocations_per_step"] == 0
                                         and v["p50_us"] <= v["max_us"] for v in rt.values())
    assert set(rt) <= {"two_link_dual", "panda_dual"} and "real-time harness" in text
    assert "long commands" not in text  # (only with studies=True: a few minutes)
    data["studies"] = {"learning_empty_cache_s": 95.2, "learning_warm_cache_s": 47.9, "tune_200_trials_s": 31.0}
    text = format_report(data)
    from dualadapt.learning.study import CASES, CONTROLLERS

    assert (f"study learning ({len(CASES) * len(CONTROLLERS)} runs of 20 s): 95 s with an empty compilation cache, "
            "48 s with it filled "
            "(target: 120 s)") in text
    assert "tune paper --controller dual --trials 200: 31 s (target: 60 s)" in text


def test_numpy_loop_baseline_is_the_same_closed_loop():
    """The plain loop over the public API reproduces the simulator's error to round-off."""
    import dualadapt as da
    from dualadapt.bench.run import _numpy_loop, _second_half_rms

    sc = da.paper_scenario(controllers=("dual",), t_final=0.2)
    res = sc.simulate("dual")
    np.testing.assert_allclose(_numpy_loop(sc, "dual", 0.2), _second_half_rms(res.t, res.e), rtol=1e-9)


def test_reference_loop_is_the_simulators_computed_torque_loop():
    """The calibration loop integrates the same closed loop as ``simulate`` (to round-off), and
    refuses a scenario it does not cover instead of timing a different one."""
    import pytest

    import dualadapt as da
    from dualadapt.bench import reference as br

    sc = da.paper_scenario(controllers=("ctc",), t_final=2.0)
    q = br.reference_ctc_loop(*br.reference_arguments(sc))
    res = sc.simulate("ctc")
    assert q.shape == res.q.shape
    np.testing.assert_allclose(q, res.q, rtol=0, atol=1e-12)
    import dataclasses

    two_terms = da.SumOfSines(amplitudes=[[1, 1], [1, 1]], frequencies=[[1, 1], [1, 1]],
                              phases=[[0, 0], [0, 0]], offset=[0, 0])  # q_d = 2 sin t: not covered
    for bad, name in ((da.paper_scenario(controllers=("ctc",), coriolis_form="printed"), "ctc"),
                      (dataclasses.replace(sc, reference=two_terms), "ctc"),
                      (da.paper_scenario(controllers=("dual",)), "dual")):
        with pytest.raises(ValueError, match="paper's scenario only"):
            br.reference_arguments(bad, name)


def test_fused_dual_loop_is_the_simulators_dual_loop():
    """The hand-written dual loop records what the simulator records (its 32 numbers a step), to
    round-off, and refuses a dual controller it does not cover."""
    import pytest

    import dualadapt as da
    from dualadapt.bench import reference as br

    sc = da.paper_scenario(controllers=("dual",), t_final=2.0)
    rec = br.reference_dual_loop(*br.reference_dual_arguments(sc))
    res = sc.simulate("dual")
    assert rec.shape == (res.t.shape[0], 32)
    recorded = np.column_stack([res.q, res.dq, res.a_hat, res.theta.reshape(res.t.shape[0], -1), res.q_d, res.dq_d,
                                res.ddq_d, res.tau, res.s, res.friction_estimate, res.friction])
    np.testing.assert_allclose(rec, recorded, rtol=0, atol=1e-10)
    import dataclasses

    leaky = da.dual_adaptive(sc.controller("dual").model, safeguards=da.Safeguards(sigma=0.1))
    with pytest.raises(ValueError, match="paper's dual controller"):
        br.reference_dual_arguments(dataclasses.replace(sc, controllers=(leaky,)))


def test_a_checkout_to_compare_with_is_checked_before_any_timing(tmp_path):
    import pytest

    from dualadapt import bench

    with pytest.raises(ValueError, match="not a dualadapt checkout.*git worktree add"):
        bench.check_checkout(tmp_path)
    from pathlib import Path

    root = Path(bench.__file__).resolve().parents[3]  # (src/dualadapt/bench/__init__.py)
    assert bench.check_checkout(root) == root
    ab = {"this": "abc new", "baseline": "def old", "rounds": 2,
          "rows": {"warm_dual": {"baseline": 0.040, "this": 0.030, "ratio": 0.75},
                   "cold_run_paper": {"baseline": 25.0, "this": 30.0, "ratio": 1.2}}}
    text = bench.format_comparison(ab)
    assert "warm paper run, dual" in text and "40.00 ms" in text and "0.750x" in text
    assert "cold `dualadapt run paper`" in text and "1.200x" in text


def test_bench_json_is_written_whole_or_not_at_all(tmp_path, monkeypatch):
    """A path that cannot take the file is refused before any timing; a write that fails
    part-way leaves the previous file as it was and no temporary file."""
    from pathlib import Path

    import pytest

    from dualadapt import bench

    with pytest.raises(ValueError, match="does not exist"):
        bench.check_json_path(tmp_path / "missing" / "b.json")
    with pytest.raises(ValueError, match="is a folder"):
        bench.check_json_path(tmp_path)
    out = tmp_path / "b.json"
    out.write_text('{"previous": true}')
    real_write = Path.write_text

    def fails_half_way(self, text, *args, **kwargs):
        real_write(self, text[:5], *args, **kwargs)
        raise OSError("disk full")

    monkeypatch.setattr(Path, "write_text", fails_half_way)
    with pytest.raises(OSError, match="disk full"):
        bench.write_json({"figures": [1.0, 2.0]}, out)
    monkeypatch.undo()
    assert out.read_text() == '{"previous": true}'
    assert [p.name for p in tmp_path.iterdir()] == ["b.json"]
    bench.write_json({"figures": [1.0, 2.0]}, out)
    assert json.loads(out.read_text()) == {"figures": [1.0, 2.0]}
