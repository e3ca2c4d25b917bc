r"""MuJoCo as the plant's engine: the options (:class:`MujocoEngine`) and the compiled ``MjModel``
of a plant (:func:`build_mujoco`).

The MuJoCo model comes from one of three sources, and shares no code with the controller's model:

* **the two-link arm** (:class:`~dualadapt.TwoLinkArm`): an MJCF generated from a rigid-body
  realisation of its parameters (:func:`two_link_mjcf`);
* **a URDF robot** (:class:`~dualadapt.PinocchioModel`): the same URDF read by
  ``mujoco.MjSpec.from_file`` with its collision meshes, the locked joints removed (their bodies
  welded at zero, as Pinocchio's reduced model), every body's inertial set from the plant's
  parameter vector (so a Monte-Carlo sample's arm is the one MuJoCo simulates);
* **a user's MJCF file** (``mjcf=``), its inertials as they are; its joints must be the robot's.

Friction is the scenario's, in one of two forms:

* ``"exact"``: the scenario's friction law itself, added to ``qfrc_passive`` by a passive-force
  callback at every evaluation of the dynamics (every RK4 stage); the same law as the built-in
  plant, evaluated by the same compiled kernel;
* ``"native"``: MuJoCo's own joint ``damping`` (viscous) and ``frictionloss`` (dry friction as a
  soft constraint: near zero velocity its force takes whatever value in
  :math:`[-F_c, F_c]` resists the load, not :math:`F_c\,\mathrm{sign}(\dot q)`) for viscous +
  Coulomb friction; for LuGre friction, MuJoCo's actuator-level LuGre model: a passive
  ``dcmotor`` actuator on each joint (``input="none"``, its electrical branch off) with
  ``lugre = "sigma0 sigma1 F_c F_s v_s"`` and ``sigma2`` as joint damping, the same equations as
  :class:`~dualadapt.friction.LuGre`, its bristle deflection one MuJoCo activation per joint.

Torque limits become the motors' control ranges; armature adds reflected inertia to the
diagonal of ``M``; contacts are off unless asked for.  The loop itself is
:func:`dualadapt.mujoco.loop.simulate_mujoco`.  Needs the ``mujoco`` extra.
"""

from __future__ import annotations

import math
import os
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from ..friction import Friction, LuGre

__all__ = ["MujocoEngine", "MujocoSystem", "build_mujoco", "two_link_mjcf"]

INTEGRATORS = ("RK4", "Euler", "implicit", "implicitfast")
#: the MjModel arrays that hold the bodies' inertials (what a parameter event changes)
INERTIAL_FIELDS = ("body_mass", "body_ipos", "body_iquat", "body_inertia")


def _mujoco():
    if "mujoco" not in sys.modules and sys.platform.startswith("linux") and not os.environ.get("DISPLAY"):
        # offscreen rendering without a screen: EGL, unless the user chose (read when MuJoCo loads)
        os.environ.setdefault("MUJOCO_GL", "egl")
    try:
        import mujoco
    except ImportError:
        raise ImportError("the MuJoCo plant needs the mujoco package: pip install 'dualadapt[mujoco]'") from None
    return mujoco


