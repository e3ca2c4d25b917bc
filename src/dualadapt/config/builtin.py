"""The built-in scenarios: the paper's study, the same with a digital controller and a payload,
the 7-joint Panda, and the paper and the Panda against MuJoCo as the plant.
Each is a scenario document, defined here once; ``dualadapt show NAME``
prints it resolved, :func:`dualadapt.paper_scenario` builds the first."""

from __future__ import annotations

import copy

from ..models.two_link import PAPER_PHYSICAL

__all__ = ["PAPER_DOCUMENT", "REALISTIC_DOCUMENT", "PANDA_DOCUMENT", "PAPER_MUJOCO_DOCUMENT", "PANDA_MUJOCO_DOCUMENT",
           "SCENARIOS"]


# -- the paper, as a document ------------------------------------------------------------------
def _paper_controller(name):
    return {"name": name, "kind": name, "model_scale": 0.7}


PAPER_DOCUMENT: dict = {
    "name": "paper",
    "t_final": 20.0,
    "dt": 1e-3,
    # the physical values of section VI (TwoLinkArm.paper() builds from the same numbers)
    "robot": {"model": "two_link", "physical": dict(PAPER_PHYSICAL)},
    "friction": {"model": "viscous_coulomb", "viscous": 0.5, "coulomb": 0.2},
    "reference": {"kind": "sinusoid", "amplitude": 1.0, "frequency": 1.0, "phase": 0.0, "offset": 0.0},
    "initial": {"q": [0.5, 0.5], "dq": [0.0, 0.0]},
    "controllers": [_paper_controller(n) for n in ("dual", "slotine_li", "fuzzy", "ctc")],
    # `dualadapt montecarlo paper`: the end body's mass and inertia +-20 % and its centre of mass
    # +-5 % (normal: a payload), link 1's inertia +-10 %, friction +-30 % (uniform), the start
    # +-0.1 rad; every controller keeps the 0.7 model of the nominal arm
    "montecarlo": {"perturb": [
        "robot.physical.me=normal:0.2:rel", "robot.physical.Ie=normal:0.2:rel", "robot.physical.lce=normal:0.05:rel",
        "robot.physical.I1=normal:0.1:rel", "friction.viscous=uniform:0.3:rel", "friction.coulomb=uniform:0.3:rel",
        "initial.q=uniform:0.1:abs",
    ]},
}


def _realistic_document() -> dict:
    doc = copy.deepcopy(PAPER_DOCUMENT)
    doc["name"] = "paper-realistic"
    doc["dt"] = 5e-4
    doc["control"] = {"period": 1e-3, "delay": False}
    doc["sensor"] = {"q_noise": 1e-4, "dq_noise": 1e-3, "seed": 0, "velocity": "measured"}
    doc["actuator"] = {"limit": 100.0}
    # link 2 (the end body) picks up a payload: its mass 3 -> 4.5 kg (+50 %), inertia 0.4 -> 0.6
    doc["events"] = [{"t": 10.0, "label": "payload: link 2 mass +50 %",
                      "physical": {"m1": 1.0, "l1": 1.0, "lc1": 0.5, "I1": 1.0 / 12.0, "me": 4.5, "lce": 1.0,
                                   "Ie": 0.6, "delta_e": 0.0, "g": 9.81}}]
    # the payload event states link 1 as it is, so a study must not perturb link 1's known
    # constants (m1, l1, lc1, I1 make e1): the end body, the friction and the start vary
    doc["montecarlo"] = {"perturb": [p for p in doc["montecarlo"]["perturb"] if not p.startswith("robot.physical.I1")]}
    doc["controllers"] = [
        {"name": "dual", "kind": "dual", "model_scale": 0.7, "anti_windup": True},
        {"name": "dual_no_aw", "kind": "dual", "model_scale": 0.7},
        {"name": "slotine_li", "kind": "slotine_li", "model_scale": 0.7, "anti_windup": True},
        {"name": "fuzzy", "kind": "fuzzy", "model_scale": 0.7, "anti_windup": True},
        {"name": "ctc", "kind": "ctc", "model_scale": 0.7},
    ]
    return doc


REALISTIC_DOCUMENT: dict = _realistic_document()

_PANDA_Q0 = [0.0, -0.3, 0.0, -2.0, 0.0, 1.8, 0.8]

