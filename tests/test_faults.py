"""Fault injection: what a user can get wrong is refused with a message that names it (class 7 of
docs/reliability.md: physics validation), never run as if it were right."""

from __future__ import annotations

import copy
import re

import numpy as np
import pytest
from click.testing import CliRunner

import dualadapt as da
from dualadapt.cli import main
from dualadapt.config import ScenarioError, build, validate
from dualadapt.config.builtin import PAPER_DOCUMENT
from dualadapt.realtime import MeasurementError


def invoke(*args):
    return CliRunner().invoke(main, list(args), catch_exceptions=False)


@pytest.mark.parametrize("key, value, match", [
    ("m1", -1.0, "m1 must be > 0 (a mass or a link length)"),
    ("me", 0.0, "me must be > 0"),
    ("l1", -0.5, "l1 must be > 0"),
    ("I1", -0.01, "I1 must be >= 0 (an inertia or a distance)"),
    ("Ie", -1.0, "Ie must be >= 0"),
    ("lce", -1.0, "lce must be >= 0"),
])
def test_a_body_no_rigid_body_has_is_refused(key, value, match):
    phys = dict(m1=1.0, l1=1.0, lc1=0.5, I1=1 / 12, me=3.0, lce=1.0, Ie=0.4)
    phys[key] = value
    with pytest.raises(ValueError, match=re.escape(match)):
        da.TwoLinkArm.from_physical(**phys)
    # and from the command line: exit 2, nothing run
    r = invoke("validate", "paper", "--set", f"robot.physical.{key}={value}")
    assert r.exit_code == 2 and match in r.output


def test_duplicate_fuzzy_centres_are_refused():
    with pytest.raises(ValueError, match=re.escape("joint 1 has the centre 0.5 twice")):
        da.FuzzyBasis.uniform(2, [-0.5, 0.5, 0.5], 0.2)
    doc = copy.deepcopy(PAPER_DOCUMENT)
    doc["controllers"] = [{"name": "dual", "kind": "dual", "model_scale": 0.7,
                           "fuzzy": {"centres": [0.0, 0.0, 1.0], "width": 0.3}}]
    with pytest.raises(ScenarioError, match="has the centre 0 twice"):
        build(validate(doc))


def test_an_event_after_the_horizon_is_said_not_to_happen():
    r = invoke("validate", "paper-realistic", "--set", "t_final=2")
    assert r.exit_code == 0
    assert "note: the event at t = 10 s is after T = 2 s and never happens in this run" in r.output
    from dualadapt.config import load_scenario

    sc, _ = load_scenario("paper-realistic", ["t_final=2"])
    assert "after T = 2 s: never reached in this run" in sc.describe()


def test_a_step_api_time_that_goes_back_is_refused_and_reset_starts_over():
    arm = da.TwoLinkArm.paper()
    rt = da.RealTimeController(da.slotine_li(arm.with_params(0.7 * arm.params)), 1e-3, reference=da.Sinusoid(2))
    st = rt.initial_state()
    out = rt.step(0.002, [0.5, 0.5], [0.0, 0.0], st)
    rt.step(0.002, [0.5, 0.5], [0.0, 0.0], out.state)  # (the same time again is allowed: a repeated sample)
    with pytest.raises(MeasurementError, match=re.escape("t = 0.001 s goes back in time: the previous step was at "
                                                         "t = 0.002 s")):
        rt.step(0.001, [0.5, 0.5], [0.0, 0.0], out.state)
    rt.reset()
    assert np.all(np.isfinite(rt.step(0.0, [0.5, 0.5], [0.0, 0.0], st).tau))


# -- class 1: writing only where asked -----------------------------------------------------------
def test_a_scenario_name_never_writes_outside_results(tmp_path, monkeypatch):
    from dualadapt.output import default_folder, safe_folder_name

    assert safe_folder_name("../../x") == "_.._x"
    assert safe_folder_name("a/b") == "a_b"
    assert safe_folder_name("...") == "scenario"
    assert default_folder("tune", "../evil", "dual").parent.name == "results"
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    invoke("show", "paper").output  # (the resolved paper scenario, renamed below)
    text = invoke("show", "paper", "--set", "t_final=0.2").output.replace('name = "paper"', 'name = "../../x"', 1)
    (work / "evil.toml").write_text(text)
    r = invoke("run", "evil.toml", "--no-figures", "-q", "--controllers", "ctc")
    assert r.exit_code == 0, r.output
    made = [p for p in (work / "results").iterdir()]
    assert len(made) == 1 and made[0].name.startswith("_.._x-")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["work"]  # nothing beside the work folder


def test_a_study_does_not_write_into_a_folder_it_did_not_make(tmp_path):
    run = tmp_path / "run"
    r = invoke("run", "paper", "--set", "t_final=0.2", "--controllers", "ctc", "--no-figures", "-q", "--out", str(run))
    assert r.exit_code == 0
    before = {p.name: p.stat().st_mtime_ns for p in run.iterdir()}
    r = invoke("montecarlo", "paper", "--n", "1", "--set", "t_final=0.2", "--controllers", "ctc", "--out", str(run))
    assert r.exit_code == 2 and "holds no study" in r.output
    assert {p.name: p.stat().st_mtime_ns for p in run.iterdir()} == before  # untouched
