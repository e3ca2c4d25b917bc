"""MuJoCo's engine as the closed loop drives it: its global hooks while a run is under way
(:func:`engine_hooks`) and ``mj_step`` called from compiled code (:func:`step_address`,
:func:`call_engine`, :func:`engine_steps`).

**Stepping from compiled code.**  ``mj_step(m, d)`` is a C function of the library the ``mujoco``
bindings run (``libmujoco`` in the package's folder).  The closed loop calls it by its address,
read at run time (the machine code, cached on disk, is the same in every process), with the
addresses of the ``mjModel`` and ``mjData`` behind ``MjModel._address`` and ``MjData._address``:
no Python between two samples.  The address is used only after a check that the library found is
the bindings' own: a callback set through the bindings must appear in its ``mjcb_passive``
(a second copy of the library would step without the hooks).  Where that check fails
(:func:`step_address` returns None) the loop steps MuJoCo from Python, with the same result.
Called so, ``mj_step`` is outside the bindings' guard that turns MuJoCo's fatal errors
(``mju_error``: an arena too small for the model's constraints, say) into ``mujoco.FatalError``:
such an error ends the process, with MuJoCo's message.  The loop's models meet none (no contacts
by default, a fixed set of constraints); a run that warns (an unstable state) stops as a
divergence, as before.

**The hooks.**  MuJoCo's callbacks are globals of the library: the passive-force callback (the
scenario's friction law applied at every evaluation of the dynamics) and the warning handler
(an unstable state, which MuJoCo answers by resetting its data).  Both are ctypes function
pointers, which MuJoCo calls directly: an exception in them (Ctrl-C arriving while they run)
never crosses MuJoCo's C frames, where it would end the process (``"ERROR: Python exception
raised"``).  It is kept, the run stops at the next step, and the caller raises it
(:meth:`EngineHooks.raise_error`).  One run at a time in a process.
"""

from __future__ import annotations

import ctypes
import gc
import sys
import threading
from contextlib import contextmanager
from functools import lru_cache
from pathlib import Path

import numpy as np
from llvmlite import ir as _ir
from numba import types as _nbtypes
from numba.extending import intrinsic

from .._jit import helper, higher_order, instantiate, jit_enabled, unbound
from ..friction.model import flat_kernel
from ..plant import event_row
from .model import _mujoco

__all__ = ["EngineHooks", "engine_hooks", "engine_addresses", "step_address", "call_engine", "engine_steps"]

#: bound by instantiate(): the plant's friction kernel
PLANT_FRICTION = unbound("PLANT_FRICTION")

#: MuJoCo's callback types: ``void mjcb_passive(const mjModel *, mjData *)``,
#: ``void mju_user_warning(const char *)``
_PASSIVE = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_void_p)
_WARNING = ctypes.CFUNCTYPE(None, ctypes.c_char_p)

#: ``EngineHooks.stop`` values: running, MuJoCo warned (an unstable state), a callback raised
RUNNING, WARNED, RAISED = 0, 1, 2

_ONE_RUN = threading.Lock()


@intrinsic
def call_engine(typingctx, address, model, data):
    """Call ``void f(const mjModel *m, mjData *d)`` at the run-time ``address`` (``mj_step``) with
    the integer addresses ``model`` and ``data``."""
    if not all(isinstance(t, _nbtypes.Integer) for t in (address, model, data)):
        return None

    def codegen(context, builder, signature, args):
        addr, m, d = args
        vp = _ir.IntType(8).as_pointer()
        fn = builder.inttoptr(addr, _ir.FunctionType(_ir.VoidType(), [vp, vp]).as_pointer())
        builder.call(fn, [builder.inttoptr(m, vp), builder.inttoptr(d, vp)])
        return context.get_dummy_value()

    return _nbtypes.none(address, model, data), codegen


@helper
def engine_steps(engine, count, stop):
    """``count`` calls of ``mj_step`` (``engine = [address, model, data]``), stopped after a step
    that set ``stop[0]``; returns the steps taken."""
    for i in range(count):
        call_engine(engine[0], engine[1], engine[2])
        if stop[0] != 0:
            return i + 1
    return count


@higher_order
def add_friction(t, q, dq, friction, event_times, F, out):
    """``out -= F(q, dq)``: the plant's friction law in force at ``t``, a torque that resists the
    motion, added to MuJoCo's passive forces ``out`` (``qfrc_passive``, the passive-force callback)."""
    PLANT_FRICTION(q, dq, friction[event_row(t, event_times)], F[0:0], F[0:0], F)
    for i in range(F.shape[0]):
        out[i] -= F[i]


def _library_paths(folder: Path) -> list[Path]:
    return [p for pattern in ("libmujoco.so*", "libmujoco*.dylib", "mujoco.dll") for p in sorted(folder.glob(pattern))]


def _bindings_library(mj, lib) -> bool:
    """Whether the loaded library ``lib`` is the one the bindings run: a callback set through them
    shows in its ``mjcb_passive`` (another copy of the library has globals of its own)."""
    probe = _PASSIVE(lambda _m, _d: None)
    with _ONE_RUN:
        mj.set_mjcb_passive(probe)
        try:
            return ctypes.c_void_p.in_dll(lib, "mjcb_passive").value == ctypes.cast(probe, ctypes.c_void_p).value
        except ValueError:  # (no such symbol)
            return False
        finally:
            mj.set_mjcb_passive(None)


