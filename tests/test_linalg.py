"""The small numerical helpers of the compiled hot path, against NumPy and the C library."""

from __future__ import annotations

import math

import numpy as np

from dualadapt._linalg import cholesky_solve, tanh


def test_tanh_is_accurate_everywhere():
    """One exponential instead of the C library's expm1: relative error below 5e-16 on both
    branches (series below |x| = 0.1, quotient above), exact limits, odd, NaN kept."""
    xs = np.concatenate([np.linspace(-40.0, 40.0, 40001), np.geomspace(1e-300, 50.0, 4000),
                         np.nextafter(0.1, [0.0, 1.0])])
    xs = np.concatenate([xs, -xs])
    got = np.array([tanh(float(x)) for x in xs])
    want = np.tanh(xs)
    rel = np.abs(got - want) / np.maximum(np.abs(want), 1e-320)
    assert rel.max() < 5e-16
    assert tanh(0.0) == 0.0 and tanh(1e308) == 1.0 and tanh(-math.inf) == -1.0
    assert math.isnan(tanh(math.nan))


def test_cholesky_solve_matches_numpy_and_flags_indefinite():
    rng = np.random.default_rng(0)
    for n in (1, 2, 7):
        A = rng.normal(size=(n, n))
        D = A @ A.T + n * np.eye(n)
        b = rng.normal(size=n)
        out, L = np.empty(n), np.empty((n, n))
        assert cholesky_solve(D, b, L, out)
        np.testing.assert_allclose(out, np.linalg.solve(D, b), rtol=1e-12)
    assert not cholesky_solve(np.array([[1.0, 2.0], [2.0, 1.0]]), np.ones(2), np.empty((2, 2)), np.empty(2))
    assert not cholesky_solve(np.full((2, 2), np.nan), np.ones(2), np.empty((2, 2)), np.empty(2))
