"""Identification from logs: the physical-consistency tools, the sigmoid friction, the log's checks,
and the fits on a simulated Panda log whose truth is known (panda-gaz: the example-robot-data Panda
with the friction Gaz et al. identified, 20 s on a Fourier excitation, a 19-bit encoder, torque
noise of 0.05 N m, jittered stamps)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

pin = pytest.importorskip("pinocchio")
pytest.importorskip("cvxpy")

from click.testing import CliRunner  # noqa: E402

from dualadapt.cli import main  # noqa: E402
from dualadapt.config import load_scenario  # noqa: E402
from dualadapt.config.builtin import _PANDA_Q0  # noqa: E402
from dualadapt.friction import SigmoidFriction, friction_builder  # noqa: E402
from dualadapt.identification import LogError, RobotLog, identify, load_log, simulated_log  # noqa: E402
from dualadapt.identification.log import checked  # noqa: E402
from dualadapt.learning import ExcitationLimits, fourier_reference  # noqa: E402
from dualadapt.models.physical import (  # noqa: E402
    from_log_cholesky,
    min_pseudo_inertia_eigenvalues,
    nonphysical_bodies,
    params_from_pseudo_inertia,
    pseudo_inertia,
    to_log_cholesky,
)

LIMITS = ExcitationLimits(centre=_PANDA_Q0, q_range=0.8, dq_max=1.0, ddq_max=3.0)


@pytest.fixture(scope="module")
def panda():
    sc, _ = load_scenario("panda-gaz", [], ())
    return sc.plant.model, sc.plant.friction


@pytest.fixture(scope="module")
def panda_log(panda):
    model, friction = panda
    ref = fourier_reference(7, limits=LIMITS, period=10.0, seed=1)
    return simulated_log(model, friction, ref, t_final=20.0, encoder_bits=19, torque_noise=0.05, jitter=0.2, seed=2)


@pytest.fixture(scope="module")
def identified(panda, panda_log):
    model, friction = panda
    return identify(model, panda_log, friction="sigmoid", plant_friction=friction, robot="panda-gaz")


# -- physical consistency --------------------------------------------------------------------------
def test_the_pseudo_inertia_and_the_parameters_are_each_others_inverse(panda):
    p = panda[0].params.reshape(-1, 10)
    J = pseudo_inertia(p)
    assert np.allclose(J, np.swapaxes(J, 1, 2))
    assert np.allclose(params_from_pseudo_inertia(J), p, rtol=0, atol=1e-14)
    # the second moment of a point mass m at c: m [c c^T c; c^T 1]
    m, c = 2.0, np.array([0.1, -0.2, 0.3])
    point = np.concatenate([[m], m * c, [m * (c[1] ** 2 + c[2] ** 2), -m * c[0] * c[1], m * (c[0] ** 2 + c[2] ** 2),
                                         -m * c[0] * c[2], -m * c[1] * c[2], m * (c[0] ** 2 + c[1] ** 2)]])
    assert np.allclose(pseudo_inertia(point)[0], m * np.outer(np.append(c, 1), np.append(c, 1)))
    assert nonphysical_bodies(point).size == 0  # semi-definite: physical


def test_log_cholesky_is_pinocchios_and_every_value_is_a_physical_body(panda):
    p = panda[0].params.reshape(-1, 10)
    theta = to_log_cholesky(p)
    for b in range(p.shape[0]):
        assert np.allclose(pin.LogCholeskyParameters(theta[b]).toDynamicParameters(), p[b], rtol=0, atol=1e-13)
    assert np.allclose(from_log_cholesky(theta), p, rtol=0, atol=1e-13)
    rng = np.random.default_rng(0)
    any_theta = rng.normal(scale=2.0, size=(500, 10))
    assert np.all(min_pseudo_inertia_eigenvalues(from_log_cholesky(any_theta)) > 0)
    bad = p.copy()
    bad[3, 0] = -1.0  # a negative mass
    with pytest.raises(ValueError, match="body 4: its pseudo-inertia is not positive definite"):
        to_log_cholesky(bad)
    assert nonphysical_bodies(bad).tolist() == [3]


# -- the sigmoid friction --------------------------------------------------------------------------
def test_the_sigmoid_friction_is_linear_in_its_amplitude_and_dissipates():
    f = SigmoidFriction.panda()
    rng = np.random.default_rng(1)
    for v in rng.normal(scale=1.5, size=(50, 7)):
        F = f(v)
        assert np.allclose(F, f.amplitude * f.column(v), rtol=0, atol=1e-14)
        assert np.all(F * v >= 0)  # it opposes the motion (the sign of F is the sign of dq)
    assert np.array_equal(f(np.zeros(7)), np.zeros(7))
    fast = f(np.full(7, 50.0))  # saturated: A (1 - sigma(alpha phi))
    assert np.allclose(fast, f.amplitude * (1 - 1 / (1 + np.exp(-f.steepness * f.offset))))
    assert np.isfinite(f(np.full(7, 1e6))).all() and np.isfinite(f(np.full(7, -1e6))).all()


def test_the_panda_friction_is_refused_on_another_arm():
    _, build = friction_builder("panda_gaz")
    assert build({}, 7) == SigmoidFriction.panda()
    with pytest.raises(ValueError, match="the Panda's \\(7 joints\\); this robot has 2"):
        build({}, 2)
    with pytest.raises(ValueError, match="steepness must be > 0"):
        SigmoidFriction([1.0], [0.0], [0.0])


# -- the fits on a log whose truth is known -----------------------------------------------------------
def test_the_consistent_fit_recovers_the_panda_from_its_log(panda, identified):
    model, friction = panda
    truth = np.concatenate([model.params, friction.amplitude])
    fit = identified.fits["consistent"]
    assert identified.rank == identified.structural_rank == 51
    assert identified.identifiable_error(fit.x, truth) < 0.005  # the identifiable parameters within 0.5 %
    amp = np.array(fit.friction["amplitude"])
    assert np.max(np.abs(amp / friction.amplitude - 1)) < 0.03  # friction amplitudes within 3 %
    assert fit.physical and np.all(fit.min_eigenvalues > 0)  # every body consistent
    # held out at the noise floor: no more than the true parameters leave there (the filtered noise)
    truth_fit = identified.fits["urdf"]
    assert np.allclose(truth_fit.x, truth)
    assert np.all(fit.residual_held_out <= 1.3 * truth_fit.residual_held_out)
    assert np.all(truth_fit.residual_held_out < 0.05 / 5)  # 0.05 N m of noise, through the low-pass
    # the unconstrained fit explains the log as well, with bodies no rigid body has
    free = identified.fits["unconstrained"]
    assert np.all(free.residual_fitted <= 1.01 * fit.residual_fitted)  # (its weighted sum is the least)
    assert not free.physical


def test_the_signals_are_resampled_filtered_and_named(identified):
    sig = identified.signals
    assert sig.resampled and not sig.velocity_measured and sig.cutoff_chosen
    steps = np.diff(sig.t)
    assert np.ptp(steps) < 1e-12 and abs(steps[0] - 1e-3) < 1e-6  # one step, the stamps' median
    assert 2.0 <= sig.cutoff <= 0.2 * sig.rate
    doc = identified.as_json()
    assert set(doc["fits"]) == {"urdf", "unconstrained", "consistent"}
    assert doc["samples"]["fitted"] + doc["samples"]["held_out"] == sig.n_samples
    assert len(doc["fits"]["consistent"]["inertial"]) == 70
    assert len(doc["fits"]["consistent"]["min_pseudo_inertia_eigenvalue"]) == 7
    json.dumps(doc)  # (plain numbers only)


def test_a_friction_model_that_is_not_the_logs_leaves_a_residual(panda, panda_log, identified):
    ident = identify(panda[0], panda_log, friction="viscous_coulomb", robot="panda-gaz")
    assert np.mean(ident.fits["consistent"].residual_held_out) > 3 * np.mean(
        identified.fits["consistent"].residual_held_out)
    assert np.all(np.array(ident.fits["consistent"].friction["viscous"]) >= 0)
    assert np.all(np.array(ident.fits["consistent"].friction["coulomb"]) >= 0)


# -- logs refused, naming the fault ----------------------------------------------------------------------
JOINTS = tuple(f"panda_joint{i}" for i in range(1, 8))


def _small(n=400, seed=0):
    rng = np.random.default_rng(seed)
    t = 1e-3 * np.arange(n)
    return t, 0.1 * rng.normal(size=(n, 7)), rng.normal(size=(n, 7))


@pytest.mark.parametrize("fault, message", [
    ("nan", "'q' is not finite"),
    ("backwards", "time goes backwards at sample 5"),
    ("repeat", "time repeats at sample 5"),
    ("degrees", "are its positions in degrees"),
])
def test_a_bad_log_is_refused_with_its_fault(fault, message):
    t, q, tau = _small()
    if fault == "nan":
        q[7, 2] = np.nan
    elif fault == "backwards":
        t[5] = t[4] - 1e-4
    elif fault == "repeat":
        t[5] = t[4]
    else:
        q[:, 1] = np.degrees(np.linspace(-1.0, 1.0, t.size))
    with pytest.raises(LogError, match=message):
        checked(RobotLog(t, q, tau, None, JOINTS, "log"))


def test_a_csv_log_reads_by_index_or_by_joint_name_and_refuses_wrong_columns(tmp_path):
    t, q, tau = _small()
    for names in ([f"{i + 1}" for i in range(7)], list(JOINTS)):
        head = ["t"] + [f"q_{n}" for n in names] + [f"tau_{n}" for n in names] + ["extra"]
        path = tmp_path / "log.csv"
        np.savetxt(path, np.column_stack([t, q, tau, t]), delimiter=",", header=",".join(head), comments="")
        log = load_log(path, JOINTS)
        assert np.allclose(log.q, q) and np.allclose(log.tau, tau) and log.dq is None
    path = tmp_path / "short.csv"
    head = ["t"] + [f"q_{i + 1}" for i in range(6)] + [f"tau_{i + 1}" for i in range(6)]
    np.savetxt(path, np.column_stack([t, q[:, :6], tau[:, :6]]), delimiter=",", header=",".join(head), comments="")
    with pytest.raises(LogError, match=r"the robot has 7 joints .* it has q_1, q_2, q_3, q_4, q_5, q_6$"):
        load_log(path, JOINTS)
    path = tmp_path / "names.csv"
    head = ["t"] + [f"q_elbow{i}" for i in range(7)] + [f"tau_{i + 1}" for i in range(7)]
    np.savetxt(path, np.column_stack([t, q, tau]), delimiter=",", header=",".join(head), comments="")
    with pytest.raises(LogError, match="unknown joint names elbow0"):
        load_log(path, JOINTS)
    with pytest.raises(LogError, match="unknown log format '.txt'"):
        (tmp_path / "log.txt").write_text("1 2 3\n")
        load_log(tmp_path / "log.txt", JOINTS)


def test_an_npz_log_reorders_its_joints_by_name(tmp_path):
    t, q, tau = _small()
    order = [6, 5, 4, 3, 2, 1, 0]
    np.savez(tmp_path / "log.npz", t=t, q=q[:, order], tau=tau[:, order], joint_names=np.array(JOINTS)[order])
    log = load_log(tmp_path / "log.npz", JOINTS)
    assert np.array_equal(log.q, q) and np.array_equal(log.tau, tau)
    np.savez(tmp_path / "wrong.npz", t=t, q=q[:, :5], tau=tau[:, :5])
    with pytest.raises(LogError, match="the log has 5 joints in 'q', the robot 7"):
        load_log(tmp_path / "wrong.npz", JOINTS)


def test_a_log_too_short_or_too_poor_is_refused_naming_what_it_leaves_unexcited(panda):
    model, friction = panda
    ref = fourier_reference(7, limits=LIMITS, period=10.0, seed=1)
    short = simulated_log(model, friction, ref, t_final=1.0, seed=0)
    with pytest.raises(LogError, match="too short for identification"):
        identify(model, short, friction="sigmoid", plant_friction=friction)
    # only the last joint moves: most of the arm is never excited
    still = ExcitationLimits(centre=_PANDA_Q0, q_range=[1e-9] * 6 + [0.8], dq_max=1.0, ddq_max=3.0)
    poor = simulated_log(model, friction, fourier_reference(7, limits=still, period=5.0), t_final=8.0, seed=0)
    with pytest.raises(LogError, match=r"does not excite the robot enough .* rank \d+, the robot's is 51"):
        identify(model, poor, friction="sigmoid", plant_friction=friction)


# -- the command ------------------------------------------------------------------------------------------
def test_identify_writes_its_folder_and_refuses_a_bad_log_writing_nothing(tmp_path, panda_log):
    log_path = panda_log.save_npz(tmp_path / "panda.npz")
    out = tmp_path / "id"
    res = CliRunner().invoke(main, ["identify", "panda-gaz", "--log", str(log_path), "--out", str(out),
                                    "--no-figures"])
    assert res.exit_code == 0, res.output
    assert "rank 51" in res.output and "consistent: 0" in res.output
    doc = json.loads((out / "identified.json").read_text())
    assert doc["robot"] == "panda-gaz" and doc["joints"] == list(JOINTS)
    assert doc["fits"]["consistent"]["friction"]["model"] == "sigmoid"
    assert min(doc["fits"]["consistent"]["min_pseudo_inertia_eigenvalue"]) > 0
    assert (out / "residuals.csv").read_text().count("\n") == 1 + 3 * 7
    assert "model_params" in (out / "identified.toml").read_text()
    assert (out / "report.html").is_file()
    # the fragment is a scenario's: the consistent fit as a controller's model and the plant's friction
    import tomllib

    frag = tomllib.loads((out / "identified.toml").read_text())
    assert frag["friction"]["model"] == "sigmoid" and len(frag["controllers"][0]["model_params"]) == 70
    # the URDF gives the identified parameters back, the fingers locked as the scenario locks them
    from dualadapt.models.pinocchio_model import PinocchioModel

    fingers = ("panda_finger_joint1", "panda_finger_joint2")
    back = PinocchioModel.from_urdf(out / "identified.urdf", locked_joints=fingers)
    assert back.joint_names == JOINTS
    np.testing.assert_allclose(back.params, doc["fits"]["consistent"]["inertial"], rtol=0, atol=1e-12)
    mujoco = pytest.importorskip("mujoco")
    mj = mujoco.MjModel.from_xml_path(str(out / "identified.xml"))
    masses = [doc["fits"]["consistent"]["inertial"][10 * i] for i in range(7)]
    bodies = [mj.jnt_bodyid[mujoco.mj_name2id(mj, mujoco.mjtObj.mjOBJ_JOINT, j)] for j in JOINTS]
    np.testing.assert_allclose(mj.body_mass[bodies], masses, rtol=1e-5)  # (MuJoCo writes 6 digits)

    t, q, tau = _small()
    q[3, 0] = math.nan
    bad = tmp_path / "bad.npz"
    np.savez(bad, t=t, q=q, tau=tau)
    res = CliRunner().invoke(main, ["identify", "panda-gaz", "--log", str(bad), "--out", str(tmp_path / "no")])
    assert res.exit_code == 2 and "not finite" in res.output and "Traceback" not in res.output
    assert not (tmp_path / "no").exists()
    res = CliRunner().invoke(main, ["identify", "paper", "--log", str(bad), "--out", str(tmp_path / "no")])
    assert res.exit_code == 2 and "needs a URDF robot" in res.output


# -- replay: the online estimator on the same log ---------------------------------------------------------
@pytest.fixture(scope="module")
def replayed(panda):
    from dualadapt.identification.replay import replay

    model, friction = panda
    ref = fourier_reference(7, limits=LIMITS, period=10.0, seed=1)
    log = simulated_log(model, friction, ref, t_final=12.0, encoder_bits=19, torque_noise=0.05, velocity=True,
                        seed=3)
    return replay(model, log, friction="sigmoid", plant_friction=friction, initial=model.perturbed(0.2, 1).params)


def test_replay_learns_online_from_a_wrong_start_keeping_every_body_physical(replayed):
    # every recorded estimate a physical body (the log-Cholesky coordinates), none merely checked
    assert replayed.nonphysical_samples == 0
    assert min(min_pseudo_inertia_eigenvalues(x[:70]).min() for x in replayed.x) > 0
    batch = replayed.batch.fits["consistent"]
    # from 20 % off, the estimate at the end of the fitted part predicts the held-out torque
    # below the torque noise (0.05 N m) and within 3x of the batch fit on the same log
    assert np.all(replayed.residual_held_out < 0.03)
    assert np.all(replayed.residual_held_out <= 3.0 * batch.residual_held_out)
    start = replayed.x[0]
    assert np.mean(replayed.prediction_error[-20:]) < 0.2 * np.max(replayed.prediction_error[1:50])
    assert not np.allclose(start, replayed.final)
    doc = replayed.as_json()
    assert doc["online"]["nonphysical_samples"] == 0 and "batch_consistent" in doc
    json.dumps(doc)


def test_replay_refuses_a_controller_the_robot_has_not(tmp_path, panda_log):
    log_path = panda_log.save_npz(tmp_path / "panda.npz")
    res = CliRunner().invoke(main, ["replay", "panda-gaz", "--log", str(log_path), "--controller", "nope",
                                    "--out", str(tmp_path / "r")])
    assert res.exit_code == 2 and "has no such controller; it has dual, ctc" in res.output
    assert not (tmp_path / "r").exists()


# -- ROS bags ----------------------------------------------------------------------------------------------
def _write_bag(path, kind, t, q, dq, tau, names):
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC if kind == "ros1" else Stores.ROS2_HUMBLE)
    JointState, Header, Time = (ts.types[k] for k in ("sensor_msgs/msg/JointState", "std_msgs/msg/Header",
                                                      "builtin_interfaces/msg/Time"))
    if kind != "ros1":
        from rosbags.rosbag2 import StoragePlugin, Writer

        storage = StoragePlugin.MCAP if kind == "ros2_mcap" else StoragePlugin.SQLITE3
        writer, serialize = Writer(path, version=8, storage_plugin=storage), ts.serialize_cdr
    else:
        from rosbags.rosbag1 import Writer

        writer, serialize = Writer(path), ts.serialize_ros1
    with writer:
        conn = writer.add_connection("/joint_states", JointState.__msgtype__, typestore=ts)
        for k in range(t.size):
            sec, nsec = int(t[k]), int(round((t[k] - int(t[k])) * 1e9))
            header = Header(stamp=Time(sec=sec, nanosec=nsec), frame_id="") if kind != "ros1" else \
                Header(seq=k, stamp=Time(sec=sec, nanosec=nsec), frame_id="")
            msg = JointState(header=header, name=list(names), position=np.ascontiguousarray(q[k]),
                             velocity=np.ascontiguousarray(dq[k]), effort=np.ascontiguousarray(tau[k]))
            writer.write(conn, int(t[k] * 1e9) + 1, serialize(msg, JointState.__msgtype__))


@pytest.mark.parametrize("kind", ["ros1", "ros2", "ros2_mcap"])
def test_a_ros_bag_of_joint_states_is_a_log(tmp_path, kind):
    pytest.importorskip("rosbags")
    t, q, tau = _small(200)
    t = t + 100.0
    dq = np.gradient(q, t, axis=0)
    # the message carries the fingers too, and the robot's joints in another order
    names = ["panda_finger_joint1"] + list(JOINTS[::-1])
    order = [JOINTS.index(n) for n in names[1:]]
    pad = lambda a: np.column_stack([np.full(t.size, 0.04), a[:, order]])  # noqa: E731
    path = tmp_path / ("log.bag" if kind == "ros1" else "log")
    _write_bag(path, kind, t, pad(q), pad(dq), pad(tau), names)
    log = load_log(path, JOINTS)
    assert np.allclose(log.t, t, atol=1e-9) and np.allclose(log.q, q) and np.allclose(log.tau, tau)
    assert np.allclose(log.dq, dq)
    with pytest.raises(LogError, match="has no joint panda_jointX; it names panda_finger_joint1, panda_joint7"):
        load_log(path, JOINTS[:6] + ("panda_jointX",))


@pytest.mark.parametrize("fmt", ["csv", "parquet"])
def test_a_runs_time_series_is_a_log(tmp_path, fmt):
    from dualadapt.paper import paper_scenario

    res = paper_scenario().simulate("ctc", t_final=0.5)
    path = res.to_csv(tmp_path / "ctc.csv") if fmt == "csv" else res.to_parquet(tmp_path / "ctc.parquet")
    log = load_log(path, ("joint1", "joint2"))
    np.testing.assert_array_equal(log.t, res.t)
    np.testing.assert_allclose(log.q, res.q, rtol=1e-15)
    np.testing.assert_allclose(log.dq, res.dq, rtol=1e-15)
    np.testing.assert_allclose(log.tau, res.tau, rtol=1e-15)


# -- what a review found: the filters' identity, a still joint, URDF transmissions, real files' quirks -----
def test_the_replays_filtered_model_holds_for_the_true_parameters(panda):
    """W a + w0 = tau_f at every sample of a noise-free log, the moving start included: both sides
    filtered alike (the trapezoid rule), from the exact start."""
    from dualadapt.identification.regressor import FrictionColumns
    from dualadapt.identification.replay import _filtered_regressor

    model, friction = panda
    ref = fourier_reference(7, limits=LIMITS, period=10.0, seed=1)
    log = simulated_log(model, friction, ref, t_final=4.0, encoder_bits=None, velocity=True)
    x = np.concatenate([model.params, friction.amplitude])
    for lamf in (10.0, 50.0):
        W, w0, tf = _filtered_regressor(model, log.q, log.dq, log.tau,
                                        FrictionColumns("sigmoid", 7, friction.steepness, friction.offset), lamf, 1e-3)
        err = np.einsum("knm,m->kn", W, x) + w0 - tf
        assert np.max(np.abs(err)) < 2e-5 * np.max(np.abs(tf))


def test_a_joint_that_barely_moves_does_not_raise_the_cutoff():
    from dualadapt.identification import choose_cutoff

    t = 1e-3 * np.arange(20000)
    q = np.column_stack([0.5 * np.sin(0.6 * t + k) + 0.2 * np.sin(1.7 * t) for k in range(3)])
    alone = choose_cutoff(q, 1000.0)
    step = 2 * np.pi / 2**19
    still = np.round(1e-4 * np.sin(3.0 * t) / step) * step  # (a few encoder steps of noise-like motion)
    assert choose_cutoff(np.column_stack([q, still]), 1000.0) == pytest.approx(alone)
    assert 2.0 <= alone <= 5.0


def test_the_urdf_of_a_robot_with_transmissions_is_written_and_loads_back():
    from dualadapt.identification.robot_files import identified_urdf
    from dualadapt.models.pinocchio_model import PinocchioModel

    ur = PinocchioModel.from_example_robot("ur10")
    params = ur.perturbed(0.2, 3).params
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "ur10.urdf"
        path.write_text(identified_urdf(ur, params))
        np.testing.assert_allclose(PinocchioModel.from_urdf(path).params, params, rtol=0, atol=1e-12)


def test_logs_as_spreadsheets_and_other_tools_write_them(tmp_path):
    t, q, tau = _small()
    head = ["t"] + [f"q_{j}" for j in JOINTS] + [f"tau_{j}" for j in JOINTS]
    rows = "\n".join(",".join(f"{v:.17g}" for v in r) for r in np.column_stack([t, q, tau]))
    # an Excel BOM, numpy.savetxt's "# " and a text column beside the joints' are all read
    (tmp_path / "bom.csv").write_text("\ufeff" + ",".join(head + ["note"]) + "\n"
                                      + "\n".join(r + ",ok" for r in rows.split("\n")) + "\n", encoding="utf-8")
    (tmp_path / "hash.csv").write_text("# " + ",".join(head) + "\n" + rows + "\n")
    for name in ("bom.csv", "hash.csv"):
        assert np.allclose(load_log(tmp_path / name, JOINTS).q, q)
    # the robot's joints by name beside a gripper's: the gripper is ignored
    (tmp_path / "gripper.csv").write_text(",".join(head + ["q_panda_finger_joint1"]) + "\n"
                                          + "\n".join(r + ",0.04" for r in rows.split("\n")) + "\n")
    assert np.allclose(load_log(tmp_path / "gripper.csv", JOINTS).tau, tau)
    (tmp_path / "empty.csv").write_text(",".join(head) + "\n")
    with pytest.raises(LogError, match="no rows under it"):
        load_log(tmp_path / "empty.csv", JOINTS)
    np.savez(tmp_path / "twice.npz", t=t, q=q, tau=tau, joint_names=np.array(JOINTS[:6] + JOINTS[:1]))
    with pytest.raises(LogError, match="repeats a joint"):
        load_log(tmp_path / "twice.npz", JOINTS)
    np.save(tmp_path / "one.npy", q)
    (tmp_path / "one.npy").rename(tmp_path / "one.npz")
    with pytest.raises(LogError, match="not a NumPy .npz archive"):
        load_log(tmp_path / "one.npz", JOINTS)
    (tmp_path / "cut.npz").write_bytes((tmp_path / "twice.npz").read_bytes()[:200])
    with pytest.raises(LogError, match="not a NumPy .npz archive"):
        load_log(tmp_path / "cut.npz", JOINTS)
