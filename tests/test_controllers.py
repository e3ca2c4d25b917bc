"""Every controller on every model: conformance, the law term by term, gain validation."""

from __future__ import annotations

import math

import numpy as np
import pytest

import dualadapt as da
from conftest import MODELS, SKEW_MODELS, make_controllers
from dualadapt.conformance import check_controller, check_model


def test_model_conformance(model):
    check_model(model, skew=model in SKEW_MODELS.values())


def test_controller_conformance(model, controller_name):
    built = make_controllers(model)
    if controller_name in built:  # (else make_controllers checked that it refuses the model)
        check_controller(built[controller_name])


def _law_by_hand(ctrl, model, q, dq, state, q_d, dq_d, ddq_d, gains, basis):
    """The paper's final law and adaptive laws written out with NumPy."""
    lam = gains.lam * np.eye(2)
    e, de = q - q_d, dq - dq_d
    dq_r, ddq_r = dq_d - lam @ e, ddq_d - lam @ de
    s = de + lam @ e
    Y, y0 = model.regressor(q, dq, dq_r, ddq_r)
    xi = [basis(i, dq[i]) for i in range(2)]
    fhat = np.array([state.theta[i] @ xi[i] for i in range(2)])
    tau = Y @ state.a_hat + y0 + fhat - gains.kd * s - gains.w * np.tanh(s / gains.phi)
    gamma = np.asarray(gains.gamma) if np.ndim(gains.gamma) == 2 else gains.gamma * np.eye(Y.shape[1])
    da_ = -gamma @ Y.T @ s
    dth = np.array([-gains.fuzzy_rate * s[i] * xi[i] for i in range(2)])
    return tau, s, fhat, da_, dth


_FULL_GAMMA = np.array([[2.0, 0.3, 0.0, 0.1], [0.3, 1.5, 0.2, 0.0], [0.0, 0.2, 1.0, 0.4], [0.1, 0.0, 0.4, 0.8]])


