r"""Any robot described by a URDF, through Pinocchio (``pip install 'dualadapt[robots]'``).

:class:`PinocchioModel` implements the :class:`~dualadapt.models.base.RobotModel` interface:

* ``D(q)``: ``pinocchio.crba`` (the full symmetric matrix);
* ``C(q, dq)``: ``pinocchio.computeCoriolisMatrix``, which gives the right ``C dq`` and keeps
  :math:`\dot D - 2C` skew-symmetric (it need not be the Christoffel matrix when applied to another
  vector, which is why the regressor below does not use it);
* ``G(q)``: ``pinocchio.computeGeneralizedGravity``;
* the two-velocity regressor from two calls of Pinocchio's joint torque regressor
  ``R(q, v, a)`` (``R pi = rnea(q, v, a)``), using the symmetry of the Christoffel form
  :math:`C(q, v) w = C(q, w) v` (NOTES.md):

  .. math::

      D\ddot q_r + C(q,\dot q)\dot q_r + G = \Bigl[R(q, v_+, \ddot q_r) - R_0(q, v_-, 0)\Bigr]\pi,
      \qquad v_\pm = (\dot q \pm \dot q_r)/2,\qquad y_0 = 0,

  with :math:`R_0` the regressor of the same robot without gravity: ``R(q, v, a) pi = D a +
  C(q, v) v + G`` and ``R_0(q, v, 0) pi = C(q, v) v``, which is quadratic in ``v``, so
  :math:`C(v_+) v_+ - C(v_-) v_- = C(q, \dot q) \dot q_r`; one array operation on the result;

The parameters ``pi`` are the ten inertial parameters of every moving body in Pinocchio's
``toDynamicParameters`` order ``[m, m c_x, m c_y, m c_z, I_xx, I_xy, I_yy, I_xz, I_yz, I_zz]``
(inertia about the body frame's origin), named ``<joint>.<name>``.  The kernels are numba
functions that call Pinocchio through a C callback (``ctypes``) taking the arrays' addresses, about
2 us a call (``numba.objmode``, which boxes every array, cost 10-20 us), so the compiled closed
loop and law run around them; the plant uses Pinocchio's ABA for its forward dynamics.  The
callbacks' addresses belong to the process: the kernels read them at run time from the model's
:attr:`~PinocchioModel.constants`, so their machine code, and the loops that bind them, are cached
on disk and loaded by the next process like the two-link arm's.

Pinocchio is imported only when a model is built; the rest of dualadapt never imports it.
"""

from __future__ import annotations

import ctypes
import threading
import traceback
from importlib import resources
from pathlib import Path

import numpy as np
from llvmlite import ir as _ir
from numba.core import types as _nbtypes
from numba.extending import intrinsic

from .._jit import JIT_OPTIONS, njit
from .._jit import jit_enabled as _jit_enabled
from .._validate import as_vector
from .base import ModelKernels, RobotModel

__all__ = ["PinocchioModel", "PinocchioConstants", "PARAMETER_NAMES", "paper_urdf"]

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


class _Views:
    """NumPy arrays over memory the compiled code passes by address, made once per set of
    addresses: after the first evaluations a call finds all its arrays with one dict lookup (a null
    address, an argument the caller leaves out, reaches Python as None and stays None).  The
    memory at an address is the caller's live array at the time of the call (sizes are checked
    on the compiled side), so a reused address is safe."""

    def __init__(self, shapes: tuple):
        self._shapes = shapes
        self._cache: dict = {}

    def __call__(self, addresses: tuple) -> tuple:
        v = self._cache.get(addresses)
        if v is None:
            if len(self._cache) > 256:
                self._cache.clear()
            v = tuple(None if not a else _view(a, shape) for a, shape in zip(addresses, self._shapes))
            self._cache[addresses] = v
        return v


def _view(address: int, shape: tuple) -> np.ndarray:
    size = 1
    for k in shape:
        size *= k
    return np.ctypeslib.as_array((ctypes.c_double * size).from_address(address)).reshape(shape)


