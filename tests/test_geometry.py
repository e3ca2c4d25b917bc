"""The physically consistent laws (dualadapt.controllers.terms.geometry): their body algebra against
the NumPy definitions and finite differences, the natural law's Lyapunov function, every sample
physical where the Euclidean laws leave the set, the C step, and the configurations refused."""

from __future__ import annotations

import ctypes

import numpy as np
import pytest

import dualadapt as da
from dualadapt.controllers.terms import CompositeAdaptation, FrictionRegressor, ModelCompensation, SlidingFeedback
from dualadapt.controllers.terms import geometry as G
from dualadapt.models.physical import from_log_cholesky, nonphysical_bodies, pseudo_inertia, to_log_cholesky

pytest.importorskip("pinocchio")
from dualadapt.models.pinocchio_model import PinocchioModel  # noqa: E402

FINGERS = ("panda_finger_joint1", "panda_finger_joint2")


@pytest.fixture(scope="module")
def panda():
    return PinocchioModel.from_example_robot("panda", locked_joints=FINGERS)


def _work():
    return [np.empty((4, 4)) for _ in range(3)]


@pytest.mark.parametrize("seed", range(4))
def test_the_body_algebra_is_the_numpy_definitions_and_their_derivatives(seed):
    rng = np.random.default_rng(seed)
    th = rng.normal(0, 0.6, 10)
    U, J, V = _work()
    a = np.empty(10)
    G.body_params(th, a, 0, U, J)
    np.testing.assert_allclose(a, from_log_cholesky(th)[0], rtol=1e-13, atol=1e-15)
    # tr(J S(g)) = g . pi(J) for any symmetric J (here a non-physical one too)
    g = rng.normal(size=10)
    S = np.empty((4, 4))
    G.gradient_matrix(g, 0, S)
    for pi in (a, rng.normal(size=10)):
        assert np.trace(pseudo_inertia(pi)[0] @ S) == pytest.approx(g @ pi, rel=1e-12, abs=1e-12)
    # the natural rate is dJ/dt = -gamma J S J, read through theta
    dth = np.empty(10)
    G.natural_rate(th, g, 0, 0.7, dth, U, J, V)
    h = 1e-6
    J_of = lambda t: pseudo_inertia(from_log_cholesky(t))[0]  # noqa: E731
    dJ = (J_of(th + h * dth) - J_of(th - h * dth)) / (2 * h)
    Jhat = pseudo_inertia(a)[0]
    np.testing.assert_allclose(dJ, -0.7 * Jhat @ S @ Jhat, atol=1e-7 * np.abs(dJ).max())
    # the Jacobian d pi / d theta against central differences, and J^T g
    jac = np.empty((10, 10))
    G.log_cholesky_jacobian(th, 0, jac, 0, U, J, V)
    fd = np.column_stack([(from_log_cholesky(th + h * e)[0] - from_log_cholesky(th - h * e)[0]) / (2 * h)
                          for e in np.eye(10)])
    np.testing.assert_allclose(jac, fd, atol=1e-7 * np.abs(fd).max())
    gt = np.empty(10)
    G.log_cholesky_rate(jac, g, 0, gt)
    np.testing.assert_allclose(gt, jac.T @ g, rtol=1e-13, atol=1e-15)


def _bregman_rate(model_true, a_hat, dtheta, theta, gammas):
    """sum_b (1/gamma_b) d/dt D(J_b || J^_b) = sum_b (1/gamma_b) tr(J^-1 (J^ - J) J^-1 dJ^)."""
    U, J, V = _work()
    jac = np.empty((10, 10))
    total = 0.0
    for b, gb in enumerate(gammas):
        o = 10 * b
        G.log_cholesky_jacobian(theta, o, jac, 0, U, J, V)
        dJ = pseudo_inertia(jac @ dtheta[o:o + 10])[0]
        Jh = pseudo_inertia(a_hat[o:o + 10])[0]
        Jt = Jh - pseudo_inertia(model_true.params[o:o + 10])[0]
        inv = np.linalg.inv(Jh)
        total += np.trace(inv @ Jt @ inv @ dJ) / gb
    return total


