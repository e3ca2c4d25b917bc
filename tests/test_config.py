"""Scenario files: the loader rejects every malformed document with a ScenarioError (never a
crash), and every valid mutation builds a scenario."""

from __future__ import annotations

import copy
import math
import re

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dualadapt.config import PAPER_DOCUMENT, ScenarioError, apply_set, build, dumps, resolve, validate
from dualadapt.controllers import ModelCompensation

values = st.recursive(
    st.none() | st.booleans() | st.integers(-10**6, 10**6) | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner, max_size=3),
    max_leaves=8,
)


def _paths(doc, prefix=()):
    if isinstance(doc, dict):
        for k, v in doc.items():
            yield prefix + (k,)
            yield from _paths(v, prefix + (k,))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            yield prefix + (i,)
            yield from _paths(v, prefix + (i,))


from dualadapt.config import SCENARIOS  # noqa: E402

REALISTIC = SCENARIOS["paper-realistic"][1]
PATHS = [("paper", p) for p in _paths(PAPER_DOCUMENT)] + [("realistic", p) for p in _paths(REALISTIC)]


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(st.sampled_from(PATHS), values, st.booleans()), min_size=1, max_size=3))
def test_mutated_documents_only_raise_scenario_errors(mutations):
    docs = {"paper": copy.deepcopy(PAPER_DOCUMENT), "realistic": copy.deepcopy(REALISTIC)}
    doc = docs[mutations[0][0][0]]
    for (which, path), value, delete in mutations:
        if which != mutations[0][0][0]:
            continue
        node = doc
        try:
            for p in path[:-1]:
                node = node[p]
            if delete and isinstance(node, dict):
                node.pop(path[-1], None)
            else:
                node[path[-1]] = value
        except (KeyError, IndexError, TypeError):
            continue
    try:
        sc = build(validate(doc))
    except ScenarioError as exc:
        assert str(exc)  # a message, naming what is wrong
        return
    assert math.isfinite(sc.t_final) and sc.t_final > 0


def test_resolved_document_round_trips_through_toml():
    import tomllib

    doc = resolve(validate(PAPER_DOCUMENT))
    again = resolve(validate(tomllib.loads(dumps(doc))))
    assert again == doc


def test_physical_parameters_are_accepted_and_impossible_ones_rejected():
    doc = copy.deepcopy(PAPER_DOCUMENT)
    doc["robot"] = {"physical": {"m1": 1.0, "l1": 1.0, "lc1": 0.5, "I1": 1 / 12, "me": 3.0, "lce": 1.0, "Ie": 0.4}}
    sc = build(validate(doc))
    assert sc.plant.model.params == pytest.approx([6.7333333, 3.4, 3.0, 0.0])
    doc["robot"]["physical"]["Ie"] = -5.0
    with pytest.raises(ScenarioError, match="robot.physical"):
        build(validate(doc))
    doc["robot"]["params"] = {"alpha": 1.0, "beta": 1.0, "eps": 0.0}
    with pytest.raises(ScenarioError, match="exactly one of robot.params or robot.physical"):
        build(validate(doc))


def test_set_addresses_controllers_by_name_and_index():
    a = apply_set(PAPER_DOCUMENT, "controllers.ctc.gains.kp=36")
    b = apply_set(PAPER_DOCUMENT, "controllers.3.gains.kp=36")
    assert a == b and a["controllers"][3]["gains"]["kp"] == 36
    assert "gains" not in PAPER_DOCUMENT["controllers"][3]  # the original is untouched
    assert apply_set(PAPER_DOCUMENT, "robot.coriolis_form=printed")["robot"]["coriolis_form"] == "printed"


def test_realistic_scenario_builds_every_part():
    from dualadapt.config import SCENARIOS

    sc = build(validate(SCENARIOS["paper-realistic"][1]))
    assert sc.control_period == 1e-3 and sc.sensor.seed == 0
    assert sc.plant.actuator.limits(2).tolist() == [100.0, 100.0]
    (ev,) = sc.plant.events
    assert ev.t == 10.0 and ev.params[0] > sc.plant.model.params[0]
    assert sc.controller("dual").anti_windup and not sc.controller("dual_no_aw").anti_windup
    text = sc.describe()
    assert "sampled every 0.001 s" in text and "event at t = 10 s" in text and "anti-windup" in text


