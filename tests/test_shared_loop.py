"""Several controllers in one compiled loop: each run gives, to the bit, the numbers of its
controller's own loop; the controllers are split evenly between the workers; a bound
template's own kernels hold inside it."""

from __future__ import annotations

import numpy as np
import pytest

import dualadapt as da
from conftest import PythonTwoLink
from dualadapt._jit import bound_template, higher_order, instantiate, unbound
from dualadapt.config import load_scenario
from dualadapt.shared_loop import loop_groups
from dualadapt.simulate import simulate

_SERIES = ("t", "q", "dq", "q_d", "dq_d", "ddq_d", "tau", "s", "friction_estimate", "friction")


def _assert_same_run(a, b):
    assert a.status == b.status and a.diverged_at == b.diverged_at
    for name in _SERIES:
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert a.states.keys() == b.states.keys()
    for name in a.states:
        assert np.array_equal(a.states[name], b.states[name]), name
    assert (a.step_metrics is None) == (b.step_metrics is None)
    if a.step_metrics is not None:
        for x, y in zip(a.step_metrics, b.step_metrics):
            assert np.array_equal(x, y)


@pytest.mark.parametrize("name", ["paper", "paper-realistic"])
def test_a_shared_loop_gives_every_controller_the_numbers_of_its_own_loop(name):
    """The continuous loop (paper) and the sampled one with noise, saturation, anti-windup and a
    payload change (paper-realistic): all controllers in one loop against each in its own."""
    sc, _ = load_scenario(name, [])
    shared = sc.run(workers=1)  # (one worker: one loop for all)
    assert list(shared) == [c.name for c in sc.controllers]
    for c in sc.controllers:
        _assert_same_run(shared[c.name], sc.simulate(c))
    assert sc.run(workers=1, share_loops=False).keys() == shared.keys()


def test_the_shared_loop_runs_as_python_for_models_that_are_not_compiled():
    sc, _ = load_scenario("paper", ["t_final=0.02"])
    model = PythonTwoLink(sc.controllers[0].model)
    dual = da.dual_adaptive(model)
    ctc = da.computed_torque(model)
    alone = simulate(sc.plant, dual, sc.reference, t_final=0.02, q0=sc.q0)
    _assert_same_run(simulate(sc.plant, dual, sc.reference, t_final=0.02, q0=sc.q0, loop_with=(ctc, dual)), alone)
    # the controller that runs joins the loop where it is not among loop_with
    _assert_same_run(simulate(sc.plant, dual, sc.reference, t_final=0.02, q0=sc.q0, loop_with=(ctc,)), alone)


def test_controllers_of_other_joint_counts_cannot_share_a_loop():
    sc, _ = load_scenario("paper", ["t_final=0.01"])
    three = da.TwoLinkArm.paper()  # (a model of another size would do; a fake one suffices here)

    class Wider:
        n_joints = 3
        model = three

    with pytest.raises(ValueError, match="same number of joints, got \\[2, 3\\]"):
        sc.simulate("dual", loop_with=(sc.controller("ctc"), Wider()))


class _Weighted:
    def __init__(self, name, terms):
        self.name, self.terms = name, (None,) * terms


def test_groups_balance_the_terms_between_the_workers_and_keep_the_order():
    dual, fuzzy, sl, ctc = (_Weighted("dual", 4), _Weighted("fuzzy", 4), _Weighted("slotine_li", 2),
                            _Weighted("ctc", 1))
    names = lambda groups: [[c.name for c in g] for g in groups]  # noqa: E731
    assert names(loop_groups([dual, fuzzy, sl, ctc], 2)) == [["dual", "slotine_li"], ["fuzzy", "ctc"]]
    assert names(loop_groups([ctc, dual, sl, fuzzy], 2)) == [["dual", "slotine_li"], ["ctc", "fuzzy"]]
    assert names(loop_groups([dual, fuzzy, sl, ctc], 1)) == [["dual", "fuzzy", "slotine_li", "ctc"]]
    assert names(loop_groups([dual, ctc], 8)) == [["dual"], ["ctc"]]  # (never an empty group)
    assert names(loop_groups([dual], 0)) == [["dual"]]


# a template calling a template, each reading a bound name
_X = unbound("X")
_Y = unbound("Y")


@higher_order
def _inner():
    return _Y


@higher_order
def _outer():
    return _X, _inner()


def test_a_bound_templates_own_kernels_hold_inside_it_over_the_callers():
    plain = instantiate(_outer, (("_X", 1), ("_Y", 2)), False)
    assert plain() == (1, 2)
    mine = bound_template(_outer, _X=10, _Y=20)
    assert instantiate(mine, (("_X", 1), ("_Y", 2)), False)() == (10, 20)  # (its own, in _inner too)
    assert instantiate(bound_template(_outer, _Y=20), (("_X", 1), ("_Y", 2)), False)() == (1, 20)