@dataclass(frozen=True)
class MujocoEngine:
    """MuJoCo computes the plant (``[plant] engine = "mujoco"``).

    Parameters
    ----------
    mjcf : str, optional
        A user's MJCF file; default: built from the plant's robot (module docstring).
    friction : {"exact", "native"}
        The scenario's friction law by a passive-force callback, or MuJoCo's joint damping and
        frictionloss (module docstring).
    integrator : {"RK4", "Euler", "implicit", "implicitfast"}
        MuJoCo's integrator, at the scenario's step ``dt`` (a whole number of them makes the
        control period).
    contacts : bool
        Contacts between the robot's bodies (default off: the arm is a chain of joints).
    armature : float or sequence of float
        Reflected rotor inertia added to each joint (MuJoCo's ``armature``), >= 0.
    """

    mjcf: str | None = None
    friction: Literal["exact", "native"] = "exact"
    integrator: Literal["RK4", "Euler", "implicit", "implicitfast"] = "RK4"
    contacts: bool = False
    armature: object = 0.0

    def __post_init__(self):
        if self.friction not in ("exact", "native"):
            raise ValueError(f"MuJoCo friction must be 'exact' or 'native', got {self.friction!r}")
        if self.integrator not in INTEGRATORS:
            raise ValueError(f"MuJoCo integrator must be one of {', '.join(INTEGRATORS)}, got {self.integrator!r}")
        arm = np.atleast_1d(np.asarray(self.armature, dtype=float))
        if arm.ndim != 1 or not np.all(np.isfinite(arm)) or np.any(arm < 0):
            raise ValueError(f"MuJoCo armature must be >= 0 (one value or one per joint), got {self.armature!r}")
        if self.mjcf is not None and not Path(self.mjcf).is_file():
            raise ValueError(f"MuJoCo mjcf {self.mjcf!r}: no such file")

    def armatures(self, n: int) -> np.ndarray:
        arm = np.atleast_1d(np.asarray(self.armature, dtype=float))
        if arm.size == 1:
            return np.full(n, float(arm[0]))
        if arm.size != n:
            raise ValueError(f"MuJoCo armature has {arm.size} values; the robot has {n} joints")
        return arm

    def describe(self, dt: float, friction=None) -> str:
        """One line; ``friction``: the plant's friction model, which decides what "native" is."""
        src = f"MJCF {self.mjcf}" if self.mjcf else "built from the robot"
        fr = ("the scenario's friction law by a passive-force callback" if self.friction == "exact"
              else "MuJoCo's LuGre (a passive dcmotor actuator per joint) and joint damping"
              if isinstance(friction, LuGre) else "MuJoCo's joint damping and frictionloss")
        arm = self.armatures(1)[0] if np.size(self.armature) == 1 else list(np.atleast_1d(self.armature))
        return (f"MuJoCo {mujoco_version_or_none()} ({src}), {self.integrator} at {dt:g} s, "
                f"friction: {fr}, contacts {'on' if self.contacts else 'off'}, armature {arm}")


def mujoco_version_or_none() -> str:
    try:
        return _mujoco().__version__
    except ImportError:
        return "(not installed)"


# -- the two-link arm as MJCF ---------------------------------------------------------------------
def two_link_realisation(arm) -> dict:
    r"""A rigid-body realisation of a :class:`~dualadapt.TwoLinkArm` (``../shared/paper/NOTES.md``),
    with link 1 of length :math:`l_1 = 1`, gravity :math:`e_2` along :math:`-y` and the joints about
    :math:`z`.  With the end body's mass :math:`m_e`, its centre of mass at
    :math:`(\varepsilon, \eta) / m_e` in link 2's frame and its inertia
    :math:`I_e = \beta - (\varepsilon^2 + \eta^2) / m_e` about it; link 1's inertia about joint 1
    :math:`\alpha - \beta - m_e` and first moment :math:`h_1 = m_1 l_{c1} = \alpha - \beta + e_1 - m_e`,
    the arm's :math:`D, C, G` are exactly the rigid body's.  :math:`m_e = \alpha - \beta + e_1`
    (link 1's centre of mass on its axis, :math:`h_1 = 0`) where that is a rigid body: for the paper,
    :math:`I_1 = 7/12`, :math:`m_e = 2.75`, the centre of mass 12/11 from joint 2; otherwise the
    nearest :math:`m_e` in the lower half of :math:`[(\varepsilon^2 + \eta^2)/\beta,\ \alpha - \beta]`
    (link 1 then keeps inertia about its joint for its first moment), an interval that a positive
    definite :math:`D` never leaves empty.

    Raises ValueError for parameters with no realisation (``D`` not positive definite)."""
    alpha, beta, eps, eta = (float(v) for v in arm.params)
    e1, e2 = float(arm.e1), float(arm.e2)
    lo, hi = (eps * eps + eta * eta) / beta if beta > 0 else math.inf, alpha - beta
    if not (beta > 0 and lo <= hi and hi > 0):
        raise ValueError(f"the two-link arm has no rigid-body realisation for MuJoCo: it needs beta > 0 and "
                         f"(eps^2 + eta^2) / beta <= alpha - beta (got alpha {alpha:.6g}, beta {beta:.6g}, eps "
                         f"{eps:.6g}, eta {eta:.6g})")
    me = alpha - beta + e1
    if not lo <= me <= hi or me <= 0:
        # link 1 then has a first moment, and needs inertia about its joint to carry it
        me = min(max(me, lo, 1e-9), lo + 0.5 * (hi - lo))
    i1 = alpha - beta - me  # link 1 about joint 1
    h1 = alpha - beta + e1 - me
    lc1 = 0.0 if h1 == 0.0 else math.copysign(min(0.5, i1 / (2.0 * abs(h1))), h1)
    m1 = 1.0 if h1 == 0.0 else h1 / lc1
    return dict(l1=1.0, m1=m1, lc1=lc1, i1=i1 - m1 * lc1 * lc1, me=me, com=(eps / me, -eta / me),
                ie=max(beta - (eps * eps + eta * eta) / me, 0.0), g=e2)