class _Kernels:
    """Pinocchio-backed kernels of one model (and, cached, of other parameter vectors)."""

    def __init__(self, model, params: np.ndarray):
        self.pin = _pin()
        self.model = model
        self.data = model.createData()
        self._key = params.tobytes()
        self._alt = None  # (key, model, data) for the last other parameter vector asked for
        self.n = model.nv
        self.p = 10 * (model.njoints - 1)  # ten inertial parameters per moving body
        self._zero = np.zeros(self.n)
        # the same robot without gravity: its regressor's velocity part alone (regressor_halves)
        self.model0 = model.copy()
        self.model0.gravity.linear = np.zeros(3)
        self.data0 = self.model0.createData()
        # the exception a callback met, raised again by the caller (take_error): one per thread,
        # as the compiled code that met it runs in the caller's thread
        self._errors = threading.local()
        self._callbacks = None

    def _md(self, a):
        key = a.tobytes()
        if key == self._key:
            return self.model, self.data
        if self._alt is None or self._alt[0] != key:
            m = _with_inertias(self.pin, self.model, np.asarray(a))
            self._alt = (key, m, m.createData())
        return self._alt[1], self._alt[2]

    def mass(self, q, a, c, D):
        m, d = self._md(a)
        D[:, :] = self.pin.crba(m, d, q)

    def coriolis(self, q, dq, a, c, C):
        m, d = self._md(a)
        C[:, :] = self.pin.computeCoriolisMatrix(m, d, q, dq)

    def gravity(self, q, a, c, G):
        m, d = self._md(a)
        G[:] = self.pin.computeGeneralizedGravity(m, d, q)

    def regressor(self, q, dq, dq_r, ddq_r, c, Y, y0):
        self.regressor_halves(q, 0.5 * (dq + dq_r), 0.5 * (dq - dq_r), ddq_r, Y)
        y0[:] = 0.0

    def regressor_halves(self, q, up, um, ddq_r, Y):
        """``Y = R(q, up, ddq_r) - R_0(q, um, 0)`` with ``up, um = (dq +- dq_r)/2``, ``R_0`` the
        regressor of the same robot without gravity: two Pinocchio calls.

        ``R(q, v, a) pi = D a + C(q, v) v + g`` and ``R_0(q, v, 0) pi = C(q, v) v``; ``C(q, v) v``
        is quadratic in ``v``, so the difference is ``D ddq_r + C(q, dq) dq_r + g`` (the module's
        formula, its 1/4 taken into the halves).  ``up`` and ``um`` may live in ``Y``'s memory:
        both are read (Pinocchio copies its arguments, and returns copies) before ``Y`` is written.
        ``um`` None: it is zero (``dq_r = dq``, computed torque's model), and ``R_0(q, 0, 0) = 0``:
        one call."""
        pin = self.pin
        if um is None:
            np.copyto(Y, pin.computeJointTorqueRegressor(self.model, self.data, q, up, ddq_r))
            return
        minus = pin.computeJointTorqueRegressor(self.model0, self.data0, q, um, self._zero)
        np.subtract(pin.computeJointTorqueRegressor(self.model, self.data, q, up, ddq_r), minus, out=Y)

    def forward(self, q, dq, f, a, c, ddq):
        m, d = self._md(a)
        ddq[:] = self.pin.aba(m, d, q, dq, f)
        return True

    @property
    def error(self) -> BaseException | None:
        return getattr(self._errors, "exc", None)

    @error.setter
    def error(self, exc: BaseException | None) -> None:
        self._errors.exc = exc

    def take_error(self) -> BaseException | None:
        err, self.error = self.error, None
        return err

    def callbacks(self) -> dict:
        """C function pointers (ctypes) of the kernels, taking array addresses; 1 = done, 0 = the
        kernel raised (the exception is kept in :attr:`error`)."""
        if self._callbacks is None:
            n, p = self.n, self.p
            vec, mat, ymat, par = (n,), (n, n), (n, p), (p,)

            def guarded(shapes, fn):
                views = _Views(shapes)

                def call(*addresses):
                    try:
                        fn(*views(addresses))
                        return 1
                    except BaseException as exc:  # noqa: BLE001 - handed back to the caller
                        # (Ctrl-C included: it cannot cross the C frames, raise_kernel_error raises
                        # it as it is.)  Drop the frames' locals: they are views of the caller's
                        # buffers, which are freed when the caller returns
                        if exc.__traceback__ is not None:
                            traceback.clear_frames(exc.__traceback__)
                        if self.error is None:  # keep the first
                            self.error = exc
                        return 0
                call._dualadapt_callback = True  # (an exception on its first line: a MuJoCo run keeps it)
                return call

            bodies = dict(
                mass=((vec, par, mat), lambda q, a, D: self.mass(q, a, None, D)),
                coriolis=((vec, vec, par, mat), lambda q, dq, a, C: self.coriolis(q, dq, a, None, C)),
                gravity=((vec, par, vec), lambda q, a, G: self.gravity(q, a, None, G)),
                regressor=((vec, vec, vec, vec, ymat), lambda q, up, um, w, Y: self.regressor_halves(q, up, um, w, Y)),
                forward=((vec, vec, vec, par, vec), lambda q, dq, f, a, ddq: self.forward(q, dq, f, a, None, ddq)),
            )
            self._callbacks = {
                name: ctypes.CFUNCTYPE(ctypes.c_int64, *([ctypes.c_void_p] * len(shapes)))(guarded(shapes, body))
                for name, (shapes, body) in bodies.items()
            }
        return self._callbacks


