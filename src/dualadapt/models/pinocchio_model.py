r"""Any robot described by a URDF, through Pinocchio (``pip install 'dualadapt[robots]'``).

Pinocchio loads the robot (URDF or example-robot-data, joints locked, fixed joints merged into
their bodies) and is the reference.  Its dynamics run, by default, compiled from the model's
arrays (:mod:`.tree`: the Newton-Euler, composite-rigid-body and regressor recursions in numba,
inside the closed loop, no Python call), where the tree fits them: one-degree-of-freedom
revolute and prismatic joints, at most :data:`~dualadapt.models.tree.MAX_JOINTS`.  Otherwise, or
with ``dynamics="pinocchio"``, the kernels call Pinocchio itself (below), and
:attr:`PinocchioModel.dynamics_note` says why.  Both give the same numbers (to rounding: tested
to 1e-12 against each other and against Pinocchio).

On the callback path the kernels call Pinocchio itself
(:mod:`.pinocchio_callbacks`: ``crba``, ``computeCoriolisMatrix``, ``computeGeneralizedGravity``,
the joint-torque regressor twice, ``aba``) through C callbacks on the arrays' addresses.

Pinocchio is imported only when a model is built; the rest of dualadapt never imports it.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import numpy as np

from .._jit import jit_enabled as _jit_enabled
from .._validate import as_vector
from .base import ModelKernels, RobotModel
from .physical import nonphysical_bodies
from .pinocchio_callbacks import COMPILED_KERNELS, PinocchioConstants, _constants, _Kernels, _with_inertias
from .tree import TREE_KERNELS, tree_constants, tree_unsupported

__all__ = ["PinocchioModel", "PinocchioConstants", "PARAMETER_NAMES", "paper_urdf"]

#: How a model's dynamics run: compiled from its arrays, or through Pinocchio's callbacks.
DYNAMICS = ("compiled", "pinocchio")

#: Names of Pinocchio's ten dynamic parameters of a body, in order.
PARAMETER_NAMES = ("m", "mcx", "mcy", "mcz", "Ixx", "Ixy", "Iyy", "Ixz", "Iyz", "Izz")


#: kernels shared by every model of one robot structure (see PinocchioModel.__init__)
_SHARED: dict = {}


def _pin():
    try:
        import pinocchio
    except ImportError:
        raise ImportError("URDF robots need Pinocchio: pip install 'dualadapt[robots]' "
                          "(PyPI packages pin and example-robot-data-loaders)") from None
    return pinocchio


def paper_urdf() -> Path:
    """The shipped URDF of the paper's arm (a rigid-body realisation of TwoLinkArm.paper())."""
    return Path(str(resources.files("dualadapt") / "data" / "paper_two_link.urdf"))


