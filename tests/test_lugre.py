"""LuGre dynamic friction: the Stribeck curve in steady sliding, pre-sliding hysteresis at rest,
its bristle state in the closed loop, and a step too long for its bristles refused."""

from __future__ import annotations

import re

import numpy as np
import pytest

import dualadapt as da

LUGRE = da.LuGre(sigma0=[300.0, 300.0], sigma1=[3.0, 3.0], sigma2=[0.5, 0.5], coulomb=[0.4, 0.4],
                 static=[0.6, 0.6], stribeck_velocity=[0.1, 0.1])


def _bristle_run(model, velocity, t_final, dt=1e-5, z0=None):
    """Integrate the bristle alone (RK4, the model's own kernel) along ``velocity(t)``; returns the
    positions, the friction torques and the bristle states."""
    n = model.n_joints
    z = np.zeros(n) if z0 is None else np.array(z0, dtype=float)
    x = np.zeros(n)
    xs, fs, zs = [], [], []
    for k in range(int(round(t_final / dt))):
        t = k * dt

        def dz(tt, zz):
            return model.evaluate(velocity(tt), z=zz)[1]

        F, _ = model.evaluate(velocity(t), z=z)
        xs.append(x.copy())
        fs.append(F)
        zs.append(z.copy())
        k1 = dz(t, z)
        k2 = dz(t + dt / 2, z + dt / 2 * k1)
        k3 = dz(t + dt / 2, z + dt / 2 * k2)
        k4 = dz(t + dt, z + dt * k3)
        z = z + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        x = x + dt * velocity(t + dt / 2)
    return np.array(xs), np.array(fs), np.array(zs)


def test_in_steady_sliding_lugre_gives_the_stribeck_curve():
    """At constant velocity the bristle settles and F = g(v) sign(v) + sigma2 v, the Stribeck
    family's curve with the same Fc, Fs, vs and Fv = sigma2."""
    stribeck = da.Stribeck(coulomb=0.4, static=0.6, stribeck_velocity=0.1, viscous=0.5, n=2)
    for v in (-1.5, -0.2, -0.05, 0.03, 0.1, 0.4, 2.0):
        vel = np.array([v, -v])
        # the equilibrium: dz = 0 at z = g(v) sign(v) / sigma0
        g = 0.4 + 0.2 * np.exp(-(vel / 0.1) ** 2)
        z_eq = g * np.sign(vel) / 300.0
        F, dz = LUGRE.evaluate(vel, z=z_eq)
        np.testing.assert_allclose(dz, 0.0, atol=1e-15)
        np.testing.assert_allclose(F, LUGRE.steady_state(vel), rtol=1e-13)
        np.testing.assert_allclose(F, stribeck(vel), rtol=1e-13)
        # and the bristle, integrated from rest, reaches it (at its rate sigma0 |v| / g)
        rate = 300.0 * abs(v) / np.min(g)
        _, fs, _ = _bristle_run(LUGRE, lambda t, vel=vel: vel, t_final=25.0 / rate, dt=0.05 / rate)
        np.testing.assert_allclose(fs[-1], stribeck(vel), rtol=1e-6)


def test_below_breakaway_the_bristles_show_pre_sliding_hysteresis():
    """A small oscillating motion (well below the breakaway displacement Fs / sigma0) is elastic at
    first, F ~ sigma0 x, and traces a loop: the torque at x = 0 differs going up and coming back,
    and it never reaches the breakaway torque."""
    amp, w = 0.8 * 0.4 / 300.0, 2 * np.pi
    vel = lambda t: np.full(2, amp * w * np.cos(w * t))  # noqa: E731 - x = amp sin(w t)
    x, F, _ = _bristle_run(LUGRE, vel, t_final=2.0, dt=2e-4)
    x, F = x[:, 0], F[:, 0]
    late = slice(len(x) // 2, None)  # the second period: on the loop
    assert np.max(np.abs(F[late])) < 0.6
    # elastic at small displacement: the slope about the start is sigma0 (+ the damping's share)
    slope = np.polyfit(x[:10], F[:10], 1)[0]
    assert slope == pytest.approx(300.0, rel=0.05)
    # hysteresis: the loop encloses an area (a spring would trace a line)
    xs, fs = x[late], F[late]
    area = 0.5 * abs(np.sum(xs[:-1] * fs[1:] - xs[1:] * fs[:-1]))
    assert area > 0.02 * (2 * amp) * (np.max(fs) - np.min(fs))


def test_the_bristle_state_runs_in_the_closed_loop():
    arm = da.TwoLinkArm.paper()
    c = da.dual_adaptive(arm.with_params(0.7 * arm.params))
    res = da.simulate(da.Plant(arm, LUGRE), c, da.Sinusoid(2), t_final=0.5, dt=2e-4, q0=[0.5, 0.5])
    assert res.ok, res.message
    assert res.plant_states and "bristle" in res.states
    z = res.states["bristle"]
    assert z.shape == (len(res.t), 2)
    k = 1500
    F, _ = LUGRE.evaluate(res.dq[k], z=z[k])
    np.testing.assert_allclose(res.friction[k], F, rtol=1e-12)
    # the deflection stays within the breakaway's: |z| <= Fs / sigma0
    assert np.max(np.abs(z)) <= 0.6 / 300.0 * (1 + 1e-9)


def test_a_step_too_long_for_the_bristles_is_refused_with_the_step_it_needs():
    arm = da.TwoLinkArm.paper()
    stiff = da.LuGre(*([v, v] for v in (1e5, 10.0, 0.5, 0.4, 0.6, 0.1)))
    kw = dict(name="stiff", plant=da.Plant(arm, stiff), reference=da.Sinusoid(2), controllers=(),
              q0=[0.5, 0.5], dq0=[0.0, 0.0])
    with pytest.raises(ValueError, match=r"LuGre friction needs a step dt <= [0-9.e-]+ s to resolve its bristle"):
        da.Scenario(dt=1e-3, **kw)
    need = stiff.largest_step(float(np.linalg.eigvalsh(arm.mass_matrix([0.0, 0.0]))[0]), 1.2)
    assert need < 1e-4
    step = 1.0 / np.ceil(2.0 / need)  # a whole number of steps in 1 s, below what it needs
    da.Scenario(dt=step, t_final=1.0, **kw)


def test_lugre_in_a_scenario_file_and_its_bad_values(tmp_path):
    from dualadapt.config import ScenarioError, load_scenario

    text = """
name = "lugre"
t_final = 0.2
dt = 0.0002
[robot]
model = "two_link"
physical = {m1 = 1.0, l1 = 1.0, lc1 = 0.5, I1 = 0.08333333333333333, me = 3.0, lce = 1.0, Ie = 0.4}
[friction]
model = "lugre"
sigma0 = 300.0
sigma1 = 3.0
sigma2 = 0.5
coulomb = 0.4
static = 0.6
stribeck_velocity = 0.1
[initial]
q = [0.5, 0.5]
[[controllers]]
name = "sl"
kind = "slotine_li"
model_scale = 0.7
"""
    path = tmp_path / "lugre.toml"
    path.write_text(text)
    sc, doc = load_scenario(str(path))
    assert sc.plant.friction == LUGRE
    assert sc.simulate("sl").ok
    path.write_text(text.replace("static = 0.6", "static = 0.3"))
    with pytest.raises(ScenarioError, match=re.escape("LuGre static must be >= coulomb on every joint")):
        load_scenario(str(path))
    path.write_text(text.replace("dt = 0.0002", "dt = 0.01"))
    with pytest.raises(ScenarioError, match="needs a step dt <="):
        load_scenario(str(path))