@pytest.mark.parametrize(
    "sets, match",
    [
        (["sensor.q_noise=0.1"], "sensor: needs a sampled-data loop"),
        (["control.period=0.0015"], "control.period: must be a whole number of dt"),
        (["control.period=0.003", "t_final=1"], "whole number of periods"),
        (["actuator.limit=-3"], "actuator.limit"),
        (["controllers.ctc.safeguards.sigma=0.1"], "computed torque does not adapt"),
        (["controllers.fuzzy.safeguards.sigma=0.1"], "fuzzy keeps a fixed model"),
        (["controllers.dual.safeguards.sigma=-1"], "controllers[0].safeguards.sigma"),
        (["controllers.dual.safeguards.lower.alpha=9", "controllers.dual.safeguards.upper.alpha=8"], "lower <= upper"),
        (["controllers.dual.safeguards.lower.mass=9"],
         "controllers[0] (dual).safeguards: lower: ['mass'] are not parameters of the controller's model; "
         "it has alpha"),
    ],
)
def test_sampled_data_sections_are_validated(sets, match):
    from dualadapt.config import load_scenario

    base = ["control.period=0.001"] if not sets[0].startswith(("sensor", "control")) else []
    with pytest.raises(ScenarioError, match=re.escape(match)):
        load_scenario("paper", base + sets)


def test_safeguards_reach_the_controller():
    from dualadapt.config import load_scenario

    sc, doc = load_scenario("paper", ["controllers.dual.safeguards.sigma=0.05",
                                      "controllers.dual.safeguards.upper.beta=4",
                                      "controllers.dual.anti_windup=true"])
    c = sc.controller("dual")
    model = c.lowered_term(c.term(ModelCompensation)).values
    assert model["sigma"] == 0.05 and model["upper"][1] == 4.0 and np.isinf(model["upper"][0])
    assert c.law.z_hi[1] == 4.0 and np.isinf(c.law.z_hi[0])  # the box of a_hat in the controller state
    assert sc.controller("dual").anti_windup
    assert doc["controllers"][0]["safeguards"]["sigma"] == 0.05


@settings(max_examples=150, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 10**6), st.binary(min_size=0, max_size=3)), min_size=1, max_size=4))
def test_mutated_scenario_files_only_raise_scenario_errors(tmp_path_factory, edits):
    """Random byte edits of a real scenario file: the loader parses or rejects, never crashes."""
    from dualadapt.config import load_scenario

    text = bytearray(dumps(resolve(validate(REALISTIC))).encode())
    for pos, data in edits:
        i = pos % (len(text) + 1)
        text[i:i + len(data)] = data
    path = tmp_path_factory.mktemp("mut") / "s.toml"
    path.write_bytes(bytes(text))
    try:
        load_scenario(str(path))
    except ScenarioError as exc:
        assert str(path) in str(exc) or ":" in str(exc)


@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_every_built_in_scenario_survives_show_and_validate(name, tmp_path):
    """`show NAME` prints a file that validates and builds to the same scenario."""
    import tomllib

    from dualadapt.config import load_scenario

    if name == "panda":
        pytest.importorskip("pinocchio", reason="the robots extra is not installed")
    sc, doc = load_scenario(name)
    path = tmp_path / "s.toml"
    path.write_text(dumps(doc))
    sc2, doc2 = load_scenario(str(path))
    assert doc2 == doc == resolve(validate(tomllib.loads(path.read_text())))
    assert [c.name for c in sc2.controllers] == [c.name for c in sc.controllers]


def test_set_model_params_switches_a_controller_from_model_scale():
    """One parameter set by name starts from the model the controller had; the other ways of
    stating the model are dropped, and only that controller changes."""
    from dualadapt.config import load_scenario

    base, _ = load_scenario("paper")
    sc, doc = load_scenario("paper", ["controllers.dual.model_params.alpha=5.0"])
    c = doc["controllers"][0]
    assert "model_scale" not in c and "model_perturbation" not in c
    before = base.controller("dual").model.params
    np.testing.assert_array_equal(sc.controller("dual").model.params, [5.0, *before[1:]])
    assert c["model_params"] == dict(zip(("alpha", "beta", "eps", "eta"), [5.0, *before[1:]]))
    np.testing.assert_array_equal(sc.controller("slotine_li").model.params, base.controller("slotine_li").model.params)
    with pytest.raises(ScenarioError, match=re.escape("model_params: ['mass'] are not parameters of the model")):
        load_scenario("paper", ["controllers.dual.model_params.mass=5.0"])