def test_the_natural_law_cancels_the_tracking_term_of_its_lyapunov_function(panda):
    """d/dt sum_b D_b / gamma_b = -(Y^T s) . a~ at every state: the cross term s^T Y a~ of
    d/dt (s^T D s / 2) cancels, as with the Euclidean quadratic (Lee, Wensing and Park)."""
    rng = np.random.default_rng(3)
    start = panda.with_params(from_log_cholesky(to_log_cholesky(panda.params) + rng.normal(0, 0.2, (7, 10)))
                              .reshape(-1))
    gammas = rng.uniform(0.5, 3.0, 7)
    natural = da.Controller(start, (ModelCompensation(gamma=gammas.tolist(), geometry="natural"),), name="nat")
    plain = da.Controller(start, (ModelCompensation(gamma=1.0),), name="plain")  # da/dt = -Y^T s
    theta = to_log_cholesky(start.params).reshape(-1)
    for _ in range(5):
        q, dq = rng.uniform(-1.5, 1.5, 7), rng.normal(0, 1.0, 7)
        ref = (rng.uniform(-1, 1, 7), rng.normal(0, 1, 7), rng.normal(0, 1, 7))
        out = natural.output(q, dq, natural.initial_state(), *ref)
        g = -plain.output(q, dq, plain.initial_state(), *ref).state_derivative.a_hat
        cross = g @ (start.params - panda.params)
        rate = _bregman_rate(panda, start.params, out.state_derivative.log_cholesky, theta, gammas)
        assert rate == pytest.approx(-cross, rel=1e-6, abs=1e-9 * np.abs(g).max())
        np.testing.assert_allclose(out.tau, plain.output(q, dq, plain.initial_state(), *ref).tau, rtol=1e-12,
                                   atol=1e-12)


def _nonphysical_rows(a_hat) -> int:
    return sum(len(nonphysical_bodies(row)) > 0 for row in a_hat)


def test_along_a_run_the_natural_laws_lyapunov_function_never_rises_and_every_sample_is_physical(panda):
    """Frictionless Panda, the model's structure exact, a start 20 % heavy: V = s^T D s / 2 +
    sum_b D_b / gamma_b decreases at every recorded sample (RK4 at 1 ms: to its error), and
    no body ever leaves the physical set; the Euclidean law at the same gain leaves it."""
    start = panda.with_params(1.2 * panda.params)
    gamma = 20.0
    c = da.Controller(start, (ModelCompensation(gamma=gamma, geometry="natural"), SlidingFeedback(kd=10.0)), lam=5.0,
                      name="natural")
    r = da.simulate(da.Plant(panda), c, da.Sinusoid(7), t_final=1.0, dt=1e-3)
    assert r.ok and "a_hat" in r.states and r.a_hat.shape == (1001, 70)
    J = pseudo_inertia(panda.params)
    V = np.empty(len(r.t))
    for k in range(len(r.t)):
        D = panda.mass_matrix(r.q[k])
        Jh = pseudo_inertia(r.a_hat[k])
        breg = sum(np.linalg.slogdet(Jh[b])[1] - np.linalg.slogdet(J[b])[1] + np.trace(np.linalg.solve(Jh[b], J[b]))
                   - 4.0 for b in range(7))
        V[k] = 0.5 * r.s[k] @ D @ r.s[k] + breg / gamma
    assert np.all(np.diff(V) <= 1e-9 * V[0]), np.diff(V).max()
    assert V[-1] < 0.99 * V[0]
    assert _nonphysical_rows(r.a_hat) == 0
    euclid = da.Controller(start, (ModelCompensation(gamma=gamma), SlidingFeedback(kd=10.0)), lam=5.0, name="euclid")
    assert _nonphysical_rows(da.simulate(da.Plant(panda), euclid, da.Sinusoid(7), t_final=1.0, dt=1e-3).a_hat) > 100


CONSISTENT = [
    ("model_compensation", "log_cholesky", {"gamma": 1.0}),
    ("composite", "natural", {"gamma": 5.0, "gain": "constant"}),
    ("composite", "log_cholesky", {"gamma": 0.1, "gain": "least_squares"}),
]


def _term(kind, geometry, options, friction=False):
    if kind == "model_compensation":
        return ModelCompensation(geometry=geometry, **options)
    return CompositeAdaptation(geometry=geometry, friction=FrictionRegressor(gamma=1.0) if friction else None,
                               **options)


