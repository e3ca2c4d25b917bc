r"""Pinocchio's own functions called from compiled code: the callback path of
:class:`~dualadapt.models.pinocchio_model.PinocchioModel` (``dynamics="pinocchio"``, or a robot
the compiled dynamics of :mod:`.tree` cannot take).

:class:`~dualadapt.models.pinocchio_model.PinocchioModel` on this path implements the
:class:`~dualadapt.models.base.RobotModel` interface with:

* ``D(q)``: ``pinocchio.crba`` (the full symmetric matrix);
* ``C(q, dq)``: ``pinocchio.computeCoriolisMatrix``, which keeps :math:`\dot D - 2C` skew-symmetric
  and equals the Christoffel matrix of the compiled path to rounding (``tests/test_tree.py``);
* ``G(q)``: ``pinocchio.computeGeneralizedGravity``;
* the two-velocity regressor from two calls of Pinocchio's joint torque regressor
  ``R(q, v, a)`` (``R pi = rnea(q, v, a)``), using the symmetry of the Christoffel form
  :math:`C(q, v) w = C(q, w) v` (NOTES.md):

  .. math::

      D\ddot q_r + C(q,\dot q)\dot q_r + G = \Bigl[R(q, v_+, \ddot q_r) - R_0(q, v_-, 0)\Bigr]\pi
      + y_0, \qquad v_\pm = (\dot q \pm \dot q_r)/2,\qquad y_0 = \operatorname{armature} \circ \ddot q_r,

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
:attr:`~dualadapt.models.pinocchio_model.PinocchioModel.constants`, so their machine code, and
the loops that bind them, are cached on disk and loaded by the next process like the two-link
arm's.
"""

from __future__ import annotations

import ctypes
import threading
import traceback

import numpy as np
from llvmlite import ir as _ir
from numba.core import types as _nbtypes
from numba.extending import intrinsic

from .._jit import CALLS_PYTHON, JIT_OPTIONS, njit
from .base import ModelKernels

__all__ = ["COMPILED_KERNELS", "PinocchioConstants"]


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

    def __init__(self, pin, model, params: np.ndarray):
        self.pin = pin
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
        self.known_part(ddq_r, y0)

    def known_part(self, ddq_r, y0):
        """``y0``: the armature's torque (a known constant of the robot; the regressor has no
        column for it)."""
        np.multiply(self.model.armature, ddq_r, out=y0)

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
                regressor=((vec, vec, vec, vec, ymat, vec),
                           lambda q, up, um, w, Y, y0: (self.regressor_halves(q, up, um, w, Y),
                                                        self.known_part(w, y0))),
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
    setattr(k, CALLS_PYTHON, True)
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
    # (dq +- dq_r) / 2 into the first 2 n entries of Y (p >= 10 > 2): read before Y is written
    same = True
    for i in range(n):
        Y[i // p, i % p] = 0.5 * (dq[i] + dq_r[i])
        Y[(n + i) // p, (n + i) % p] = 0.5 * (dq[i] - dq_r[i])
        same = same and dq[i] == dq_r[i]
    base = Y.ctypes.data
    minus = 0 if same else base + 8 * n  # (dq_r = dq: the second half is zero, and its call is left out)
    if _call_address(np.int64(c[_C_REGRESSOR]), (q.ctypes.data, base, minus, ddq_r.ctypes.data, base,
                                                 y0.ctypes.data)) == 0:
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