@lru_cache(maxsize=1)
def step_address() -> int | None:
    """The address of ``mj_step`` in the MuJoCo library the bindings run, or None where it cannot
    be found or is not theirs (then the loop steps MuJoCo from Python); None too where numba runs
    everything as Python.  (Not to be called inside :func:`engine_hooks`: it sets the passive
    callback for its check.)"""
    if not jit_enabled():
        return None
    mj = _mujoco()
    for path in _library_paths(Path(mj.__file__).parent):
        try:
            lib = ctypes.CDLL(str(path))
            step = ctypes.cast(lib.mj_step, ctypes.c_void_p).value
        except (OSError, AttributeError):
            continue
        if _bindings_library(mj, lib):
            return step
    return None


def engine_addresses(m, d, compiled: bool) -> np.ndarray:
    """``[mj_step, model, data]`` addresses for :func:`engine_steps` and the closed loop: MuJoCo
    stepped from compiled code, where ``compiled`` code may step it and :func:`step_address` finds
    the bindings' ``mj_step``; zeros otherwise (MuJoCo is then stepped from Python)."""
    address = step_address() if compiled else None
    return np.array([address, m._address, d._address] if address else [0, 0, 0], dtype=np.int64)


class EngineHooks:
    """What :func:`engine_hooks` collects during a run: MuJoCo's ``warnings`` (text), the first
    exception a callback met (``error``), and ``stop``, an ``int64[1]`` flag the compiled loop
    reads after every step (:data:`WARNED` or :data:`RAISED` once either happened)."""

    def __init__(self):
        self.warnings: list[str] = []
        self.error: BaseException | None = None
        self.stop = np.zeros(1, dtype=np.int64)

    def warned(self, message: bytes) -> None:
        self.warnings.append(message.decode(errors="replace"))
        if self.stop[0] == RUNNING:
            self.stop[0] = WARNED

    def raised(self, exc: BaseException) -> None:
        if self.error is None:
            self.error = exc
        self.stop[0] = RAISED

    def raise_error(self) -> None:
        """Raise the exception a callback met, if one did."""
        if self.error is not None:
            err, self.error = self.error, None
            raise err


def _ours(u) -> bool:
    """Whether the exception ``sys.unraisablehook`` received came out of one of the package's
    ctypes callbacks (marked ``_dualadapt_callback``): ``u.object`` is the callback up to Python
    3.12; from 3.13 it is None, and the traceback's innermost frame is the callback's own."""
    if getattr(u.object, "_dualadapt_callback", False):
        return True
    if u.object is not None or "ctypes callback" not in (u.err_msg or ""):
        return False
    tb = u.exc_traceback
    while tb is not None and tb.tb_next is not None:
        tb = tb.tb_next
    return tb is not None and tb.tb_frame.f_globals.get("__name__", "").startswith("dualadapt.")


@contextmanager
def engine_hooks(plant, d):
    """While in the block: MuJoCo's passive-force callback applies the plant's friction law to
    ``d`` at every evaluation of the dynamics (``friction = "exact"``; nothing for native
    friction), and MuJoCo's warnings are collected instead of printed and written to
    ``MUJOCO_LOG.TXT``; the block receives the :class:`EngineHooks`.  An exception raised in the
    friction callback is kept there and stops the run; so is one that escapes a callback's first
    line, before its own ``try`` (Ctrl-C arriving as it starts), ours or a Pinocchio model's (its
    other exceptions the model keeps, and raises after the run).  The garbage collector is paused
    in the block (the callbacks make short-lived objects only).  One block at a time in a process
    (the hooks are MuJoCo's globals)."""
    mj = _mujoco()
    hooks = EngineHooks()

    def on_warning(message):
        hooks.warned(message)

    on_warning._dualadapt_callback = True
    warning = _WARNING(on_warning)
    passive = None
    if plant.engine.friction == "exact":
        adder = instantiate(add_friction, (("PLANT_FRICTION", flat_kernel(plant.friction_model)),), jit_enabled())
        pdata = plant.data()
        qpos, qvel, qfrc = d.qpos, d.qvel, d.qfrc_passive
        rows, times, F = pdata.friction, pdata.event_times, np.zeros(plant.n_joints)

        def apply_friction(_m, _d):
            try:
                adder(d.time, qpos, qvel, rows, times, F, qfrc)
            except BaseException as exc:  # noqa: BLE001 - handed to the caller (Ctrl-C included)
                hooks.raised(exc)

        apply_friction._dualadapt_callback = True
        passive = _PASSIVE(apply_friction)

    with _ONE_RUN:
        previous_hook, collecting = sys.unraisablehook, gc.isenabled()

        def unraisable(u):
            # (an exception a ctypes callback let out: ours is kept, anything else goes to the
            # hook there was)
            if isinstance(u.exc_value, BaseException) and _ours(u):
                hooks.raised(u.exc_value)
            else:
                previous_hook(u)

        try:
            sys.unraisablehook = unraisable
            gc.disable()
            mj.set_mju_user_warning(warning)
            if passive is not None:
                mj.set_mjcb_passive(passive)
            yield hooks
        finally:
            # (MuJoCo's pointers first: the thunks go with this frame)
            mj.set_mjcb_passive(None)
            mj.set_mju_user_warning(None)
            sys.unraisablehook = previous_hook
            if collecting:
                gc.enable()