@pytest.mark.parametrize("gamma", [1.5, _FULL_GAMMA], ids=["diagonal-gamma", "full-gamma"])
@pytest.mark.parametrize("phi", [0.2, 50.0], ids=["tanh-saturating", "tanh-near-linear"])
def test_dual_law_matches_the_paper_term_by_term(gamma, phi):
    """The compiled law (diagonal Gamma takes a p-product path; tanh is the package's own)
    equals the equations written with NumPy."""
    arm = MODELS["eta-nonzero"]
    nominal = arm.with_params(0.7 * arm.params)
    gains = da.Gains(lam=3.0, kd=20.0, gamma=gamma, fuzzy_rate=7.0, w=0.8, phi=phi)
    basis = da.FuzzyBasis.paper(2)
    ctrl = da.dual_adaptive(nominal, gains)
    rng = np.random.default_rng(0)
    for _ in range(20):
        q, dq, q_d, dq_d, ddq_d = (rng.uniform(-1, 1, 2) for _ in range(5))
        state = ctrl.state(a_hat=nominal.params + rng.normal(0, 0.3, 4), theta=rng.normal(0, 0.5, (2, 5)))
        out = ctrl.output(q, dq, state, q_d, dq_d, ddq_d)
        tau, s, fhat, da_, dth = _law_by_hand(ctrl, nominal, q, dq, state, q_d, dq_d, ddq_d, gains, basis)
        np.testing.assert_allclose(out.tau, tau, rtol=1e-12, atol=1e-10)
        np.testing.assert_allclose(out.s, s, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(out.friction_estimate, fhat, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(out.state_derivative.a_hat, da_, rtol=1e-12, atol=1e-10)
        np.testing.assert_allclose(out.state_derivative.theta, dth, rtol=1e-12, atol=1e-12)


def test_computed_torque_matches_its_formula():
    arm = MODELS["paper"]
    nominal = arm.with_params(0.7 * arm.params)
    ctrl = da.computed_torque(nominal, da.Gains(kp=25.0, kv=10.0))
    q, dq, q_d, dq_d, ddq_d = (np.array([0.3, -0.2]), np.array([0.5, 1.0]), np.array([0.1, 0.0]),
                               np.array([0.2, -0.1]), np.array([1.0, 2.0]))
    out = ctrl.output(q, dq, ctrl.initial_state(), q_d, dq_d, ddq_d)
    v = ddq_d - 10.0 * (dq - dq_d) - 25.0 * (q - q_d)
    expect = nominal.mass_matrix(q) @ v + nominal.coriolis(q, dq) @ dq + nominal.gravity(q)
    np.testing.assert_allclose(out.tau, expect, rtol=1e-12)
    np.testing.assert_allclose(out.friction_estimate, 0.0)


def test_friction_feedforward_adds_the_known_friction():
    arm = MODELS["paper"]
    fr = da.ViscousCoulomb(0.5, 0.2, n=2)
    plain, comp = da.computed_torque(arm), da.computed_torque(arm, friction=fr)
    args = (np.array([0.3, -0.2]), np.array([0.5, -1.0]))
    refs = (np.zeros(2), np.zeros(2), np.zeros(2))
    d = comp.output(*args, comp.initial_state(), *refs).tau - plain.output(*args, plain.initial_state(), *refs).tau
    np.testing.assert_allclose(d, fr(args[1]), rtol=1e-14)


def test_describe_states_every_gain():
    ctrl = da.dual_adaptive(MODELS["paper"])
    text = ctrl.describe()
    for piece in ("Lambda = 5 I", "Gamma = 2 I", "1/lambda = 20", "K_D = 50 I", "W = 0.5", "phi = 0.05"):
        assert piece in text, (piece, text)


@pytest.mark.parametrize(
    "gains, match",
    [
        (dict(kd=-1.0), r"kd \(feedback gain K_D\) must be positive definite"),
        (dict(lam=0.0), r"lam \(sliding gain Lambda\) must be positive definite"),
        (dict(gamma=[1.0, 2.0]), r"gamma .* must have length 4"),
        (dict(gamma=[[1.0, 2.0], [0.0, 1.0]]), r"gamma .* must be a scalar, a length-4 vector or \(4, 4\)"),
        (dict(kd=[[50.0, 1.0], [0.0, 50.0]]), "must be symmetric"),
        (dict(fuzzy_rate=-2.0), r"rate .* must be > 0"),
        (dict(w=[0.5, 0.0]), r"w \(robust gain W\) must be > 0"),
        (dict(phi=float("nan")), "finite"),
    ],
)
def test_bad_gains_are_rejected_with_the_name(gains, match):
    with pytest.raises(ValueError, match=match):
        da.dual_adaptive(MODELS["paper"], da.Gains(**gains))


def test_terms_add_up_and_their_states_must_have_distinct_names():
    """Two feedback terms sum (a controller is a sum of terms, any number of each); two
    adaptive terms whose states share a name are refused, naming it."""
    arm = MODELS["paper"]
    twice = da.Controller(arm, (da.SlidingFeedback(20.0), da.SlidingFeedback(30.0)))
    once = da.Controller(arm, (da.SlidingFeedback(50.0),))
    args = ([0.3, -0.2], [0.5, 1.0], twice.initial_state(), [0.1, 0.0], [0.2, -0.1], [1.0, 2.0])
    np.testing.assert_allclose(twice.output(*args).tau, once.output(*args).tau, rtol=1e-14)
    with pytest.raises(ValueError, match="two states are named 'a_hat'"):
        da.Controller(arm, (da.ModelCompensation(gamma=1.0), da.ModelCompensation(gamma=2.0)))


def test_output_rejects_bad_measurements():
    ctrl = da.dual_adaptive(MODELS["paper"])
    st = ctrl.initial_state()
    with pytest.raises(ValueError, match="q must be finite"):
        ctrl.output([math.nan, 0.0], [0, 0], st, [0, 0], [0, 0], [0, 0])
    with pytest.raises(ValueError, match=r"dq must have shape \(2,\)"):
        ctrl.output([0, 0], [0, 0, 0], st, [0, 0], [0, 0], [0, 0])
    with pytest.raises(ValueError, match=r"state must have 14 entries \(\['a_hat', 'theta'\]\)"):
        ctrl.output([0, 0], [0, 0], np.zeros(13), [0, 0], [0, 0], [0, 0])
    with pytest.raises(ValueError, match="state.theta must be finite"):
        ctrl.output([0, 0], [0, 0], st.replace(theta=np.full((2, 5), np.nan)), [0, 0], [0, 0], [0, 0])
    with pytest.raises(ValueError, match=r"state has the states \['a_hat'\]"):
        ctrl.output([0, 0], [0, 0], da.slotine_li(MODELS["paper"]).initial_state(), [0, 0], [0, 0], [0, 0])


@pytest.mark.parametrize("full", [True, False], ids=["full-gains", "diagonal-gains"])
def test_the_law_with_full_or_diagonal_gains_is_the_law_written_out(model, full):
    """tau = Y a^ + y0 - K_D s and da^/dt = -Gamma Y^T s with s = de + Lambda e, for gain
    matrices with off-diagonal entries (the general kernels) and without (the diagonal ones)."""
    rng = np.random.default_rng(7)
    p = model.n_params
    if full:
        lam = np.array([[5.0, 1.0], [1.0, 4.0]])
        kd = np.array([[50.0, 5.0], [5.0, 40.0]])
        m = rng.normal(size=(p, p))
        gamma = m @ m.T + p * np.eye(p)
    else:
        lam, kd, gamma = np.diag([5.0, 4.0]), np.diag([50.0, 40.0]), np.diag(np.arange(1.0, p + 1))
    c = da.Controller(model, (da.ModelCompensation(gamma=gamma), da.SlidingFeedback(kd=kd)), lam=lam)
    a = model.params * 0.9 + 0.1
    state = c.state(a_hat=a)
    for _ in range(5):
        q, dq, q_d, dq_d, ddq_d = (rng.uniform(-2, 2, 2) for _ in range(5))
        out = c.output(q, dq, state, q_d, dq_d, ddq_d)
        e, de = q - q_d, dq - dq_d
        dq_r, ddq_r = dq_d - lam @ e, ddq_d - lam @ de
        s = dq - dq_r
        Y, y0 = model.regressor(q, dq, dq_r, ddq_r)
        np.testing.assert_allclose(out.s, s, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(out.tau, Y @ a + y0 - kd @ s, rtol=1e-11, atol=1e-10)
        np.testing.assert_allclose(out.state_derivative.a_hat, -gamma @ (Y.T @ s), rtol=1e-11, atol=1e-10)


_NOMINAL = da.TwoLinkArm.paper().with_params(0.7 * da.TwoLinkArm.paper().params)


def test_two_laws_of_the_same_terms_at_other_offsets_get_their_own_compiled_loop():
    """The compiled loop's name (its cache key) covers where each term's data and state lie, not
    only which kernels run: 5 and 3 fuzzy sets are two loops."""
    def dual(centres):
        return da.Controller(_NOMINAL, (da.ModelCompensation(gamma=2.0),
                                       da.FuzzyFriction(basis=da.FuzzyBasis.uniform(2, centres, 0.5), rate=20.0),
                                       da.SlidingFeedback(50.0)), lam=5.0, name="d")

    from dualadapt.simulate import loop_function

    five = loop_function(da.paper_scenario().plant, dual([-1.0, -0.5, 0.0, 0.5, 1.0]), da.Sinusoid(2))
    three = loop_function(da.paper_scenario().plant, dual([-1.0, 0.0, 1.0]), da.Sinusoid(2))
    assert five.py_func.__qualname__ != three.py_func.__qualname__