_NO_CONTACT = 'contype="0" conaffinity="0" mass="0"'  # (pictures only)


def two_link_mjcf(arm, *, timestep: float = 1e-3, integrator: str = "RK4") -> str:
    """The MJCF of :func:`two_link_realisation` (two hinge joints ``joint1``, ``joint2`` and a
    motor on each; capsules for pictures, without mass or contacts)."""
    r = two_link_realisation(arm)

    def inertia(izz):
        # a planar body: only izz acts; the other two make a valid (triangle-inequality) inertia
        izz = max(izz, 1e-12)
        return f"{izz!r} {izz!r} {izz!r}"

    cx, cy = r["com"]
    return f"""<mujoco model="paper_two_link">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{timestep!r}" integrator="{integrator}" gravity="0 {-r['g']!r} 0"/>
  <visual><global offwidth="640" offheight="480"/></visual>
  <worldbody>
    <light pos="0 0 6" dir="0 0 -1"/>
    <camera name="front" pos="0 0 6" xyaxes="1 0 0 0 1 0"/>
    <geom name="base" type="cylinder" size="0.12 0.05" rgba="0.3 0.3 0.3 1" {_NO_CONTACT}/>
    <body name="link1">
      <joint name="joint1" type="hinge" axis="0 0 1" limited="false"/>
      <inertial pos="{r['lc1']!r} 0 0" mass="{r['m1']!r}" diaginertia="{inertia(r['i1'])}"/>
      <geom type="capsule" fromto="0 0 0 {r['l1']!r} 0 0" size="0.06" rgba="0.2 0.45 0.8 1" {_NO_CONTACT}/>
      <body name="link2" pos="{r['l1']!r} 0 0">
        <joint name="joint2" type="hinge" axis="0 0 1" limited="false"/>
        <inertial pos="{cx!r} {cy!r} 0" mass="{r['me']!r}" diaginertia="{inertia(r['ie'])}"/>
        <geom type="capsule" fromto="0 0 0 {2 * math.hypot(cx, cy)!r} 0 0" size="0.05" rgba="0.85 0.45 0.15 1"
              {_NO_CONTACT}/>
      </body>
    </body>
  </worldbody>
</mujoco>
"""