def test_model_params_by_name_on_a_urdf_robot():
    pytest.importorskip("pinocchio", reason="the robots extra is not installed")
    from dualadapt.config import load_scenario

    base, _ = load_scenario("panda")
    sc, doc = load_scenario("panda", ['controllers.dual.model_params."panda_joint1.m"=3.0'])
    a0, a = base.controller("dual").model.params, sc.controller("dual").model.params
    assert a[0] == 3.0 and np.array_equal(a[1:], a0[1:])  # the perturbed model, one mass changed
    assert "model_perturbation" not in doc["controllers"][0]
    with pytest.raises(ScenarioError, match=re.escape("['panda_link1.m'] are not parameters of the model; it has "
                                                      "panda_joint1.m")):
        load_scenario("panda", ['controllers.dual.model_params."panda_link1.m"=3.0'])


def test_a_preset_written_as_its_terms_runs_the_same():
    """The dual preset and the same four terms listed in a file are one controller."""

    doc = copy.deepcopy(PAPER_DOCUMENT)
    doc["t_final"] = 1.0
    doc["controllers"] = [
        {"name": "dual", "kind": "dual", "model_scale": 0.7},
        {"name": "listed", "lam": 5.0, "model_scale": 0.7,
         "terms": [{"kind": "model_compensation", "gamma": 2.0}, {"kind": "fuzzy_friction", "rate": 20.0},
                   {"kind": "sliding_feedback", "kd": 50.0}, {"kind": "robust_tanh", "w": 0.5, "phi": 0.05}]},
    ]
    sc = build(validate(doc))
    a, b = sc.simulate("dual"), sc.simulate("listed")
    np.testing.assert_array_equal(a.q, b.q)
    np.testing.assert_array_equal(a.theta, b.theta)
    # the resolved document states every term's keys and re-runs to the same numbers
    again = build(validate(resolve(validate(doc))))
    np.testing.assert_array_equal(again.simulate("listed").q, b.q)
    assert [t["kind"] for t in resolve(validate(doc))["controllers"][1]["terms"]] == [
        "model_compensation", "fuzzy_friction", "sliding_feedback", "robust_tanh"]
    # --set reaches a listed term by its kind
    doc2 = apply_set(doc, "controllers.listed.terms.sliding_feedback.kd=80")
    assert doc2["controllers"][1]["terms"][2]["kd"] == 80
    assert "K_D = 80 I" in build(validate(doc2)).controller("listed").describe()


@pytest.mark.parametrize("terms, match", [
    ([{"kind": "friction_feedforward", "friction": {"model": "stribeck", "static": 0.1}}],
     "terms[0] (friction_feedforward): friction.stribeck_velocity: Field required"),
    ([{"kind": "friction_feedforward", "friction": {"model": "x"}}], "friction.model: unknown friction model 'x'"),
    ([{"kind": "friction_feedforward", "friction": "other"}], "give \"plant\" (the plant's own model)"),
    ([{"kind": "sliding_feedback", "kd": -1.0}], "kd (feedback gain K_D) must be positive definite"),
    ([{"kind": "sliding_feedback", "kx": 1.0}], "terms[0].kx: not a key of term 'sliding_feedback' (its keys: kd)"),
    ([{"kind": "nope"}], "terms[0].kind: unknown term kind 'nope'; registered: "),
])
def test_a_bad_term_in_a_file_is_named_with_what_is_allowed(terms, match):
    doc = copy.deepcopy(PAPER_DOCUMENT)
    doc["controllers"] = [{"name": "mine", "model_scale": 0.7, "terms": terms}]
    with pytest.raises(ScenarioError, match=re.escape(match)):
        build(validate(doc))


def test_set_into_the_terms_of_a_preset_says_it_has_none():
    with pytest.raises(ScenarioError, match=re.escape("controller 'dual' has no list of terms (it is the preset "
                                                      "'dual': its gains are under gains)")):
        apply_set(PAPER_DOCUMENT, "controllers.dual.terms.sliding_feedback.kd=1")


def test_an_empty_objectives_list_is_refused_not_read_as_the_defaults():
    from dualadapt.config import ScenarioError, load_document, validate

    doc, _ = load_document("paper")
    doc["tune"] = {"objectives": []}
    with pytest.raises(ScenarioError, match="tune.objectives: List should have at least 1 item"):
        validate(doc)