#: The dual adaptive controller on the 7-joint Franka Panda (fingers locked), tracking two sines
#: (0.15 rad at 0.6 and 1.7 rad/s) on every joint around a comfortable pose, against computed
#: torque, both from the same physically consistent wrong model: every body's mass, centre of mass
#: and inertia off by up to 20 % (uniform, seed 1).  Gains: Lambda = 10 I (error bandwidth
#: 10 rad/s), and K_D = 2 Lambda diag(D^(q0)), i.e. the same closed-loop pole of the sliding
#: variable (D s' = -K_D s) on every joint: the Panda's inertias span 2.2 (joint 2) to 0.007
#: kg m^2 (joint 7), and one K_D for all joints either leaves the shoulder soft or makes the wrist
#: pole ~ -4000 rad/s, which RK4 at 1 ms cannot integrate (it diverges in 5 ms).  Gamma = 0.01
#: (70 parameters of very different scales), 1/lambda = 2, W = 0.1, phi = 0.05, fuzzy sets
#: centred on -1..1 rad/s.  Computed torque: Kp = 100 I, Kv = 20 I (the same bandwidth).
PANDA_DOCUMENT: dict = {
    "name": "panda",
    "t_final": 20.0,
    "dt": 1e-3,
    "robot": {"model": "example_robot", "name": "panda",
              "locked_joints": ["panda_finger_joint1", "panda_finger_joint2"]},
    "friction": {"model": "viscous_coulomb", "viscous": 0.5, "coulomb": 0.3},
    "reference": {"kind": "sum_of_sines", "amplitudes": [[0.15, 0.15]] * 7, "frequencies": [[0.6, 1.7]] * 7,
                  "phases": [[0.0, 0.0]] * 7, "offset": _PANDA_Q0},
    "initial": {"q": _PANDA_Q0, "dq": [0.15 * 0.6 + 0.15 * 1.7] * 7},
    "controllers": [
        {"name": "dual", "kind": "dual", "model_perturbation": {"spread": 0.2, "seed": 1},
         "gains": {"lam": 10.0, "kd": [20.0, 43.7, 27.9, 20.7, 0.846, 1.21, 0.14], "gamma": 0.01,
                   "fuzzy_rate": 2.0, "w": 0.1, "phi": 0.05},
         "fuzzy": {"centres": [-1.0, -2.0 / 3.0, -1.0 / 3.0, 0.0, 1.0 / 3.0, 2.0 / 3.0, 1.0], "width": 1.0 / 6.0}},
        {"name": "ctc", "kind": "ctc", "model_perturbation": {"spread": 0.2, "seed": 1},
         "gains": {"kp": 100.0, "kv": 20.0}},
    ],
}


#: The Panda study with the friction Gaz et al. identified on the real robot (the sigmoid of
#: :mod:`dualadapt.friction.sigmoid`, their coefficients per joint): the example-robot-data Panda
#: carries that paper's inertial parameters, so this is the Panda as it was measured.
PANDA_GAZ_DOCUMENT: dict = dict(copy.deepcopy(PANDA_DOCUMENT), name="panda-gaz", friction={"model": "panda_gaz"})


def _on_mujoco(doc: dict, name: str) -> dict:
    """The same study with MuJoCo as the plant: a 1 kHz digital controller (zero-order hold), MuJoCo's
    RK4 at the scenario's step in between, the scenario's friction law applied exactly."""
    doc = copy.deepcopy(doc)
    doc["name"] = name
    doc["control"] = {"period": 1e-3, "delay": False}
    doc["plant"] = {"engine": "mujoco", "friction": "exact", "integrator": "RK4"}
    return doc


PAPER_MUJOCO_DOCUMENT: dict = _on_mujoco(PAPER_DOCUMENT, "paper-mujoco")
PANDA_MUJOCO_DOCUMENT: dict = _on_mujoco(PANDA_DOCUMENT, "panda-mujoco")
PANDA_GAZ_MUJOCO_DOCUMENT: dict = _on_mujoco(PANDA_GAZ_DOCUMENT, "panda-gaz-mujoco")

#: Built-in scenarios: name -> (one-line summary, document).
SCENARIOS: dict[str, tuple[str, dict]] = {
    "paper": ("the paper's two-link arm, sin t tracking, 20 s: dual adaptive vs Slotine-Li, "
              "fuzzy-only and computed torque, all from a 0.7-scaled model", PAPER_DOCUMENT),
    "paper-realistic": ("the paper's study with a 1 kHz digital controller, sensor noise, 100 N m torque limits "
                        "and a +50 % payload on link 2 at t = 10 s; anti-windup on, and off for dual_no_aw",
                        REALISTIC_DOCUMENT),
    "panda": ("the 7-joint Franka Panda (Pinocchio; needs the robots extra): dual adaptive vs computed torque "
              "from a 20 %-wrong model, sum-of-sines tracking, 20 s", PANDA_DOCUMENT),
    "paper-mujoco": ("the paper's study against MuJoCo as the plant (needs the mujoco extra): a 1 kHz digital "
                     "controller, MuJoCo's RK4 at 1 ms, the paper's friction law applied exactly",
                     PAPER_MUJOCO_DOCUMENT),
    "panda-gaz": ("the Panda study with the friction identified on the real Panda (Gaz et al. 2019, a sigmoid per "
                  "joint) instead of viscous + Coulomb (needs the robots extra)", PANDA_GAZ_DOCUMENT),
    "panda-gaz-mujoco": ("panda-gaz against MuJoCo as the plant, the sigmoid friction applied exactly (needs the "
                         "mujoco and robots extras)", PANDA_GAZ_MUJOCO_DOCUMENT),
    "panda-mujoco": ("the Panda study against MuJoCo as the plant (needs the mujoco and robots extras): the URDF "
                     "read by MuJoCo with its collision meshes, a 1 kHz digital controller", PANDA_MUJOCO_DOCUMENT),
}