# -- building the model ---------------------------------------------------------------------------
@dataclass(frozen=True)
class MujocoSystem:
    """A compiled MuJoCo model of a plant: ``model`` (``MjModel``), its joints' names in the
    robot's order, and the model's inertials for each event interval (``inertials[k]``: the
    ``body_mass, body_ipos, body_iquat, body_inertia`` arrays in force from event k on)."""

    model: object
    joint_names: tuple[str, ...]
    inertials: tuple[tuple[np.ndarray, ...], ...]

    def new_data(self):
        return _mujoco().MjData(self.model)

    def mass_matrix(self, q) -> np.ndarray:
        """MuJoCo's ``M(q)`` (``mj_fullM`` after ``mj_forward``), for cross-checks."""
        mj = _mujoco()
        d = self.new_data()
        d.qpos[:] = q
        mj.mj_forward(self.model, d)
        M = np.zeros((self.model.nv, self.model.nv))
        mj.mj_fullM(self.model, d, M)
        return M

    def bias(self, q, dq) -> np.ndarray:
        """MuJoCo's ``qfrc_bias = C(q, dq) dq + G(q)`` (no friction), for cross-checks."""
        mj = _mujoco()
        d = self.new_data()
        d.qpos[:] = q
        d.qvel[:] = dq
        mj.mj_forward(self.model, d)
        return d.qfrc_bias.copy()


def _check_friction(plant, engine: MujocoEngine) -> None:
    models = [plant.friction_model] + [ev.friction for ev in plant.events if ev.friction is not None]
    for f in models:
        if isinstance(f, LuGre):
            if engine.friction != "native":
                raise ValueError("the exact friction callback cannot integrate LuGre's bristle state: use "
                                 "plant.friction = \"native\" (MuJoCo's actuator-level LuGre, the same equations)")
            continue
        if f.state is not None:
            raise ValueError(f"the MuJoCo plant cannot run {type(f).__name__} friction (a friction state); "
                             f"use viscous_coulomb, stribeck or lugre friction, or the built-in plant")
        if engine.friction == "native":
            if not isinstance(f, Friction) or not np.array_equal(f.static, f.coulomb):
                raise ValueError(f"MuJoCo's native friction is joint damping (viscous) and frictionloss (Coulomb): "
                                 f"it cannot express {f.describe()}; use friction = \"exact\" or viscous_coulomb "
                                 f"friction")
    if engine.friction == "native" and any(ev.friction is not None for ev in plant.events):
        raise ValueError("MuJoCo's native friction is fixed in the model: a friction event needs friction = \"exact\"")


def build_mujoco(plant, dt: float) -> MujocoSystem:
    """The compiled MuJoCo model of ``plant`` (its ``engine`` a :class:`MujocoEngine`) at step
    ``dt``.  Raises ValueError naming what does not fit: a missing or
    invalid file, joints that are not the robot's, a friction the engine cannot express."""
    from ..models.pinocchio_model import PinocchioModel
    from ..models.two_link import TwoLinkArm

    mj = _mujoco()
    engine: MujocoEngine = plant.engine
    _check_friction(plant, engine)
    robot = plant.model
    if isinstance(robot, TwoLinkArm):
        names = ("joint1", "joint2")
        gravity = None
        make = lambda a: _spec_from_string(two_link_mjcf(robot.with_params(a)))  # noqa: E731
    elif isinstance(robot, PinocchioModel):
        names = robot.joint_names
        gravity = np.asarray(robot.pinocchio_model.gravity.linear, dtype=float)
        make = lambda a: _urdf_spec(robot, a)  # noqa: E731
    else:
        raise ValueError(f"the MuJoCo plant builds the two-link arm or a URDF robot, not a {type(robot).__name__}; "
                         f"give [plant] mjcf")
    if engine.mjcf is not None:
        make = lambda a: _spec_from_file(engine.mjcf)  # noqa: E731
    rows = [robot.params] + [ev.params for ev in plant.events if ev.params is not None]
    if engine.mjcf is not None and len(rows) > 1:
        raise ValueError("a user's MJCF holds its own inertials: parameter events need the model built from the robot")
    models = []
    for a in rows:
        spec = make(np.asarray(a, dtype=float))
        models.append(_finish(mj, spec, plant, engine, dt, names, gravity))
    inertials = []
    k = 0
    for ev in (None, *plant.events):  # (one entry per event interval, as the plant's data)
        if ev is not None and ev.params is not None:
            k += 1
        inertials.append(tuple(np.array(getattr(models[k], f)) for f in INERTIAL_FIELDS))
    return MujocoSystem(models[0], tuple(names), tuple(inertials))


