"""The Gaussian fuzzy basis: finite, normalised, the paper's sets, both evaluation paths."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import dualadapt as da
from dualadapt.fuzzy import fuzzy_basis


def _reference_basis(x, c, w):
    """Plain shifted-exponent formula in NumPy (long double where available)."""
    z2 = ((np.longdouble(x) - c.astype(np.longdouble)) / w) ** 2
    e = np.exp(-(z2 - z2.min()))
    return (e / e.sum()).astype(float)


BASES = {
    "paper": da.FuzzyBasis.paper(2),
    "spread-9": da.FuzzyBasis.spread(2, 9, 2.0),
    "irregular": da.FuzzyBasis(np.array([[-1.0, -0.2, 0.0, 0.7, 1.5]] * 2), np.array([[0.3, 0.2, 0.1, 0.4, 0.5]] * 2)),
}


@pytest.fixture(params=sorted(BASES), ids=str)
def basis(request):
    return BASES[request.param]


def test_paper_sets():
    b = da.FuzzyBasis.paper(2)
    np.testing.assert_allclose(b.centres[0], [-math.pi / 6, -math.pi / 12, 0, math.pi / 12, math.pi / 6])
    np.testing.assert_allclose(b.widths, math.pi / 24)
    mu = b.memberships(0, 0.0)
    np.testing.assert_allclose(mu, [math.exp(-16), math.exp(-4), 1.0, math.exp(-4), math.exp(-16)], rtol=1e-14)
    assert b.grid[0, 0] == 1.0  # evenly spaced: the one-exponential path


@pytest.mark.parametrize("x", [0.0, 0.3, -0.61, 5.0, -5.0, 37.0, 1e3, -1e3, 1e12, 1e300, -1.7e308])
def test_finite_and_normalised_everywhere(basis, x):
    for joint in range(2):
        xi = basis(joint, x)
        assert np.all(np.isfinite(xi)), xi
        assert np.all(xi >= 0)
        assert xi.sum() == pytest.approx(1.0, abs=1e-14)


def test_far_out_velocity_selects_the_outer_set():
    b = da.FuzzyBasis.paper(1)
    np.testing.assert_allclose(b(0, 1e3), [0, 0, 0, 0, 1], atol=1e-300)
    np.testing.assert_allclose(b(0, -5.0), [1, 0, 0, 0, 0], atol=1e-12)


@settings(max_examples=300, deadline=None)
@given(x=st.floats(-1e4, 1e4, allow_nan=False))
def test_matches_reference_formula(x):
    for b in BASES.values():
        np.testing.assert_allclose(b(0, x), _reference_basis(x, b.centres[0], b.widths[0]), rtol=1e-12, atol=1e-15)


def test_grid_path_equals_general_path():
    b = da.FuzzyBasis.spread(1, 7, 1.5)
    assert b.grid[0, 0] == 1.0
    out = np.empty(7)
    for x in np.linspace(-4, 4, 801):
        fuzzy_basis(x, b.centres[0], b.widths[0], out)
        np.testing.assert_allclose(b(0, x), out, rtol=1e-12, atol=1e-300)


def test_evaluate_is_weights_times_basis():
    b = da.FuzzyBasis.paper(2)
    theta = np.arange(10.0).reshape(2, 5)
    dq = np.array([0.1, -0.3])
    np.testing.assert_allclose(b.evaluate(theta, dq), [theta[0] @ b(0, 0.1), theta[1] @ b(1, -0.3)])


@pytest.mark.parametrize(
    "centres, widths, match",
    [
        (np.zeros(5), np.ones(5), "shape"),
        (np.zeros((2, 5)), np.ones((2, 4)), "shape of centres"),
        (np.zeros((2, 5)), np.zeros((2, 5)), "widths must be"),
        (np.full((2, 5), np.nan), np.ones((2, 5)), "finite"),
    ],
)
def test_bad_basis_is_rejected(centres, widths, match):
    with pytest.raises(ValueError, match=match):
        da.FuzzyBasis(centres, widths)


@settings(max_examples=200, deadline=None)
@given(
    centres=st.lists(st.floats(-100, 100), min_size=1, max_size=9, unique=True),
    width=st.floats(1e-6, 1e3),
    x=st.floats(-1.7e308, 1.7e308, allow_nan=False, allow_infinity=False),
)
def test_any_sets_give_a_finite_normalised_basis(centres, width, x):
    """For any centres and widths (grid or not) and any finite velocity: finite, in [0, 1], sums to 1."""
    for c in (sorted(centres), np.linspace(min(centres), min(centres) + 1.0, len(centres))):
        b = da.FuzzyBasis.uniform(1, c, width)
        xi = b(0, x)
        assert np.all(np.isfinite(xi)) and np.all(xi >= 0) and np.all(xi <= 1)
        assert abs(xi.sum() - 1.0) < 1e-12


def test_nan_velocity_gives_nan_not_a_stray_write():
    for b in BASES.values():
        xi = b(0, float("nan"))
        assert xi.shape == (b.n_sets,) and np.all(np.isnan(xi))


def test_fitted_sets_span_the_velocities_the_reference_visits():
    """sin t visits |dq| <= 1 on each joint: five sets from -1.4 to 1.4 (a 20 % margin of the
    range on each side), width half the spacing (the paper's ratio)."""
    b = da.FuzzyBasis.fitted(da.Sinusoid(2), 20.0)
    np.testing.assert_allclose(b.centres, [[-1.4, -0.7, 0.0, 0.7, 1.4]] * 2, atol=1e-5)
    np.testing.assert_allclose(b.widths, 0.35, atol=1e-5)
    # an asymmetric motion: the sets follow it, per joint
    ref = da.Sinusoid(2, amplitude=[0.5, 2.0], frequency=[1.0, 0.5], offset=0.0)
    b = da.FuzzyBasis.fitted(ref, 20.0, n_sets=3, margin=0.0)
    np.testing.assert_allclose(b.centres[:, [0, 2]], [[-0.5, 0.5], [-1.0, 1.0]], atol=1e-4)
    with pytest.raises(ValueError, match="n_sets >= 2"):
        da.FuzzyBasis.fitted(ref, 20.0, n_sets=1)
