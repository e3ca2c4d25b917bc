"""The compiled dynamics of a kinematic tree (dualadapt.models.tree) against Pinocchio, on every
robot the package ships or loads in its tests and on random trees of every joint type it takes,
at random configurations, velocities and parameters; and the identities of the dynamics."""

from __future__ import annotations

import os
import pickle
import subprocess
import sys

import numpy as np
import pytest

import dualadapt as da

pin = pytest.importorskip("pinocchio", reason="the robots extra is not installed: pip install -e '.[robots]'")

from dualadapt.bench.dynamics import TARGET, random_inertia, worst_differences  # noqa: E402
from dualadapt.models.pinocchio_model import PinocchioModel  # noqa: E402
from dualadapt.models.tree import MAX_JOINTS, TREE_KERNELS, tree_constants, tree_unsupported  # noqa: E402

FINGERS = ("panda_finger_joint1", "panda_finger_joint2")


def _unit(v):
    return v / np.linalg.norm(v)


def random_tree(seed: int, count: int = 12) -> "pin.Model":
    """A tree of ``count`` joints of every kind the compiled path takes, in depth-first order
    (Pinocchio's), random placements, bodies and armatures."""
    rng = np.random.default_rng(seed)
    kinds = [pin.JointModelRX(), pin.JointModelRY(), pin.JointModelRZ(), pin.JointModelPX(), pin.JointModelPY(),
             pin.JointModelPZ(), pin.JointModelRevoluteUnaligned(*_unit(rng.normal(size=3))),
             pin.JointModelPrismaticUnaligned(*_unit(rng.normal(size=3)))]
    m = pin.Model()
    path = [0]
    for k in range(count):
        path = path[:int(rng.integers(1, len(path) + 1))]  # the parent: the last joint or an ancestor
        rot = pin.exp3(rng.normal(size=3))
        j = m.addJoint(path[-1], kinds[k % len(kinds)], pin.SE3(rot, rng.normal(size=3) * 0.3), f"j{k}")
        m.appendBodyToJoint(j, _random_inertia(rng), pin.SE3.Identity())
        path.append(j)
    m.armature[:] = rng.uniform(0.0, 0.2, m.nv)
    return m


def _random_inertia(rng) -> "pin.Inertia":
    return random_inertia(pin, rng)


def _robots():
    import example_robot_data as erd

    yield "panda", PinocchioModel.from_example_robot("panda", locked_joints=FINGERS).pinocchio_model
    yield "paper_two_link", PinocchioModel.paper_arm().pinocchio_model
    for name in ("ur5", "talos_arm", "z1", "double_pendulum"):
        yield name, erd.load(name).model
    for seed in (1, 2):
        yield f"random_tree_{seed}", random_tree(seed)
    yield "random_tree_32", random_tree(3, count=MAX_JOINTS)  # (the most the stack buffers hold)


ROBOTS = dict(_robots())


@pytest.mark.parametrize("robot", sorted(ROBOTS))
def test_every_algorithm_equals_pinocchio(robot):
    """Regressor, inverse dynamics, mass matrix, gravity, Coriolis matrix and forward dynamics
    within 1e-12 (relative) of Pinocchio's over 500 random states and parameters (the bench
    checks 10,000 on the Panda, the UR5, the Talos arm and the Z1)."""
    worst = worst_differences(ROBOTS[robot], count=500, seed=7)
    assert TARGET == 1e-12 and all(v <= TARGET for v in worst.values()), worst


def test_the_regressor_does_not_depend_on_the_parameters():
    """``Y a + y0`` is the inverse dynamics of any parameters ``a``: one regressor, many arms
    (the armature, a known constant of the tree, has no column: ``y0`` is its torque)."""
    model = ROBOTS["random_tree_1"]
    c, n = tree_constants(model), model.nv
    rng = np.random.default_rng(3)
    q, dq, ddq = rng.normal(size=(3, n))
    Y, y0 = np.empty((n, 10 * n)), np.full(n, 5.0)
    TREE_KERNELS.regressor(q, dq, dq, ddq, c, Y, y0)
    np.testing.assert_array_equal(y0, model.armature * ddq)
    for _ in range(5):
        a = np.concatenate([_random_inertia(rng).toDynamicParameters() for _ in range(n)])
        tau = np.empty(n)
        TREE_KERNELS.inverse(q, dq, ddq, a, c, tau)
        np.testing.assert_allclose(Y @ a + y0, tau, rtol=1e-12, atol=1e-12 * np.abs(tau).max())
    assert model.armature.min() > 0