def _spec_from_string(xml: str):
    return _mujoco().MjSpec.from_string(xml)


def _spec_from_file(path):
    mj = _mujoco()
    try:
        return mj.MjSpec.from_file(str(path))
    except Exception as exc:  # MuJoCo's parser names the line
        raise ValueError(f"MuJoCo cannot read {path}: {exc}") from None


def _urdf_spec(robot, a):
    """The robot's URDF through MjSpec: collision meshes, locked joints removed, inertials from
    the parameter vector ``a`` (Pinocchio's order: per joint ``m, m c, I`` about the joint frame)."""
    import pinocchio as pin

    mj = _mujoco()
    urdf, meshdir, locked = _urdf_source(robot)
    spec = _spec_from_file(urdf) if meshdir is None else _urdf_with_meshes(mj, urdf, meshdir)
    for name in locked:
        j = spec.joint(name)
        if j is None:
            raise ValueError(f"{urdf}: no joint {name!r} to lock")
        spec.delete(j)
    for geom in spec.geoms:  # (pictures: a light grey, whatever the URDF's materials)
        geom.rgba = [0.78, 0.8, 0.84, 1.0]
    for eq in list(spec.equalities):  # (a mimic joint's coupling to a removed joint)
        if eq.name1 in locked or eq.name2 in locked:
            spec.delete(eq)
    # Pinocchio's inertia of a joint holds every body welded to it (fixed joints, locked joints):
    # it goes to the joint's body, and the welded bodies carry none of their own
    for body in spec.bodies:
        if body.name != "world" and not list(body.joints):
            body.explicitinertial = True
            body.mass = 0.0
            body.ipos = [0.0, 0.0, 0.0]
            body.inertia = [0.0, 0.0, 0.0]
            body.fullinertia = [math.nan] * 6  # (unset: the diagonal above)
    for i, jname in enumerate(robot.joint_names):
        j = spec.joint(jname)
        if j is None:
            raise ValueError(f"MuJoCo read no joint {jname!r} from {urdf}")
        body = j.parent
        inertia = pin.Inertia.FromDynamicParameters(np.asarray(a[10 * i:10 * i + 10], dtype=float))
        # Pinocchio's inertia of joint i is in the joint's frame; MuJoCo's body frame is the same
        # (the URDF joint's origin), unless the joint sits away from its body's origin
        if np.any(np.asarray(j.pos) != 0):
            raise ValueError(f"MuJoCo placed joint {jname!r} away from its body's origin: cannot map its inertia")
        body.explicitinertial = True
        body.mass = float(inertia.mass)
        body.ipos = np.asarray(inertia.lever, dtype=float)
        I = np.asarray(inertia.inertia, dtype=float)
        body.fullinertia = [I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]]
    return spec


def _urdf_source(robot):
    """(URDF path, collision-mesh folder or None, locked joint names) of a PinocchioModel."""
    src = robot._source
    if src is None:
        raise ValueError(f"{robot!r} was not built from a URDF file: the MuJoCo plant needs one, or give [plant] mjcf")
    locked = tuple(src[-2])
    if src[0] == "example_robot":
        import example_robot_data.robots_loader as rl

        loader = getattr(rl, "ROBOTS", {}).get(src[1])
        if loader is None:
            raise ValueError(f"example robot {src[1]!r}: its URDF was not found for MuJoCo")
        base = Path(rl.getModelPath(loader.path)) / loader.path
        urdf = base / loader.urdf_subpath / loader.urdf_filename
        return urdf, base / "meshes" / "collision", locked
    return Path(src[1]), None, locked