def _check_physical(a: np.ndarray, names) -> None:
    """Every body: mass > 0 and a positive semi-definite pseudo-inertia (a realisable rigid body;
    a point mass is semi-definite)."""
    for i in range(a.shape[0] // 10):
        if not a[10 * i] > 0:
            raise ValueError(f"{names[10 * i]} (mass) must be > 0, got {a[10 * i]:g}")
    bad = nonphysical_bodies(a, rtol=1e-12, floor=1.0)
    if bad.size:
        raise ValueError(f"body {names[10 * bad[0]].split('.')[0]}: the inertial parameters are not a physical rigid "
                         f"body (pseudo-inertia not positive semi-definite)")


class PinocchioModel(RobotModel):
    """A URDF robot through Pinocchio; build with :meth:`from_urdf` or :meth:`from_example_robot`."""

    def __init__(self, model, name: str = "robot", params=None, *, dynamics: str = "compiled", _source=None,
                 _shared=None):
        pin = _pin()
        if dynamics not in DYNAMICS:
            raise ValueError(f"{name}: dynamics must be one of {list(DYNAMICS)}, got {dynamics!r}")
        if not isinstance(model, pin.Model):
            raise TypeError(f"PinocchioModel needs a pinocchio.Model, got {type(model).__name__}")
        if model.nv == 0:
            raise ValueError(f"{name}: the robot has no movable joint (only fixed ones, or all of them locked); "
                             "an arm to control needs at least one revolute or prismatic joint")
        if model.nq != model.nv:
            raise ValueError(f"{name}: joints with nq != nv (continuous or free joints) are not supported "
                             f"(nq = {model.nq}, nv = {model.nv}); lock or replace them")
        self._name = name
        self._names = tuple(f"{model.names[i]}.{k}" for i in range(1, model.njoints) for k in PARAMETER_NAMES)
        base = np.concatenate([model.inertias[i].toDynamicParameters() for i in range(1, model.njoints)])
        if params is not None:
            a = as_vector(f"{name} params", params, base.shape[0])
            _check_physical(a, self._names)
            model = _with_inertias(pin, model, a)
        else:
            a = base
        self._model = model
        self._params = np.ascontiguousarray(a, dtype=np.float64)
        self._params.setflags(write=False)
        # one Pinocchio data, set of callbacks and constants array per robot structure (file or
        # robot, locked joints, gravity), shared by every parameter vector: a second scenario, a
        # copy with other parameters or a study sample makes no new callbacks (the compiled
        # kernels and loops are the same for every robot of a size, and cached on disk)
        self._source = _source
        # (the box: the Python kernels, the constants, and why the callbacks run, None if they do not)
        key = None if _source is None else (*_source, dynamics)
        if _shared is not None:
            self._py, self._kernels_box = _shared
        elif key is not None and key in _SHARED:
            self._py, self._kernels_box = _SHARED[key]
        else:
            why = tree_unsupported(model) if dynamics == "compiled" else None
            tree = tree_constants(model) if dynamics == "compiled" and why is None else None
            self._py, self._kernels_box = _Kernels(pin, model, self._params), [None, tree, why]
            if key is not None:
                _SHARED[key] = (self._py, self._kernels_box)
        self._dynamics = dynamics

    @classmethod
    def from_urdf(cls, path, *, locked_joints=(), gravity=None, name: str | None = None,
                  dynamics: str = "compiled") -> "PinocchioModel":
        """Load a URDF; ``locked_joints`` (names) are fixed at zero; ``gravity`` (3-vector) replaces
        Pinocchio's default ``[0, 0, -9.81]``; ``dynamics``: ``"compiled"`` (where the robot fits
        it, else Pinocchio's callbacks) or ``"pinocchio"`` (the callbacks)."""
        pin = _pin()
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"URDF {path} does not exist or is not a file")
        model = pin.buildModelFromUrdf(str(path))
        source = ("urdf", str(path.resolve()), path.stat().st_mtime_ns)
        return cls._finish(pin, model, locked_joints, gravity, name or path.stem, source, dynamics)

    @classmethod
    def from_example_robot(cls, robot: str, *, locked_joints=(), gravity=None,
                           dynamics: str = "compiled") -> "PinocchioModel":
        """A robot of example-robot-data (``panda``, ``ur5``, ...), e.g. the Panda with its fingers
        locked: ``from_example_robot("panda", locked_joints=("panda_finger_joint1", "panda_finger_joint2"))``."""
        pin = _pin()
        try:
            import example_robot_data as erd
        except ImportError:
            raise ImportError("example robots need example-robot-data-loaders: "
                              "pip install 'dualadapt[robots]'") from None
        model = erd.load(robot).model
        return cls._finish(pin, model, locked_joints, gravity, robot, ("example_robot", robot), dynamics)

    @classmethod
    def paper_arm(cls, dynamics: str = "compiled") -> "PinocchioModel":
        """The paper's arm from the shipped URDF, gravity along -y (equals TwoLinkArm.paper())."""
        return cls.from_urdf(paper_urdf(), gravity=[0.0, -9.81, 0.0], name="paper_two_link", dynamics=dynamics)

    @classmethod
    def _finish(cls, pin, model, locked_joints, gravity, name, source, dynamics):
        locked = []
        for j in locked_joints:
            if j == "universe" or not model.existJointName(j):
                raise ValueError(f"{name}: no joint {j!r} to lock; joints: {list(model.names)[1:]}")
            locked.append(model.getJointId(j))
        if locked:
            if len(set(locked)) >= model.njoints - 1:
                raise ValueError(f"{name}: locking {list(locked_joints)} leaves no joint to control")
            model = pin.buildReducedModel(model, locked, pin.neutral(model))
        if gravity is not None:
            g = as_vector("gravity", gravity, 3)
            model.gravity.linear = g
        key = source + (tuple(sorted(locked_joints)), None if gravity is None else tuple(map(float, gravity)))
        return cls(model, name, dynamics=dynamics, _source=key)

    # -- the interface ----------------------------------------------------------------------
    @property
    def n_joints(self) -> int:
        return int(self._model.nv)

    @property
    def params(self) -> np.ndarray:
        return self._params

    @property
    def param_names(self) -> tuple[str, ...]:
        return self._names

    @property
    def constants(self) -> np.ndarray:
        """What the compiled kernels read besides the arrays: the tree's arrays
        (:func:`~dualadapt.models.tree.tree_constants`), or on the callback path a
        :class:`PinocchioConstants` (``[n, p]``, the addresses of this model's Pinocchio callbacks,
        valid in this process only and not picklable, and a tag the kernels check)."""
        box = self._kernels_box
        if box[1] is None:
            box[1] = _constants(self._py)
        return box[1]

    @property
    def dynamics(self) -> str:
        """``"compiled"`` (the tree's recursions) or ``"pinocchio"`` (callbacks into Pinocchio):
        the path the kernels take."""
        return "compiled" if self._kernels_box[2] is None and self._dynamics == "compiled" else "pinocchio"

    @property
    def dynamics_note(self) -> str | None:
        """Why this robot's dynamics call Pinocchio back when compiled dynamics were asked for
        (None when they run compiled, or the callbacks were asked for)."""
        why = self._kernels_box[2]
        return None if why is None else (f"{self._name}: its dynamics run through Pinocchio's callbacks "
                                         f"(slower, and holding the GIL): {why}")

    @property
    def kernels(self) -> ModelKernels:
        if _jit_enabled():
            return TREE_KERNELS if self.dynamics == "compiled" else COMPILED_KERNELS
        box = self._kernels_box
        if box[0] is None:
            box[0] = ModelKernels(self._py.mass, self._py.coriolis, self._py.gravity, self._py.regressor,
                                  self._py.forward)
        return box[0]

    @property
    def compiled(self) -> bool:  # type: ignore[override]
        return _jit_enabled()

    def raise_kernel_error(self) -> None:
        """Raise the exception a compiled evaluation met inside Pinocchio, if any (once; an
        interrupt or exit as it is, anything else as a RuntimeError naming the robot)."""
        err = self._py.take_error()
        if err is not None and not isinstance(err, Exception):
            raise err
        if err is not None:
            raise RuntimeError(f"{self._name}: Pinocchio failed inside a compiled evaluation: {err!r}") from err

    @property
    def pinocchio_model(self):
        """The underlying ``pinocchio.Model`` (do not modify it)."""
        return self._model

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(self._model.names[i] for i in range(1, self._model.njoints))

    def perturbed(self, spread: float, seed: int) -> "PinocchioModel":
        """A physically consistent wrong model: every body's mass, centre of mass (each component)
        and rotational inertia about the centre of mass scaled by ``1 + U(-spread, spread)``,
        drawn from ``numpy.random.default_rng(seed)`` (the perturbed model a controller starts from)."""
        pin = _pin()
        if not (0 <= spread < 1):
            raise ValueError(f"spread must be in [0, 1), got {spread!r}")
        rng = np.random.default_rng(seed)
        a = []
        for i in range(1, self._model.njoints):
            inertia = self._model.inertias[i]
            u = rng.uniform(-spread, spread, 5)
            new = pin.Inertia(inertia.mass * (1 + u[0]), inertia.lever * (1 + u[1:4]), inertia.inertia * (1 + u[4]))
            a.append(new.toDynamicParameters())
        return self.with_params(np.concatenate(a))

    def with_params(self, a) -> "PinocchioModel":
        return PinocchioModel(self._model, self._name, params=a, dynamics=self._dynamics, _source=self._source,
                              _shared=(self._py, self._kernels_box))

    def potential_energy(self, q) -> float:
        pin = _pin()
        d = self._model.createData()
        return float(pin.computePotentialEnergy(self._model, d, self._q("q", q)))

    def __repr__(self):
        return f"PinocchioModel({self._name!r}, {self.n_joints} joints, {self.n_params} parameters, {self.dynamics})"