@pytest.mark.parametrize("robot", ["panda", "random_tree_2"])
def test_identities_of_the_compiled_dynamics(robot):
    """D positive definite and symmetric; D(q)ddq_r + C(q, dq)dq_r + G = Y a with C the
    Christoffel matrix (from central differences of D); dD/dt - 2C skew-symmetric; C(q, dq) w =
    C(q, w) dq (the symmetry the two-velocity regressor rests on)."""
    model = ROBOTS[robot]
    pm = PinocchioModel(model, robot)
    assert pm.dynamics == "compiled"
    rng = np.random.default_rng(11)
    n, h = pm.n_joints, 1e-6
    for _ in range(5):
        q, dq, dq_r, ddq_r = rng.uniform(-2, 2, n), *rng.normal(size=(3, n))
        D = pm.mass_matrix(q)
        np.testing.assert_array_equal(D, D.T)
        assert np.linalg.eigvalsh(D).min() > 0
        dM = np.stack([(pm.mass_matrix(q + h * e) - pm.mass_matrix(q - h * e)) / (2 * h) for e in np.eye(n)], axis=2)
        gamma = 0.5 * (dM + np.einsum("ikj->ijk", dM) - np.einsum("jki->ijk", dM))
        C = pm.coriolis(q, dq)
        np.testing.assert_allclose(C, gamma @ dq, atol=1e-6 * max(1.0, np.abs(C).max()))
        Y, y0 = pm.regressor(q, dq, dq_r, ddq_r)
        np.testing.assert_allclose(Y @ pm.params + y0, D @ ddq_r + C @ dq_r + pm.gravity(q), rtol=1e-12,
                                   atol=1e-12 * np.abs(Y @ pm.params).max())
        Ddot = dM @ dq
        skew = Ddot - 2 * C
        np.testing.assert_allclose(skew, -skew.T, atol=1e-6 * max(1.0, np.abs(Ddot).max()))
        np.testing.assert_allclose(C @ dq_r, pm.coriolis(q, dq_r) @ dq, rtol=1e-10, atol=1e-12)


def test_an_unforced_tree_conserves_its_energy():
    """The compiled forward dynamics of a frictionless random tree (armatures included) under no
    torque, integrated by RK4 at 1 ms over 2 s: kinetic plus potential energy stays constant."""
    pm = PinocchioModel(ROBOTS["random_tree_1"], "tree")
    n, a, c, fwd = pm.n_joints, pm.params, pm.constants, pm.kernels.forward
    zero, ddq = np.zeros(n), np.empty(n)

    def rhs(x):
        assert fwd(x[:n], x[n:], zero, a, c, ddq)
        return np.concatenate([x[n:], ddq])

    x, dt = np.concatenate([np.full(n, 0.3), np.linspace(-1, 1, n)]), 1e-3
    energy = []
    for k in range(2001):
        if k % 200 == 0:
            energy.append(pm.kinetic_energy(x[:n], x[n:]) + pm.potential_energy(x[:n]))
        k1 = rhs(x)
        k2 = rhs(x + dt / 2 * k1)
        k3 = rhs(x + dt / 2 * k2)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + rhs(x + dt * k3))
    assert np.abs(x[n:]).max() > 0.5  # it moved
    assert np.ptp(energy) < 1e-6 * max(1.0, abs(energy[0])), energy