# A compiled Pinocchio model's constants ``c`` (:attr:`PinocchioModel.constants`): its sizes, the
# addresses of its five callbacks and a tag.  The addresses belong to this process and are read at
# run time by the kernels below, so their machine code, and the loops that inline them, are the
# same for every robot and every process and are cached on disk like the two-link arm's.
_C_N, _C_P, _C_MASS, _C_CORIOLIS, _C_GRAVITY, _C_REGRESSOR, _C_FORWARD, _C_TAG = range(8)
_TAG = 271828182845904.0  # < 2**53, as every user-space address: exact in a float64

#: every callback set made in this process, kept for the life of the process (a few ctypes
#: thunks per robot structure): a constants array, or any copy of one, never holds a dangling
#: address in this process
_KEEP_ALIVE: list = []


class PinocchioConstants(np.ndarray):
    """A :class:`PinocchioModel`'s constants: ``[n, p]``, the addresses of the model's Pinocchio
    callbacks in this process, and a tag the kernels check.

    Not picklable: in another process the addresses would point anywhere (build the model there
    instead; studies do).  ``np.array(c)`` makes a plain copy, which is valid in this process only."""

    def __reduce__(self):
        raise TypeError("a PinocchioModel's constants hold this process's callback addresses and cannot be "
                        "pickled; build the model in the other process (from its URDF or robot name)")

    def __reduce_ex__(self, protocol):
        return self.__reduce__()


@intrinsic
def _call_address(typingctx, address, pointers):
    """Call the C function ``int64 f(void *, ...)`` at ``address`` with the integers of the tuple
    ``pointers`` as its pointer arguments; returns its result.

    The address is a run-time value (read from the constants array), not a constant of the
    machine code, so the code that calls it can be cached on disk and loaded by another process,
    which passes its own addresses.  (Here, beside its only callers, so that numba's cache of the
    kernels, keyed by this file, sees a change of it.)"""
    if not isinstance(address, _nbtypes.Integer) or not isinstance(pointers, _nbtypes.BaseTuple) or \
            not all(isinstance(t, _nbtypes.Integer) for t in pointers.types):
        return None
    count = len(pointers.types)

    def codegen(context, builder, signature, args):
        addr, values = args
        vp = _ir.IntType(8).as_pointer()
        fn = builder.inttoptr(addr, _ir.FunctionType(_ir.IntType(64), [vp] * count).as_pointer())
        return builder.call(fn, [builder.inttoptr(builder.extract_value(values, j), vp) for j in range(count)])

    return _nbtypes.int64(address, pointers), codegen


def _calls_python(fn):
    """A compiled kernel that calls Pinocchio back through :func:`_call_address` (cached on disk;
    a loop that binds it keeps the GIL, which every callback needs anyway)."""
    k = njit(fn, **dict(JIT_OPTIONS, nogil=False))
    k._dualadapt_calls_python = True
    return k


def _sizes(c):
    if c.shape[0] != _C_TAG + 1 or c[_C_TAG] != _TAG:
        raise ValueError("a Pinocchio kernel was given constants that are not a PinocchioModel's "
                         "(pass model.constants of this process)")
    return int(c[_C_N]), int(c[_C_P])


def _vec(x, size):
    if x.itemsize != 8 or x.shape[0] != size or (size > 1 and x.strides[0] != 8):
        raise ValueError("Pinocchio kernels need contiguous float64 arrays of the model's sizes")


def _mat(x, rows, cols):
    if x.itemsize != 8 or x.shape[0] != rows or x.shape[1] != cols or x.strides[1] != 8 or x.strides[0] != 8 * cols:
        raise ValueError("Pinocchio kernels need C-contiguous float64 arrays of the model's sizes")


