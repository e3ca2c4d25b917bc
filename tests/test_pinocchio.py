"""URDF robots through Pinocchio: the interface's identities on the Panda and the UR5, and the
shipped URDF of the paper's arm against the analytic TwoLinkArm."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import dualadapt as da
from dualadapt.metrics import METRIC_NAMES

pin = pytest.importorskip("pinocchio", reason="the robots extra is not installed: pip install -e '.[robots]'")

from dualadapt.models.pinocchio_model import PinocchioModel, paper_urdf  # noqa: E402

FINGERS = ("panda_finger_joint1", "panda_finger_joint2")


@pytest.fixture(scope="module")
def panda():
    return PinocchioModel.from_example_robot("panda", locked_joints=FINGERS)


@pytest.fixture(scope="module")
def panda_callbacks():
    return PinocchioModel.from_example_robot("panda", locked_joints=FINGERS, dynamics="pinocchio")


@pytest.fixture(scope="module")
def ur5():
    return PinocchioModel.from_example_robot("ur5")


@pytest.fixture(scope="module")
def ur5_callbacks():
    return PinocchioModel.from_example_robot("ur5", dynamics="pinocchio")


def _states(model, seed, count=10):
    rng = np.random.default_rng(seed)
    m = model.pinocchio_model
    lo, hi = np.maximum(m.lowerPositionLimit, -3.0), np.minimum(m.upperPositionLimit, 3.0)
    for _ in range(count):
        yield rng.uniform(lo, hi), *(rng.uniform(-2, 2, model.n_joints) for _ in range(3))


def _christoffel(model, q, dq, h=1e-6):
    """C_ij = sum_k 1/2 (dM_ij/dq_k + dM_ik/dq_j - dM_jk/dq_i) dq_k from central differences of M."""
    n = model.n_joints
    dM = np.empty((n, n, n))
    for k in range(n):
        e = np.zeros(n)
        e[k] = h
        dM[:, :, k] = (model.mass_matrix(q + e) - model.mass_matrix(q - e)) / (2 * h)
    # gamma[i, j, k] = 1/2 (dM_ij/dq_k + dM_ik/dq_j - dM_jk/dq_i), dM[a, b, c] = dM_ab/dq_c
    gamma = 0.5 * (dM + np.einsum("ikj->ijk", dM) - np.einsum("jki->ijk", dM))
    return gamma @ dq


@pytest.mark.parametrize("robot", ["panda", "ur5", "panda_callbacks", "ur5_callbacks"])
def test_regressor_identity_with_the_christoffel_matrix(robot, request):
    model = request.getfixturevalue(robot)
    assert model.dynamics == ("pinocchio" if robot.endswith("_callbacks") else "compiled")
    assert model.n_joints == (7 if robot.startswith("panda") else 6)
    assert model.n_params == 10 * model.n_joints
    m, d = model.pinocchio_model, model.pinocchio_model.createData()
    for q, dq, dq_r, ddq_r in _states(model, 1):
        Y, y0 = model.regressor(q, dq, dq_r, ddq_r)
        lhs = model.mass_matrix(q) @ ddq_r + _christoffel(model, q, dq) @ dq_r + model.gravity(q)
        np.testing.assert_allclose(Y @ model.params + y0, lhs, rtol=1e-6, atol=1e-6)
        # with dq_r = dq everything is inverse dynamics
        Y, y0 = model.regressor(q, dq, dq, ddq_r)
        np.testing.assert_allclose(Y @ model.params, pin.rnea(m, d, q, dq, ddq_r), rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(model.coriolis(q, dq) @ dq + model.gravity(q), pin.rnea(m, d, q, dq, 0 * dq),
                                   rtol=1e-10, atol=1e-10)


def test_panda_inertia_is_positive_definite_and_ddot_minus_2c_skew(panda):
    h = 1e-6
    for q, dq, _, _ in _states(panda, 2):
        D = panda.mass_matrix(q)
        np.testing.assert_allclose(D, D.T, atol=1e-12)
        assert np.linalg.eigvalsh(D).min() > 0
        dD = (panda.mass_matrix(q + h * dq) - panda.mass_matrix(q - h * dq)) / (2 * h)
        N = dD - 2 * panda.coriolis(q, dq)
        np.testing.assert_allclose(N + N.T, 0.0, atol=1e-6)


def test_unforced_frictionless_panda_conserves_energy(panda):
    idle = da.Controller(panda, terms=(), name="idle")
    q0 = np.array([0.0, -0.3, 0.0, -2.0, 0.0, 1.8, 0.8])
    ref = da.Sinusoid(7, amplitude=0.0, offset=q0)
    res = da.simulate(da.Plant(panda), idle, ref, t_final=0.4, dt=1e-3, q0=q0, dq0=np.full(7, 0.5))
    assert res.ok and np.ptp(res.q[:, 1]) > 0.05
    energy = np.array([panda.kinetic_energy(q, dq) + panda.potential_energy(q) for q, dq in zip(res.q, res.dq)])
    assert np.abs(energy - energy[0]).max() < 1e-8 * max(1.0, abs(energy[0]))


def test_paper_urdf_equals_the_analytic_arm():
    pm, tl = PinocchioModel.paper_arm(), da.TwoLinkArm.paper()
    for q, dq, v, a in (tuple(np.random.default_rng(3 + i).uniform(-3, 3, 2) for _ in range(4)) for i in range(20)):
        np.testing.assert_allclose(pm.mass_matrix(q), tl.mass_matrix(q), rtol=0, atol=1e-10)
        np.testing.assert_allclose(pm.coriolis(q, dq), tl.coriolis(q, dq), rtol=0, atol=1e-10)
        np.testing.assert_allclose(pm.gravity(q), tl.gravity(q), rtol=0, atol=1e-10)
        Yp, y0p = pm.regressor(q, dq, v, a)
        Yt, y0t = tl.regressor(q, dq, v, a)
        np.testing.assert_allclose(Yp @ pm.params + y0p, Yt @ tl.params + y0t, rtol=0, atol=1e-10)
        assert pm.potential_energy(q) - pm.potential_energy(np.zeros(2)) == pytest.approx(
            tl.potential_energy(q) - tl.potential_energy(np.zeros(2)), abs=1e-10)


def test_paper_closed_loop_is_the_same_on_both_models():
    """The paper's scenario (shortened: the Python loop of a URDF plant runs about 1x real time)
    gives the same metrics with the Pinocchio plant as with the analytic one."""
    sc = da.paper_scenario(t_final=2.0, controllers=("dual", "ctc"))
    pin_plant = da.Plant(PinocchioModel.paper_arm(), sc.plant.friction)
    for name in ("dual", "ctc"):
        a = da.compute_metrics(sc.simulate(name))
        b = da.compute_metrics(da.simulate(pin_plant, sc.controller(name), sc.reference, t_final=2.0, q0=sc.q0))
        for ja, jb in zip(a.joints, b.joints):
            for k in METRIC_NAMES:
                va, vb = getattr(ja, k), getattr(jb, k)
                assert (va is None and vb is None) or abs(va - vb) <= 1e-9 * max(1.0, abs(va)), (name, k, va, vb)


def test_controllers_run_on_a_urdf_model():
    """The dual adaptive controller on its own Pinocchio model (20 parameters), unchanged code."""
    pm = PinocchioModel.paper_arm()
    nominal = pm.with_params(0.7 * pm.params)
    c = da.dual_adaptive(nominal)
    r = da.simulate(da.Plant(pm, da.ViscousCoulomb(0.5, 0.2, n=2)), c, da.Sinusoid(2), t_final=1.0, q0=[0.5, 0.5])
    assert r.ok and r.a_hat.shape == (1001, 20)
    assert np.abs(r.e[-1]).max() < 0.05 and np.abs(r.a_hat[-1] - r.a_hat[0]).max() > 0.1


def test_a_failure_inside_pinocchio_is_raised_not_returned_as_nan(monkeypatch):
    """The compiled loop reaches Pinocchio through C callbacks; an exception there fills the
    output with NaN inside the loop and is raised by simulate (and by Controller.output) once."""
    pm = PinocchioModel.paper_arm(dynamics="pinocchio")
    c = da.dual_adaptive(pm.with_params(0.7 * pm.params))
    plant = da.Plant(pm, da.ViscousCoulomb(0.5, 0.2, n=2))

    def broken(*args):
        raise ArithmeticError("injected")

    monkeypatch.setattr(pm._py, "regressor_halves", broken)
    with pytest.raises(RuntimeError, match="Pinocchio failed.*injected"):
        da.simulate(plant, c, da.Sinusoid(2), t_final=0.01, q0=[0.5, 0.5])
    state = c.initial_state()
    with pytest.raises(RuntimeError, match="injected"):
        c.output(np.zeros(2), np.zeros(2), state, np.zeros(2), np.zeros(2), np.zeros(2))
    rt = da.RealTimeController(c, 1e-3)
    with pytest.raises(RuntimeError, match="injected"):
        rt.step(0.0, np.zeros(2), np.zeros(2), state, np.zeros(2), np.zeros(2), np.zeros(2))
    monkeypatch.undo()
    r = da.simulate(plant, c, da.Sinusoid(2), t_final=0.01, q0=[0.5, 0.5])  # nothing left pending
    assert r.ok and np.all(np.isfinite(r.tau))


@pytest.mark.parametrize("kernel, call", [
    ("mass", lambda m: m.mass_matrix(np.zeros(2))),
    ("coriolis", lambda m: m.coriolis(np.zeros(2), np.ones(2))),
    ("gravity", lambda m: m.gravity(np.zeros(2))),
    ("regressor_halves", lambda m: m.regressor(np.zeros(2), np.ones(2), np.ones(2), np.ones(2))),
    ("forward", lambda m: da.simulate(da.Plant(m), da.computed_torque(m), da.Sinusoid(2), t_final=0.01)),
])
def test_every_kernel_failure_is_raised_where_it_happens(monkeypatch, kernel, call):
    """Not left pending for a later, unrelated call (the models of one URDF share kernels)."""
    pm = PinocchioModel.paper_arm(dynamics="pinocchio")
    other = pm.with_params(pm.params)  # same structure: the same compiled kernels

    def broken(*args):
        raise ArithmeticError(f"{kernel} injected")

    monkeypatch.setattr(pm._py, kernel, broken)
    with pytest.raises(RuntimeError, match=f"{kernel} injected"):
        call(pm)
    monkeypatch.undo()
    assert np.all(np.isfinite(other.mass_matrix(np.zeros(2))))  # nothing pending


def test_an_interrupt_inside_pinocchio_is_raised_as_it_is(monkeypatch):
    """Ctrl-C cannot cross the C callback; it is raised unchanged once the call returns."""
    pm = PinocchioModel.paper_arm(dynamics="pinocchio")

    def interrupted(*args):
        raise KeyboardInterrupt

    monkeypatch.setattr(pm._py, "mass", interrupted)
    with pytest.raises(KeyboardInterrupt):
        pm.mass_matrix(np.zeros(2))


def test_compiled_and_python_kernels_agree(panda_callbacks):
    """The compiled kernels (callbacks on addresses, (dq +- dq_r)/2 staged in Y's memory) and the
    Python ones (used when numba is disabled) compute the same D, C, G, regressor and ABA."""
    panda = panda_callbacks
    py, k = panda._py, panda.kernels
    a, c = panda.params, panda.constants
    for q, dq, v, w in _states(panda, 3, count=4):
        Yc, y0c, Yp, y0p = np.empty((7, 70)), np.full(7, 9.0), np.empty((7, 70)), np.full(7, 9.0)
        k.regressor(q, dq, v, w, c, Yc, y0c)
        py.regressor(q, dq, v, w, c, Yp, y0p)
        np.testing.assert_allclose(Yc, Yp, rtol=1e-13, atol=1e-12)
        assert not y0c.any() and not y0p.any()
        ddc, ddp = np.empty(7), np.empty(7)
        assert k.forward(q, dq, w, a, c, ddc) and py.forward(q, dq, w, a, c, ddp)
        np.testing.assert_allclose(ddc, ddp, rtol=1e-13, atol=1e-12)
        for name, shape, args in (("mass", (7, 7), (q, a, c)), ("coriolis", (7, 7), (q, dq, a, c)),
                                  ("gravity", (7,), (q, a, c))):
            oc, op = np.empty(shape), np.empty(shape)
            getattr(k, name)(*args, oc)
            getattr(py, name)(*args, op)
            np.testing.assert_allclose(oc, op, rtol=1e-13, atol=1e-12)


def test_compiled_kernels_refuse_arrays_of_the_wrong_size_or_layout():
    """The callbacks read memory by address: a kernel checks sizes and contiguity first."""
    pm = PinocchioModel.paper_arm(dynamics="pinocchio")
    k, a, c = pm.kernels, pm.params, pm.constants
    D = np.empty((2, 2))
    k.mass(np.zeros(2), a, c, D)
    np.testing.assert_allclose(D, pm.mass_matrix(np.zeros(2)))
    with pytest.raises(ValueError, match="model's sizes"):
        k.mass(np.zeros(3), a, c, D)
    with pytest.raises(ValueError, match="model's sizes"):
        k.mass(np.zeros(4)[::2], a, c, D)
    with pytest.raises(ValueError, match="model's sizes"):
        k.regressor(np.zeros(2), np.zeros(2), np.zeros(2), np.zeros(2), c, np.empty((2, 19)), np.empty(2))
    with pytest.raises(ValueError, match="model's sizes"):
        k.gravity(np.zeros(2, dtype=np.float32), a, c, np.empty(2))
    ddq = np.empty(2)
    ddq.setflags(write=False)
    with pytest.raises(Exception):  # numba refuses to write a read-only output (TypingError)
        k.forward(np.zeros(2), np.zeros(2), np.zeros(2), a, c, ddq)
    # the callbacks' addresses come from c: anything but a PinocchioModel's constants is refused
    # before an address is called
    for bad in (np.zeros(1), np.zeros(8), np.r_[c[:-1], 1.0]):
        with pytest.raises(ValueError, match="not a PinocchioModel's"):
            k.mass(np.zeros(2), a, bad, D)


def test_models_of_one_structure_share_their_callbacks_and_constants():
    pm = PinocchioModel.paper_arm(dynamics="pinocchio")
    other = pm.with_params(pm.params * 1.1)
    assert other.constants is pm.constants and other.kernels is pm.kernels
    c = pm.constants
    assert c.shape == (8,) and not c.flags.writeable and (c[0], c[1]) == (2, 20)
    assert all(v > 0 and v == int(v) for v in c[2:7])  # addresses, exact


def test_constants_never_dangle_here_and_never_reach_another_process():
    """The constants hold callback addresses: a copy stays valid in this process after its model
    is gone (the callbacks live as long as the process), and neither the constants nor a law
    holding them can be pickled (in another process the addresses would point anywhere)."""
    import gc
    import pickle

    pm = PinocchioModel(PinocchioModel.paper_arm().pinocchio_model, dynamics="pinocchio")  # of its own, not shared
    q = np.array([0.3, -0.4])
    D_ref, a = pm.mass_matrix(q), pm.params.copy()
    copies = (pm.constants.copy(), np.array(pm.constants))
    law = da.dual_adaptive(pm).law
    kernels = pm.kernels
    del pm
    gc.collect()
    for c in copies:
        D = np.empty((2, 2))
        kernels.mass(q, a, c, D)
        np.testing.assert_allclose(D, D_ref, rtol=1e-14)
    for obj in (law.constants, law):
        for protocol in range(pickle.HIGHEST_PROTOCOL + 1):
            with pytest.raises(TypeError, match="callback addresses and cannot be pickled"):
                pickle.dumps(obj, protocol=protocol)


@pytest.mark.parametrize("dynamics", ["compiled", "pinocchio"])
def test_a_second_process_loads_the_urdf_closed_loop_from_the_cache(tmp_path, dynamics):
    """The machine code holds no address of this process (the tree's arrays, or the callbacks'
    addresses, are read from the model's constants), so the loop is cached on disk like the
    two-link arm's, and the next process loads it instead of compiling it again (~10 s)."""
    import os

    snippet = (
        "import dualadapt as da\n"
        "from dualadapt.models.pinocchio_model import PinocchioModel\n"
        "from dualadapt.simulate import loop_function\n"
        f"arm = PinocchioModel.paper_arm(dynamics={dynamics!r})\n"
        "sc = da.paper_scenario(controllers=('dual',), t_final=0.05)\n"
        "plant = da.Plant(arm, sc.plant.friction)\n"
        "c = da.dual_adaptive(arm.with_params(0.7 * arm.params))\n"
        "r = da.simulate(plant, c, sc.reference, t_final=0.05, q0=sc.q0)\n"
        "f = loop_function(plant, c, sc.reference)\n"
        "print(r.status.name, sum(f.stats.cache_hits.values()), sum(f.stats.cache_misses.values()), r.q[-1].tolist())\n"
    )
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path))
    runs = [subprocess.run([sys.executable, "-c", snippet], env=env, capture_output=True, text=True, check=True)
            .stdout.split(maxsplit=3) for _ in range(2)]
    assert runs[0][:3] == ["OK", "0", "1"]  # compiled (and saved)
    assert runs[1][:3] == ["OK", "1", "0"]  # loaded, not compiled
    assert runs[0][3] == runs[1][3]  # the same answer, with the second process's callbacks


