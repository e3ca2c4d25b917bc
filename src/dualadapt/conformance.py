"""Conformance checks that every model and every controller must pass (cf. gymnasium's
``check_env``).  Use them on your own models and controllers; the test suite runs them on every
built-in one."""

from __future__ import annotations

import numpy as np

from .controllers.controller import Controller, ControllerState
from .models.base import RobotModel

__all__ = ["check_model", "check_controller"]


def _states(rng: np.random.Generator, n: int, count: int, scale: float):
    for _ in range(count):
        yield tuple(rng.uniform(-scale, scale, n) for _ in range(4))


def check_model(model: RobotModel, *, seed: int = 0, count: int = 20, scale: float = 3.0, rtol: float = 1e-9,
                skew: bool = True) -> None:
    """Raise ``AssertionError`` naming the first property ``model`` violates.

    Checks shapes and finiteness of D, C, G, Y and y0, determinism, symmetric positive definite
    D, the regressor identity ``D ddq_r + C dq_r + G = Y a + y0``, the model's own forward kernel
    (if it has one) against ``D^-1 (f - C dq - G)``, that ``with_params`` round-trips,
    and (with ``skew``) that ``dD/dt - 2C`` is skew-symmetric (finite differences of D).
    """
    n, p = model.n_joints, model.n_params
    assert len(model.param_names) == p, f"{len(model.param_names)} parameter names for {p} parameters"
    assert model.params.shape == (p,) and np.all(np.isfinite(model.params)), "params must be a finite (p,) vector"
    rng = np.random.default_rng(seed)
    for q, dq, dq_r, ddq_r in _states(rng, n, count, scale):
        D, C, G = model.mass_matrix(q), model.coriolis(q, dq), model.gravity(q)
        Y, y0 = model.regressor(q, dq, dq_r, ddq_r)
        for name, arr, shape in (("D", D, (n, n)), ("C", C, (n, n)), ("G", G, (n,)), ("Y", Y, (n, p)),
                                 ("y0", y0, (n,))):
            assert arr.shape == shape, f"{name} has shape {arr.shape}, expected {shape}"
            assert np.all(np.isfinite(arr)), f"{name} is not finite at q={q}, dq={dq}"
        Y2, y02 = model.regressor(q, dq, dq_r, ddq_r)
        assert np.array_equal(Y, Y2) and np.array_equal(y0, y02), "regressor is not deterministic"
        assert np.array_equal(D, model.mass_matrix(q)), "mass matrix is not deterministic"
        assert np.allclose(D, D.T, rtol=0, atol=1e-12 * np.abs(D).max()), "D is not symmetric"
        assert np.linalg.eigvalsh(D).min() > 0, f"D is not positive definite at q={q}"
        lhs = D @ ddq_r + C @ dq_r + G
        err = np.abs(Y @ model.params + y0 - lhs).max()
        assert err <= rtol * (1.0 + np.abs(lhs).max()), f"regressor identity fails by {err:.3g} at q={q}"
        if model.kernels.forward is not None:
            f = ddq_r  # any torque
            ddq = np.empty(n)
            ok = model.kernels.forward(q, dq, f, model.params, model.constants, ddq)
            want = np.linalg.solve(D, f - C @ dq - G)
            assert ok, f"forward kernel reports a singular D at q={q}"
            ferr = np.abs(ddq - want).max()
            assert ferr <= rtol * (1.0 + np.abs(want).max()), f"forward kernel != D^-1 (f - C dq - G) by {ferr:.3g}"
        if skew:
            h = 1e-6
            dD = (model.mass_matrix(q + h * dq) - model.mass_matrix(q - h * dq)) / (2 * h)
            N = dD - 2.0 * C
            asym = np.abs(N + N.T).max()
            assert asym <= 1e-5 * (1.0 + np.abs(dD).max() + np.abs(C).max()), f"dD/dt - 2C not skew (by {asym:.3g})"
    other = model.with_params(model.params)
    assert np.array_equal(other.params, model.params), "with_params does not round-trip"


def check_controller(controller: Controller, *, seed: int = 0, count: int = 10, scale: float = 2.0) -> None:
    """Raise ``AssertionError`` naming the first property ``controller`` violates.

    Checks the initial state's layout (every term's state, by name, in its shape), that
    :meth:`Controller.output` returns finite outputs of the right shapes, is deterministic, and
    modifies neither its inputs nor the state, lays the state derivative out as the state, and
    that ``s = de + Lambda e``.
    """
    n = controller.n_joints
    st = controller.initial_state()
    layout = controller.state_layout
    assert st.vector.shape == (controller.n_states,), (f"initial state has {st.vector.shape}, "
                                                       f"expected {controller.n_states}")
    for spec in controller.state_specs:
        assert st[spec.name].shape == spec.shape, f"state {spec.name} has shape {st[spec.name].shape}, not {spec.shape}"
        np.testing.assert_array_equal(st[spec.name], spec.initial,
                                      err_msg=f"state {spec.name} is not its initial value")
    rng = np.random.default_rng(seed)
    for q, dq, q_d, dq_d in _states(rng, n, count, scale):
        ddq_d = rng.uniform(-scale, scale, n)
        state = ControllerState(layout, st.vector + rng.normal(0, 0.1, st.vector.shape))
        z_before = state.vector.copy()
        before = [a.copy() for a in (q, dq, q_d, dq_d, ddq_d)]
        out = controller.output(q, dq, state, q_d, dq_d, ddq_d)
        after = (q, dq, q_d, dq_d, ddq_d)
        assert all(np.array_equal(a, b) for a, b in zip(before, after)), "output() modified its inputs"
        assert np.array_equal(state.vector, z_before), "output() modified the state"
        for name, arr, shape in (("tau", out.tau, (n,)), ("s", out.s, (n,)),
                                 ("friction_estimate", out.friction_estimate, (n,)),
                                 ("state derivative", out.state_derivative.vector, (controller.n_states,))):
            assert arr.shape == shape, f"{name} has shape {arr.shape}, expected {shape}"
            assert np.all(np.isfinite(arr)), f"{name} is not finite"
        assert out.state_derivative.layout == layout, "the state derivative is not laid out as the state"
        again = controller.output(q, dq, state, q_d, dq_d, ddq_d)
        assert all(np.array_equal(a, b) for a, b in zip(out[:3], again[:3])), "output() is not deterministic"
        assert np.array_equal(out.state_derivative.vector, again.state_derivative.vector), \
            "output() is not deterministic"
        lam = controller.law.lam
        np.testing.assert_allclose(out.s, (dq - dq_d) + lam @ (q - q_d), rtol=1e-12, atol=1e-12,
                                   err_msg="s != de + Lambda e")