def _mass(q, a, c, D):
    n, p = _sizes(c)
    _vec(q, n)
    _vec(a, p)
    _mat(D, n, n)
    if _call_address(np.int64(c[_C_MASS]), (q.ctypes.data, a.ctypes.data, D.ctypes.data)) == 0:
        D[:, :] = np.nan


def _coriolis(q, dq, a, c, C):
    n, p = _sizes(c)
    _vec(q, n)
    _vec(dq, n)
    _vec(a, p)
    _mat(C, n, n)
    if _call_address(np.int64(c[_C_CORIOLIS]), (q.ctypes.data, dq.ctypes.data, a.ctypes.data, C.ctypes.data)) == 0:
        C[:, :] = np.nan


def _gravity(q, a, c, G):
    n, p = _sizes(c)
    _vec(q, n)
    _vec(a, p)
    _vec(G, n)
    if _call_address(np.int64(c[_C_GRAVITY]), (q.ctypes.data, a.ctypes.data, G.ctypes.data)) == 0:
        G[:] = np.nan


def _regressor(q, dq, dq_r, ddq_r, c, Y, y0):
    n, p = _sizes(c)
    _vec(q, n)
    _vec(dq, n)
    _vec(dq_r, n)
    _vec(ddq_r, n)
    _mat(Y, n, p)
    _vec(y0, n)
    y0[:] = 0.0
    # (dq +- dq_r) / 2 into the first 2 n entries of Y (p >= 10 > 2): read before Y is written
    same = True
    for i in range(n):
        Y[i // p, i % p] = 0.5 * (dq[i] + dq_r[i])
        Y[(n + i) // p, (n + i) % p] = 0.5 * (dq[i] - dq_r[i])
        same = same and dq[i] == dq_r[i]
    base = Y.ctypes.data
    minus = 0 if same else base + 8 * n  # (dq_r = dq: the second half is zero, and its call is left out)
    if _call_address(np.int64(c[_C_REGRESSOR]), (q.ctypes.data, base, minus, ddq_r.ctypes.data, base)) == 0:
        Y[:, :] = np.nan


def _forward(q, dq, f, a, c, ddq):
    n, p = _sizes(c)
    _vec(q, n)
    _vec(dq, n)
    _vec(f, n)
    _vec(a, p)
    _vec(ddq, n)
    ddq[0] = 0.0  # (a compiled write: numba refuses a read-only ddq here rather than Pinocchio later)
    if _call_address(np.int64(c[_C_FORWARD]),
                    (q.ctypes.data, dq.ctypes.data, f.ctypes.data, a.ctypes.data, ddq.ctypes.data)) == 0:
        ddq[:] = np.nan
        return False
    return True


_sizes, _vec, _mat = (njit(f, **dict(JIT_OPTIONS, nogil=False)) for f in (_sizes, _vec, _mat))
#: numba kernels that hand Pinocchio the addresses of their arrays (checked contiguous and of the
#: model's sizes) through the C callbacks whose addresses ``c`` holds, about 2 us a call, so the
#: compiled closed loop and control law run around them.  A failed call fills its output with
#: NaN, which the loop reports, and leaves the exception with the model for the caller to raise.
COMPILED_KERNELS = ModelKernels(*(_calls_python(f) for f in (_mass, _coriolis, _gravity, _regressor, _forward)))


def _constants(py: _Kernels) -> PinocchioConstants:
    """The constants array of the models that share ``py``: sizes, callback addresses, tag."""
    cb = py.callbacks()
    _KEEP_ALIVE.append(cb)
    addresses = [ctypes.cast(cb[k], ctypes.c_void_p).value
                 for k in ("mass", "coriolis", "gravity", "regressor", "forward")]
    if not all(0 < v < 2 ** 53 for v in addresses):  # exact as float64 (every x86-64 / arm64 user address)
        raise RuntimeError(f"callback addresses {addresses} cannot be held exactly in a float64 array")
    c = np.array([py.n, py.p, *addresses, _TAG], dtype=np.float64).view(PinocchioConstants)
    c.setflags(write=False)
    return c


def _with_inertias(pin, model, a: np.ndarray):
    m = pin.Model(model)
    for i in range(1, model.njoints):
        m.inertias[i] = pin.Inertia.FromDynamicParameters(np.ascontiguousarray(a[10 * (i - 1):10 * i]))
    return m


def _check_physical(a: np.ndarray, names) -> None:
    """Every body: mass > 0 and a positive definite pseudo-inertia (a realisable rigid body)."""
    for i in range(a.shape[0] // 10):
        m, mcx, mcy, mcz, ixx, ixy, iyy, ixz, iyz, izz = a[10 * i:10 * i + 10]
        if not m > 0:
            raise ValueError(f"{names[10 * i]} (mass) must be > 0, got {m:g}")
        I = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
        h = np.array([mcx, mcy, mcz])
        J = np.zeros((4, 4))
        J[:3, :3] = 0.5 * np.trace(I) * np.eye(3) - I
        J[:3, 3] = J[3, :3] = h
        J[3, 3] = m
        if np.linalg.eigvalsh(J).min() < -1e-12 * max(1.0, np.abs(J).max()):  # point masses are semi-definite
            raise ValueError(f"body {names[10 * i].split('.')[0]}: the inertial parameters are not a physical rigid "
                             f"body (pseudo-inertia not positive semi-definite)")


class PinocchioModel(RobotModel):
    """A URDF robot through Pinocchio; build with :meth:`from_urdf` or :meth:`from_example_robot`."""

    def __init__(self, model, name: str = "robot", params=None, *, _source=None, _shared=None):
        pin = _pin()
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
        if _shared is not None:
            self._py, self._kernels_box = _shared
        elif _source is not None and _source in _SHARED:
            self._py, self._kernels_box = _SHARED[_source]
        else:
            self._py, self._kernels_box = _Kernels(model, self._params), [None, None]
            if _source is not None:
                _SHARED[_source] = (self._py, self._kernels_box)

    @classmethod
    def from_urdf(cls, path, *, locked_joints=(), gravity=None, name: str | None = None) -> "PinocchioModel":
        """Load a URDF; ``locked_joints`` (names) are fixed at zero; ``gravity`` (3-vector) replaces
        Pinocchio's default ``[0, 0, -9.81]``."""
        pin = _pin()
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"URDF {path} does not exist or is not a file")
        model = pin.buildModelFromUrdf(str(path))
        source = ("urdf", str(path.resolve()), path.stat().st_mtime_ns)
        return cls._finish(pin, model, locked_joints, gravity, name or path.stem, source)

    @classmethod
    def from_example_robot(cls, robot: str, *, locked_joints=(), gravity=None) -> "PinocchioModel":
        """A robot of example-robot-data (``panda``, ``ur5``, ...), e.g. the Panda with its fingers
        locked: ``from_example_robot("panda", locked_joints=("panda_finger_joint1", "panda_finger_joint2"))``."""
        pin = _pin()
        try:
            import example_robot_data as erd
        except ImportError:
            raise ImportError("example robots need example-robot-data-loaders: "
                              "pip install 'dualadapt[robots]'") from None
        model = erd.load(robot).model
        return cls._finish(pin, model, locked_joints, gravity, robot, ("example_robot", robot))

    @classmethod
    def paper_arm(cls) -> "PinocchioModel":
        """The paper's arm from the shipped URDF, gravity along -y (equals TwoLinkArm.paper())."""
        return cls.from_urdf(paper_urdf(), gravity=[0.0, -9.81, 0.0], name="paper_two_link")

    @classmethod
    def _finish(cls, pin, model, locked_joints, gravity, name, source):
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
        return cls(model, name, _source=key)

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
        """What the compiled kernels read besides the arrays (:class:`PinocchioConstants`):
        ``[n, p]``, the addresses of this model's Pinocchio callbacks (valid in this process
        only; not picklable) and a tag the kernels check."""
        box = self._kernels_box
        if box[1] is None:
            box[1] = _constants(self._py)
        return box[1]

    @property
    def kernels(self) -> ModelKernels:
        if _jit_enabled():
            return COMPILED_KERNELS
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
        return PinocchioModel(self._model, self._name, params=a, _source=self._source,
                              _shared=(self._py, self._kernels_box))

    def potential_energy(self, q) -> float:
        pin = _pin()
        d = self._model.createData()
        return float(pin.computePotentialEnergy(self._model, d, self._q("q", q)))

    def __repr__(self):
        return f"PinocchioModel({self._name!r}, {self.n_joints} joints, {self.n_params} parameters)"
