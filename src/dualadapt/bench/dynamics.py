"""The compiled kinematic-tree dynamics (:mod:`dualadapt.models.tree`) against Pinocchio: the
worst relative difference of every algorithm over random states and parameters, per robot (the
bench's ``dynamics_check``; the tests run the same check on fewer states)."""

from __future__ import annotations

import numpy as np

__all__ = ["worst_differences", "dynamics_checks", "random_inertia", "CHECKED_ROBOTS", "TARGET"]

#: the example-robot-data robots the bench checks (the Panda with its fingers locked)
CHECKED_ROBOTS = ("panda", "ur5", "talos_arm", "z1")
#: the worst relative difference allowed
TARGET = 1e-12


def random_inertia(pin, rng):
    """A random physical body: mass in [0.2, 3], centre of mass within ~0.2 of the origin,
    principal moments in [0.01, 0.3] along random axes."""
    r = pin.exp3(rng.normal(size=3))
    return pin.Inertia(rng.uniform(0.2, 3.0), rng.normal(size=3) * 0.2, r @ np.diag(rng.uniform(0.01, 0.3, 3)) @ r.T)


def _rel(got, want) -> float:
    return float(np.abs(got - want).max() / max(np.abs(want).max(), 1e-300))


def worst_differences(model, count: int, seed: int = 0) -> dict[str, float]:
    """The worst relative difference (``max |got - want| / max |want|``) of each compiled
    algorithm against Pinocchio over ``count`` random states (``q`` in [-3, 3], velocities and
    accelerations standard normal), each with random physical parameters: the regressor (against
    Pinocchio's two joint-torque-regressor calls, :mod:`dualadapt.models.tree`), inverse dynamics
    (``rnea``), the mass matrix (``crba``), gravity, the Coriolis matrix
    (``computeCoriolisMatrix``) and forward dynamics (``aba``).  ``model``: a ``pinocchio.Model``;
    raises AssertionError if the known part ``y0`` is not the armature's torque."""
    import pinocchio as pin

    from ..models.tree import TREE_KERNELS, tree_constants

    rng = np.random.default_rng(seed)
    c, n = tree_constants(model), model.nv
    no_gravity = pin.Model(model)
    no_gravity.gravity.linear = np.zeros(3)
    d0 = no_gravity.createData()
    m = pin.Model(model)
    d = m.createData()
    worst = dict.fromkeys(("regressor", "inverse", "mass", "gravity", "coriolis", "forward"), 0.0)
    Y, y0, D, C, v = np.empty((n, 10 * n)), np.empty(n), np.empty((n, n)), np.empty((n, n)), np.empty(n)
    K = TREE_KERNELS
    for _ in range(count):
        for i in range(1, m.njoints):
            m.inertias[i] = random_inertia(pin, rng)
        a = np.concatenate([m.inertias[i].toDynamicParameters() for i in range(1, m.njoints)])
        q, dq, dq_r, ddq_r = rng.uniform(-3, 3, n), *rng.normal(size=(3, n))
        K.regressor(q, dq, dq_r, ddq_r, c, Y, y0)
        want = pin.computeJointTorqueRegressor(m, d, q, (dq + dq_r) / 2, ddq_r) - \
            pin.computeJointTorqueRegressor(no_gravity, d0, q, (dq - dq_r) / 2, np.zeros(n))
        worst["regressor"] = max(worst["regressor"], _rel(Y, want))
        assert np.array_equal(y0, model.armature * ddq_r), "y0 is not the armature's torque"
        K.inverse(q, dq, ddq_r, a, c, v)
        worst["inverse"] = max(worst["inverse"], _rel(v, pin.rnea(m, d, q, dq, ddq_r)))
        K.mass(q, a, c, D)
        M = pin.crba(m, d, q)
        worst["mass"] = max(worst["mass"], _rel(D, np.triu(M) + np.triu(M, 1).T))
        K.gravity(q, a, c, v)
        worst["gravity"] = max(worst["gravity"], _rel(v, pin.computeGeneralizedGravity(m, d, q)))
        K.coriolis(q, dq, a, c, C)
        worst["coriolis"] = max(worst["coriolis"], _rel(C, pin.computeCoriolisMatrix(m, d, q, dq)))
        f = rng.normal(size=n) * 10
        assert K.forward(q, dq, f, a, c, v), "the mass matrix of a physical arm is positive definite"
        worst["forward"] = max(worst["forward"], _rel(v, pin.aba(m, d, q, dq, f)))
    return worst


def dynamics_checks(count: int = 10000) -> dict | None:
    """``{robot: {"states", "worst": {algorithm: difference}, "target"}}`` for
    :data:`CHECKED_ROBOTS`; None where the robots extra is not installed."""
    try:
        import example_robot_data as erd
    except ImportError:
        return None
    from ..models.pinocchio_model import PinocchioModel

    out = {}
    for name in CHECKED_ROBOTS:
        if name == "panda":
            model = PinocchioModel.from_example_robot(
                "panda", locked_joints=("panda_finger_joint1", "panda_finger_joint2")).pinocchio_model
        else:
            model = erd.load(name).model
        out[name] = {"states": count, "joints": int(model.nv), "worst": worst_differences(model, count),
                     "target": TARGET}
    return out