def _urdf_with_meshes(mj, urdf: Path, meshdir: Path):
    # MuJoCo resolves mesh files by name in meshdir: strip the package:// paths
    try:
        spec = mj.MjSpec.from_string(urdf.read_text())
    except Exception as exc:
        raise ValueError(f"MuJoCo cannot read {urdf}: {exc}") from None
    spec.strippath = True
    spec.meshdir = str(meshdir)
    return spec


def _finish(mj, spec, plant, engine: MujocoEngine, dt: float, names, gravity):
    n = plant.n_joints
    spec.option.timestep = float(dt)
    spec.option.integrator = getattr(mj.mjtIntegrator, f"mjINT_{engine.integrator.upper()}")
    if gravity is not None:
        spec.option.gravity = gravity
    if not engine.contacts:
        spec.option.disableflags |= int(mj.mjtDisableBit.mjDSBL_CONTACT)
    joints = list(spec.joints)
    got = [j.name for j in joints]
    if got != list(names):
        raise ValueError(f"the MuJoCo model's joints {got} are not the robot's {list(names)} (same names, same order)")
    friction = plant.friction_model
    lugre = friction if isinstance(friction, LuGre) else None
    fv = friction.viscous if isinstance(friction, Friction) else (lugre.sigma2 if lugre is not None else np.zeros(n))
    fc = friction.coulomb if isinstance(friction, Friction) else np.zeros(n)
    arm = engine.armatures(n)
    limits = (plant.actuator.limits(n) if plant.actuator is not None else np.full(n, math.inf))
    native = engine.friction == "native"
    for i, j in enumerate(joints):
        if j.type not in (mj.mjtJoint.mjJNT_HINGE, mj.mjtJoint.mjJNT_SLIDE):
            raise ValueError(f"MuJoCo joint {j.name!r} is not a hinge or slide joint")
        # (since MuJoCo 3.7 damping is a polynomial in the velocity: the linear term alone)
        damping = np.zeros_like(np.atleast_1d(np.asarray(j.damping, dtype=float)))
        damping[0] = fv[i] if native else 0.0
        j.damping = damping if np.ndim(j.damping) else float(damping[0])
        j.frictionloss = float(fc[i]) if native else 0.0
        j.armature = float(arm[i])
        j.limited = mj.mjtLimited.mjLIMITED_FALSE
    for a in list(spec.actuators):
        spec.delete(a)
    for i, name in enumerate(names):
        act = spec.add_actuator()
        act.name = f"motor_{name}"
        act.target = name
        act.trntype = mj.mjtTrn.mjTRN_JOINT
        act.gainprm[0] = 1.0
        if math.isfinite(limits[i]):
            act.ctrllimited = mj.mjtLimited.mjLIMITED_TRUE
            act.ctrlrange = [-float(limits[i]), float(limits[i])]
        else:
            act.ctrllimited = mj.mjtLimited.mjLIMITED_FALSE
    if lugre is not None and native:  # after the motors: the controls stay the motors', one per joint
        for i, name in enumerate(names):
            act = spec.add_actuator()
            act.name = f"lugre_{name}"
            act.target = name
            act.trntype = mj.mjtTrn.mjTRN_JOINT
            act.set_to_dcmotor(motorconst=[0.0, 0.0], resistance=1.0, ctrlspec=int(mj.mjtCtrlInput.mjINPUT_NONE),
                               lugre=[float(lugre.sigma0[i]), float(lugre.sigma1[i]), float(lugre.coulomb[i]),
                                      float(lugre.static[i]), float(lugre.stribeck_velocity[i])])
    try:
        return spec.compile()
    except Exception as exc:
        raise ValueError(f"MuJoCo cannot compile the plant's model: {exc}") from None