@pytest.mark.parametrize("controller", ["dual", "ctc"])
def test_compiled_and_callback_paths_run_the_same_closed_loop(controller):
    """The built-in Panda scenario over 2 s on both paths: the same numbers to rounding."""
    from dualadapt.config import load_scenario

    runs = []
    for dynamics in ("compiled", "pinocchio"):
        sc, _ = load_scenario("panda", ["t_final=2.0", f"robot.dynamics={dynamics!r}".replace("'", '"')])
        assert sc.plant.model.dynamics == dynamics
        runs.append(sc.simulate(controller))
    a, b = runs
    assert a.ok and b.ok
    np.testing.assert_allclose(a.q, b.q, rtol=0, atol=1e-12)
    np.testing.assert_allclose(a.tau, b.tau, rtol=0, atol=1e-10 * np.abs(b.tau).max())
    if controller == "dual":
        np.testing.assert_allclose(a.a_hat, b.a_hat, rtol=0, atol=1e-12 * np.abs(b.a_hat).max())


def test_the_compiled_loop_holds_no_gil_and_its_law_pickles():
    """No Python call on the compiled path: its loop is compiled without the GIL, and its
    constants are plain arrays (a law of it pickles; the callback path's cannot)."""
    from dualadapt.simulate import loop_function

    pm = PinocchioModel.paper_arm()
    plant, ctl = da.Plant(pm), da.dual_adaptive(pm)
    f = loop_function(plant, ctl, da.Sinusoid(2))
    assert f.targetoptions["nogil"] is True
    law = pickle.loads(pickle.dumps(ctl.law))
    np.testing.assert_array_equal(law.constants, pm.constants)
    cb = PinocchioModel.paper_arm(dynamics="pinocchio")
    assert loop_function(da.Plant(cb), da.dual_adaptive(cb), da.Sinusoid(2)).targetoptions["nogil"] is False


def test_what_the_compiled_path_cannot_take_falls_back_with_the_reason():
    m = pin.Model()
    j = m.addJoint(0, pin.JointModelRZ(), pin.SE3.Identity(), "shoulder")
    m.appendBodyToJoint(j, pin.Inertia.FromSphere(1.0, 0.1), pin.SE3.Identity())
    j = m.addJoint(j, pin.JointModelSphericalZYX(), pin.SE3(np.eye(3), np.array([0.0, 0.0, 0.5])), "wrist")
    m.appendBodyToJoint(j, pin.Inertia.FromSphere(1.0, 0.1), pin.SE3.Identity())
    why = tree_unsupported(m)
    assert "'wrist' is a SphericalZYX joint" in why and "revolute and prismatic" in why
    pm = PinocchioModel(m, "wristy")
    assert pm.dynamics == "pinocchio" and "wristy" in pm.dynamics_note and "SphericalZYX" in pm.dynamics_note
    np.testing.assert_allclose(pm.mass_matrix(np.zeros(4)), pin.crba(m, m.createData(), np.zeros(4)), atol=1e-14)
    with pytest.raises(ValueError, match="SphericalZYX"):
        tree_constants(m)
    chain = pin.Model()
    j = 0
    for k in range(MAX_JOINTS + 1):
        j = chain.addJoint(j, pin.JointModelRY(), pin.SE3(np.eye(3), np.array([0.0, 0.0, 0.1])), f"j{k}")
        chain.appendBodyToJoint(j, pin.Inertia.FromSphere(0.1, 0.01), pin.SE3.Identity())
    assert f"{MAX_JOINTS + 1} joints, more than the compiled dynamics' {MAX_JOINTS}" in tree_unsupported(chain)
    asked = PinocchioModel.from_example_robot("panda", locked_joints=FINGERS, dynamics="pinocchio")
    assert asked.dynamics == "pinocchio" and asked.dynamics_note is None  # asked for: nothing to say
    with pytest.raises(ValueError, match=r"dynamics must be one of \['compiled', 'pinocchio'\]"):
        PinocchioModel(m, "x", dynamics="fast")


