"""Plant friction models."""

from __future__ import annotations

import math

import numpy as np
import pytest

import dualadapt as da


def test_paper_friction_values():
    f = da.ViscousCoulomb(viscous=0.5, coulomb=0.2, n=2)
    np.testing.assert_allclose(f([1.0, -2.0]), [0.5 + 0.2, -1.0 - 0.2])
    np.testing.assert_allclose(f([0.0, 0.0]), [0.0, 0.0])  # sign(0) = 0


def test_stribeck_curve():
    f = da.Stribeck(coulomb=0.2, static=0.5, stribeck_velocity=0.1, viscous=0.3, n=1)
    for v in (1e-6, 0.05, 0.1, 1.0, -0.2):
        expect = (0.2 + 0.3 * math.exp(-((v / 0.1) ** 2))) * math.copysign(1, v) + 0.3 * v
        assert f([v])[0] == pytest.approx(expect, rel=1e-14)
    # near zero velocity the static level is reached
    assert f([1e-9])[0] == pytest.approx(0.5, rel=1e-6)


def test_stribeck_with_equal_static_is_viscous_coulomb():
    a = da.Stribeck(coulomb=0.2, static=0.2, stribeck_velocity=0.05, viscous=0.5, n=2)
    b = da.ViscousCoulomb(0.5, 0.2, n=2)
    for v in np.linspace(-3, 3, 31):
        np.testing.assert_allclose(a([v, -v]), b([v, -v]), rtol=1e-15)


def test_per_joint_coefficients():
    f = da.ViscousCoulomb(viscous=[0.5, 1.0], coulomb=[0.2, 0.0])
    np.testing.assert_allclose(f([1.0, 1.0]), [0.7, 1.0])


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(coulomb=[-0.1], static=[0.1], stribeck_velocity=[1.0], viscous=[0.1]),
         "coulomb coefficients must be >= 0"),
        (dict(coulomb=[0.1], static=[0.1], stribeck_velocity=[0.0], viscous=[0.1]), "stribeck_velocity must be > 0"),
        (dict(coulomb=[0.1, 0.2], static=[0.1], stribeck_velocity=[1.0, 1.0], viscous=[0.1, 0.1]), "shape"),
    ],
)
def test_bad_friction_is_rejected(kwargs, match):
    with pytest.raises(ValueError, match=match):
        da.Friction(**kwargs)