@pytest.mark.parametrize("kind, geometry, options", CONSISTENT, ids=[f"{k}-{g}" for k, g, _ in CONSISTENT])
def test_every_sample_of_a_consistent_law_is_physical_and_it_tracks(panda, kind, geometry, options):
    """On the Panda with Coulomb and viscous friction, a start 20 % heavy: not one recorded sample
    has a non-physical body, the estimate reported as ``a_hat`` is pi(theta), it tracks, and the
    composite law's friction columns learn beside the bodies."""
    start = panda.with_params(1.2 * panda.params)
    c = da.Controller(start, (_term(kind, geometry, options, friction=kind == "composite"), SlidingFeedback(kd=10.0)),
                      lam=5.0, name=geometry)
    plant = da.Plant(panda, da.ViscousCoulomb(0.5, 0.2, n=7))
    r = da.simulate(plant, c, da.Sinusoid(7), t_final=2.0, dt=1e-3)
    assert r.ok
    assert _nonphysical_rows(r.a_hat) == 0
    np.testing.assert_allclose(r.a_hat[-1], from_log_cholesky(r.log_cholesky[-1]).reshape(-1), rtol=1e-12)
    np.testing.assert_allclose(r.a_hat[0], start.params, rtol=1e-10, atol=1e-15)
    assert np.abs(r.e[-500:]).max() < 0.02
    assert r.state_labels["log_cholesky"][:2] == ("panda_joint1.alpha", "panda_joint1.d1")
    assert geometry.replace("_", "-") in c.describe().lower() and "physically consistent" in c.describe()
    if kind == "composite":
        fv = r.friction_hat[-1][:, 0]
        assert np.all(np.abs(fv) > 0.01)  # the columns moved from zero
    # the torque the kernel applied is the Euclidean law's at the reported estimate pi(theta):
    # the kernel's own body parameters are NumPy's
    euclid = dict(options, gain="constant") if kind == "composite" else dict(options)
    twin = da.Controller(start, (_term(kind, "euclidean", euclid, friction=kind == "composite"),
                                 SlidingFeedback(kd=10.0)), lam=5.0, name="twin")
    for k in (700, 2000):
        state = twin.initial_state().replace(a_hat=r.a_hat[k], **(
            {"friction_hat": r.friction_hat[k]} if kind == "composite" else {}))
        out = twin.output(r.q[k], r.dq[k], state, r.q_d[k], r.dq_d[k], r.ddq_d[k])
        np.testing.assert_allclose(out.tau, r.tau[k], rtol=1e-9, atol=1e-9)


def test_the_c_step_of_a_consistent_law_is_its_python_step_to_the_bit(panda):
    from dualadapt.realtime import RealTimeController

    P = ctypes.POINTER(ctypes.c_double)
    ptr = lambda a: a.ctypes.data_as(P)  # noqa: E731
    start = panda.with_params(1.2 * panda.params)
    c = da.Controller(start, (_term("composite", "log_cholesky", {"gamma": 0.1}), SlidingFeedback(kd=10.0)),
                      lam=5.0, name="lc")
    rt = RealTimeController(c, 1e-3, reference=da.Sinusoid(7))
    step = rt.compiled()
    rng = np.random.default_rng(2)
    z, state = c.initial_state().vector.copy(), c.initial_state()
    z_next, tau = np.empty(c.n_states), np.empty(7)
    for k in range(20):
        q, dq = rng.normal(0, 0.3, 7), rng.normal(0, 1.0, 7)
        assert step(k * 1e-3, ptr(q), ptr(dq), ptr(z), ptr(z_next), ptr(tau)) >= 0
        out = rt.step(k * 1e-3, q, dq, state)
        np.testing.assert_array_equal(tau, out.tau)
        np.testing.assert_array_equal(z_next, out.state.vector)
        z[:], state = z_next, out.state


@pytest.mark.parametrize("build, message", [
    (lambda m, two: ModelCompensation(gamma=1.0, geometry="natural").lower(two), "ten a body"),
    (lambda m, two: ModelCompensation(gamma=1.0, geometry="riemann").lower(m), "geometry must be one of"),
    (lambda m, two: ModelCompensation(geometry="natural").lower(m), "need an adaptation gain gamma"),
    (lambda m, two: ModelCompensation(gamma=1.0, sigma=0.1, geometry="natural").lower(m), "sigma and bounds"),
    (lambda m, two: ModelCompensation(gamma=[1.0, 2.0], geometry="natural").lower(m), "a list of 7 numbers"),
    (lambda m, two: ModelCompensation(gamma=-1.0, geometry="natural").lower(m), "finite and > 0"),
    (lambda m, two: CompositeAdaptation(geometry="natural").lower(m), "least squares in a physically consistent"),
    (lambda m, two: CompositeAdaptation(geometry="log_cholesky", bounds=([0.0] * 70, [9.0] * 70)).lower(m),
     "bounds belong to the Euclidean law"),
    (lambda m, two: ModelCompensation(gamma=1.0, geometry="log_cholesky").lower(
        m.with_params(np.where(np.arange(70) // 10 == 1, np.arange(70) == 10, m.params))),  # a point mass
     "body panda_joint2 has none"),
])
def test_a_configuration_a_consistent_law_cannot_take_is_refused_by_name(panda, build, message):
    with pytest.raises(ValueError, match=message):
        build(panda, da.TwoLinkArm.paper())