def test_the_scenario_key_chooses_the_path_and_the_cli_says_when_it_falls_back(tmp_path):
    from click.testing import CliRunner

    from dualadapt.cli import main
    from dualadapt.config import ScenarioError, load_scenario

    sc, _ = load_scenario("panda", ['robot.dynamics="pinocchio"'])
    assert sc.plant.model.dynamics == "pinocchio" and all(c.model.dynamics == "pinocchio" for c in sc.controllers)
    sc, _ = load_scenario("panda")
    assert sc.plant.model.dynamics == "compiled"
    with pytest.raises(ScenarioError, match="robot.dynamics: applies to URDF robots"):
        load_scenario("paper", ['robot.dynamics="compiled"'])
    with pytest.raises(ScenarioError, match="dynamics"):
        load_scenario("panda", ['robot.dynamics="fast"'])
    # a 33-joint chain: more than the compiled path takes; the command line says why, once
    inertial = '<inertial><mass value="0.5"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/>' \
               '</inertial>'
    links = "".join(f'<link name="l{k}">{inertial}</link>' for k in range(MAX_JOINTS + 2))
    joints = "".join(f'<joint name="j{k}" type="revolute"><parent link="l{k}"/><child link="l{k + 1}"/>'
                     f'<origin xyz="0 0 0.1"/><axis xyz="0 1 0"/><limit effort="10" velocity="5" lower="-3" '
                     f'upper="3"/></joint>' for k in range(MAX_JOINTS + 1))
    (tmp_path / "chain.urdf").write_text(f'<robot name="chain">{links}{joints}</robot>')
    (tmp_path / "chain.toml").write_text(
        'name = "chain"\nt_final = 0.01\n[robot]\nmodel = "urdf"\npath = "chain.urdf"\n'
        f'[initial]\nq = {[0.1] * (MAX_JOINTS + 1)}\n[[controllers]]\nname = "ctc"\nkind = "ctc"\n')
    r = CliRunner().invoke(main, ["validate", str(tmp_path / "chain.toml")])
    assert r.exit_code == 0, r.output
    note = f"note: chain: its dynamics run through Pinocchio's callbacks (slower, and holding the GIL): " \
           f"{MAX_JOINTS + 1} joints, more than the compiled dynamics' {MAX_JOINTS}"
    assert r.output.count(note) == 1, r.output


def test_the_same_source_runs_as_python_with_the_same_numbers(tmp_path):
    """NUMBA_DISABLE_JIT=1: the kernels run as Python (their work arrays NumPy's) and give the
    compiled numbers."""
    model = ROBOTS["random_tree_2"]
    rng = np.random.default_rng(5)
    n = model.nv
    args = rng.normal(size=(4, n))
    a = np.concatenate([model.inertias[i].toDynamicParameters() for i in range(1, model.njoints)])
    np.save(tmp_path / "args.npy", args)
    np.save(tmp_path / "a.npy", a)
    np.save(tmp_path / "c.npy", tree_constants(model))
    snippet = (
        "import sys, numpy as np\n"
        "from dualadapt.models.tree import TREE_KERNELS as K\n"
        "d = sys.argv[1]\n"
        "args, a, c = np.load(d + '/args.npy'), np.load(d + '/a.npy'), np.load(d + '/c.npy')\n"
        "q, dq, w, f = args; n = q.shape[0]\n"
        "Y, y0, D, v = np.empty((n, 10 * n)), np.empty(n), np.empty((n, n)), np.empty(n)\n"
        "K.regressor(q, dq, w, f, c, Y, y0); K.mass(q, a, c, D); K.forward(q, dq, f, a, c, v)\n"
        "np.save(d + '/out.npy', np.concatenate([Y.ravel(), D.ravel(), v]))\n"
    )
    outs = []
    for jit in ("0", "1"):
        env = dict(os.environ, NUMBA_DISABLE_JIT=jit)
        subprocess.run([sys.executable, "-c", snippet, str(tmp_path)], env=env, check=True)
        outs.append(np.load(tmp_path / "out.npy"))
    np.testing.assert_allclose(outs[0], outs[1], rtol=0, atol=1e-13 * np.abs(outs[1]).max())