def test_bad_inputs_are_named():
    with pytest.raises(ValueError, match="no joint 'elbow' to lock"):
        PinocchioModel.from_example_robot("panda", locked_joints=("elbow",))
    pm = PinocchioModel.paper_arm()
    bad = pm.params.copy()
    bad[10] = -1.0
    with pytest.raises(ValueError, match=r"joint2.m \(mass\) must be > 0"):
        pm.with_params(bad)
    with pytest.raises(FileNotFoundError, match="does not exist"):
        PinocchioModel.from_urdf("/nonexistent/robot.urdf")


def test_core_does_not_import_pinocchio_and_says_what_to_install():
    code = ("import sys, dualadapt as da; da.paper_scenario(t_final=0.01).run(); "
            "assert 'pinocchio' not in sys.modules, 'core imported pinocchio'\n"
            "sys.modules['pinocchio'] = None\n"
            "from dualadapt.models.pinocchio_model import PinocchioModel\n"
            "try:\n    PinocchioModel.paper_arm()\nexcept ImportError as e:\n    print(e)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert "pip install 'dualadapt[robots]'" in out


def test_panda_scenario_dual_beats_computed_torque_on_every_joint():
    """The built-in `panda` scenario (20 s, 7 joints, 70 parameters): the dual adaptive
    controller's steady-state error is below computed torque's with the same wrong model on
    every joint (measured ratios 4.9x to 11x)."""
    from dualadapt.config import load_scenario

    sc, _ = load_scenario("panda")
    res = sc.run()
    dual, ctc = (da.compute_metrics(res[n]) for n in ("dual", "ctc"))
    assert dual.status == "ok" and ctc.status == "ok"
    ratios = [c.rms_error_second_half / d.rms_error_second_half for d, c in zip(dual.joints, ctc.joints)]
    assert min(ratios) > 3.0, ratios


def test_panda_sweep_and_shared_compilation(tmp_path):
    """A sweep on the panda scenario runs (its resolved document is valid), and models of one
    robot share compiled kernels, so a rebuilt scenario does not compile again."""
    from dualadapt.config import load_scenario
    from dualadapt.studies import montecarlo as mc

    sc1, doc = load_scenario("panda", ["t_final=0.05"])
    sc2, _ = load_scenario("panda", ["t_final=0.05"])
    assert sc1.plant.model.kernels is sc2.plant.model.kernels
    assert sc1.controller("dual").model.kernels is sc1.plant.model.kernels
    s = mc.make_spec(doc, vary=["controllers.dual.gains.gamma=0.01,0.02"])
    rows = mc.run_study(s, tmp_path / "sweep", workers=1)
    assert len(rows) == 4 and all(r["status"] == "ok" for r in rows)
    with pytest.raises(mc.StudyError, match="URDF robot's own parameters"):
        mc.make_spec(doc, n=2, perturb=["robot.gravity=normal:1.0:abs"])


def test_point_mass_links_and_bad_robot_inputs(tmp_path):
    text = (Path(paper_urdf()).read_text().replace('iyy="0.1272727272727272" iyz="0" izz="0.1272727272727272"',
                                 'iyy="0" iyz="0" izz="0"')
            .replace('ixx="0.01" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"',
                     'ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"'))
    urdf = tmp_path / "point.urdf"
    urdf.write_text(text)
    m = PinocchioModel.from_urdf(urdf, gravity=[0, -9.81, 0])
    m.with_params(0.7 * m.params)  # a point mass is a physical body
    with pytest.raises(FileNotFoundError, match="not a file"):
        PinocchioModel.from_urdf(tmp_path)
    with pytest.raises(ValueError, match="leaves no joint to control"):
        PinocchioModel.from_urdf(urdf, locked_joints=("joint1", "joint2"))
    with pytest.raises(ValueError, match="no joint 'universe' to lock"):
        PinocchioModel.from_urdf(urdf, locked_joints=("universe",))


def test_computed_torques_regressor_is_one_pinocchio_call_with_the_same_answer(monkeypatch):
    """dq_r = dq (computed torque's model): the second half of the regressor is zero, so one
    Pinocchio call gives it, equal to the two-call difference to the bit."""
    import pinocchio as pin

    pm = PinocchioModel.from_example_robot("panda", locked_joints=("panda_finger_joint1", "panda_finger_joint2"),
                                           dynamics="pinocchio")
    rng = np.random.default_rng(3)
    q, dq, a = rng.uniform(-1, 1, (3, 7))
    calls = []
    real = pin.computeJointTorqueRegressor
    monkeypatch.setattr(pin, "computeJointTorqueRegressor", lambda *args: calls.append(1) or real(*args))
    Y, y0 = pm.regressor(q, dq, dq, a)
    assert len(calls) == 1
    two = np.empty_like(Y)
    pm._py.regressor_halves(q, dq, np.zeros(7), a, two)  # (the general path: R(q, dq, a) - R_0(q, 0, 0))
    assert len(calls) == 3
    np.testing.assert_array_equal(Y, two)
    Y2, _ = pm.regressor(q, dq, dq + 0.1, a)  # dq_r != dq: both calls
    assert len(calls) == 5 and not np.array_equal(Y2, Y)


def test_a_urdf_without_a_movable_joint_is_refused_by_name(tmp_path):
    from dualadapt.models.pinocchio_model import PinocchioModel

    inertial = '<inertial><mass value="1"/><inertia ixx="0.1" iyy="0.1" izz="0.1" ixy="0" ixz="0" iyz="0"/></inertial>'
    path = tmp_path / "fixed.urdf"
    path.write_text(f'<robot name="fixed"><link name="base">{inertial}</link><link name="tip">{inertial}</link>'
                    '<joint name="j" type="fixed"><parent link="base"/><child link="tip"/></joint></robot>')
    with pytest.raises(ValueError, match="the robot has no movable joint"):
        PinocchioModel.from_urdf(path)
