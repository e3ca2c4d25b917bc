r"""Every new kernel run once as Python on buffers of exactly its declared sizes.

Compiled code does not check an index: a kernel that writes one entry past its state (declared 1,
written 2) overwrites whatever lies next in memory, and one that writes fewer entries than it
declares leaves the integrator a stale derivative.  So when a controller or a plant is built, each
kernel it has not met before is run once as plain Python (:func:`check_terms`,
:func:`check_friction`), uncompiled, with every helper it calls, on views of exactly the declared
shapes:

* the data, the state and the signals read-only, the state derivative, the scratch and the outputs
  filled with NaN;
* a read or write outside a block, a write into an input, a read of scratch not yet written, an
  entry of ``dz`` (or of a friction model's ``F``) left unwritten, a signature other than the
  contract's, and an allocation (a compiled kernel allocates nothing) are refused with a
  :class:`KernelError` that names the term or friction model, the block, its declared shape and
  the index used, and the kernel's line.

A kernel is checked once per layout (its source, every block's name and shape, the sizes): the
result is kept in the process and in a marker beside numba's cache, so a warm run pays nothing.
One run takes one path through the kernel: a branch never taken there is not checked (run with
``NUMBA_BOUNDSCHECK=1`` to have the compiled code check every index, ``docs/architecture.md``).
"""

from __future__ import annotations

import hashlib
import inspect
import os
import types as _pytypes
from contextlib import contextmanager
from functools import lru_cache
from pathlib import Path

import numpy as np

from ._jit import _TEMPLATES, _stamp, package_digest
from .views import python_views, state_blocks

__all__ = ["KernelError", "check_terms", "check_friction"]

TERM_SIGNATURE = "kernel(S, d, z, dz, w, tau, fhat)"
FRICTION_SIGNATURE = "kernel(q, dq, d, z, dz, F)"


class KernelError(ValueError):
    """A kernel breaks its contract (module docstring); the message says where and how."""


class _Watch:
    active = False
    owner = ""


@contextmanager
def _watching(owner: str):
    _Watch.active, _Watch.owner = True, owner
    try:
        yield
    finally:
        _Watch.active = False


def _index_text(idx) -> str:
    if isinstance(idx, tuple):
        return ", ".join(_index_text(i) for i in idx)
    if isinstance(idx, slice):
        return f"{'' if idx.start is None else idx.start}:{'' if idx.stop is None else idx.stop}"
    return repr(idx) if not isinstance(idx, (int, np.integer)) else str(int(idx))


class _Buffer(np.ndarray):
    """A view of a declared block that names itself when an index misses it."""

    _what = "buffer"
    _role = "input"  # "input" (read-only), "output" (written before read) or "inout"
    _block_shape = ()

    def __array_finalize__(self, obj):
        if obj is not None:
            self._what = getattr(obj, "_what", "buffer")
            self._role = getattr(obj, "_role", "input")
            self._block_shape = getattr(obj, "_block_shape", ())
        if _Watch.active and self.base is None and self.ndim > 0:  # (a 0-d temporary is a number)
            raise KernelError(f"{_Watch.owner}: its kernel allocates an array (from {self._what}); a kernel "
                              "allocates nothing: declare a scratch block and write into it")

    def __iter__(self):
        # (unpacking and for-loops as compiled code runs them: over the first axis, to its end)
        for i in range(self.shape[0] if self.ndim else 0):
            yield self[i]

    def _declared(self) -> str:
        return f"{self._what}, declared with shape {tuple(self._block_shape)}"

    def __getitem__(self, idx):
        try:
            value = super().__getitem__(idx)
        except IndexError as exc:
            raise KernelError(f"{_Watch.owner}: its kernel reads {self._what}[{_index_text(idx)}], outside "
                              f"{self._declared()} ({exc})") from None
        if self._role == "output" and np.ndim(value) == 0 and np.isnan(value):
            raise KernelError(f"{_Watch.owner}: its kernel reads {self._what}[{_index_text(idx)}] before writing it "
                              f"({self._declared()}; scratch and outputs start undefined)")
        return value

    def __setitem__(self, idx, value):
        try:
            super().__setitem__(idx, value)
        except IndexError as exc:
            raise KernelError(f"{_Watch.owner}: its kernel writes {self._what}[{_index_text(idx)}], outside "
                              f"{self._declared()} ({exc})") from None
        except ValueError as exc:
            if "read-only" not in str(exc):
                raise
            raise KernelError(f"{_Watch.owner}: its kernel writes {self._what}[{_index_text(idx)}], an input "
                              "(a kernel writes only dz, its scratch and the torque)") from None


def _buffer(values, what: str, role: str) -> _Buffer:
    b = np.array(values, dtype=np.float64).view(_Buffer)
    b._what, b._role, b._block_shape = what, role, b.shape
    if role == "input":
        b.setflags(write=False)
    return b


class _Views:
    """``python_views`` over a :class:`_Buffer`, each field named ``<prefix>.<block>``."""

    @staticmethod
    def of(blocks, values, prefix: str, role: str, scalars: bool = False):
        views = python_views(blocks, np.asarray(values, dtype=np.float64).reshape(-1), scalars)
        fields = []
        for (name, shape, _), v in zip(blocks, views):
            fields.append(v if isinstance(v, float) else _buffer(v, f"{prefix}.{name}", role))
        return type(views)(*fields)


class _NumpyGuard:
    """``numpy`` as a checked kernel sees it: a call that returns a new array is an allocation."""

    def __getattr__(self, name):
        obj = getattr(np, name)
        if not callable(obj) or isinstance(obj, type):
            return obj

        def call(*args, **kwargs):
            out = obj(*args, **kwargs)
            if isinstance(out, np.ndarray) and out.base is None:
                raise KernelError(f"{_Watch.owner}: its kernel calls np.{name}, which allocates an array; a kernel "
                                  "allocates nothing: declare a scratch block and write into it")
            return out

        return call


_NP = _NumpyGuard()


def _python(fn, bindings: dict, memo: dict):
    """``fn`` (a template, a compiled kernel or a helper) as plain Python, with ``bindings`` bound
    and every compiled helper it calls replaced by its own Python source, recursively."""
    key = id(fn)
    if key in memo:
        return memo[key]
    f = getattr(fn, "py_func", fn)
    if not isinstance(f, _pytypes.FunctionType) or getattr(f, "_dualadapt_checked_stub", False):
        return fn
    glb = dict(f.__globals__)
    glb.update(bindings)
    glb.update(dict(getattr(f, "__bound__", ())))  # (what a bound template binds itself holds)
    out = _pytypes.FunctionType(f.__code__, glb, f.__name__, f.__defaults__, f.__closure__)
    memo[key] = out
    names = set(f.__code__.co_names)
    for const in f.__code__.co_consts:
        if isinstance(const, _pytypes.CodeType):
            names |= set(const.co_names)
    for name in names:
        obj = glb.get(name)
        if obj is np:
            glb[name] = _NP
        elif hasattr(obj, "py_func") or id(obj) in _TEMPLATES or (
                isinstance(obj, _pytypes.FunctionType) and getattr(obj, "__module__", "").startswith("dualadapt")):
            glb[name] = _python(obj, bindings, memo)
    return out


def _where(exc: BaseException, codes) -> str:
    """``file:line`` of the innermost frame of ``exc`` in one of ``codes``' files."""
    files = {c.co_filename for c in codes}
    tb, found = exc.__traceback__, ""
    while tb is not None:
        if tb.tb_frame.f_code.co_filename in files or "dualadapt" not in tb.tb_frame.f_code.co_filename:
            found = f" (at {tb.tb_frame.f_code.co_filename}:{tb.tb_lineno})"
        tb = tb.tb_next
    return found


def _origin(cls) -> str:
    """``Name in file`` of a class (or ``module.Name`` where it has no file)."""
    try:
        return f"{cls.__qualname__} in {inspect.getfile(cls)}"
    except (TypeError, OSError):
        return f"{cls.__module__}.{cls.__qualname__}"


def _defined(kernel) -> str:
    """`` (kernel NAME at FILE:LINE)`` of a kernel function."""
    f = getattr(kernel, "py_func", kernel)
    code = getattr(f, "__code__", None)
    return "" if code is None else f" (kernel {f.__name__} at {code.co_filename}:{code.co_firstlineno})"


def _signature_check(kernel, owner: str, count: int, contract: str) -> None:
    f = getattr(kernel, "py_func", kernel)
    if not callable(f):
        raise KernelError(f"{owner}: its kernel {kernel!r} is not a function; a kernel is {contract}")
    try:
        sig = inspect.signature(f)
        sig.bind(*range(count))
    except (TypeError, ValueError):
        shown = f"{getattr(f, '__name__', 'kernel')}{sig}" if "sig" in locals() else repr(f)
        raise KernelError(f"{owner}: its kernel {shown} does not take the {count} arguments every kernel is "
                          f"called with: {contract}{_defined(kernel)}") from None


def _run(fn, args, owner: str, kernel) -> None:
    codes = [getattr(getattr(kernel, "py_func", kernel), "__code__", None)]
    try:
        with _watching(owner):
            fn(*args)
    except KernelError as exc:
        raise KernelError(str(exc) + _where(exc, [c for c in codes if c])) from None
    except Exception as exc:  # (whatever a user's kernel raises on its own buffers is its fault)
        raise KernelError(f"{owner}: its kernel fails on buffers of its declared sizes: "
                          f"{type(exc).__name__}: {exc}{_where(exc, [c for c in codes if c])}") from None


def _unwritten(blocks, dz: np.ndarray, labels_of) -> list[str]:
    out = []
    for name, shape, start in blocks:
        size = int(np.prod(shape, dtype=np.int64))
        bad = np.nonzero(np.isnan(np.asarray(dz).reshape(-1)[start:start + size]))[0]
        if bad.size:
            labels = labels_of(name)
            out.append(f"{name}[{', '.join(labels[j] for j in bad[:6])}{', ...' if bad.size > 6 else ''}]")
    return out


# -- the cache of checks ------------------------------------------------------------------------
_CHECKED: set[str] = set()


@lru_cache(maxsize=1)
def _marker_dir() -> Path | None:
    from numba.core import config

    base = Path(config.CACHE_DIR) if config.CACHE_DIR else Path(__file__).resolve().parent / "__pycache__"
    path = base / "kernel-checks"
    try:
        path.mkdir(parents=True, exist_ok=True)
        return path if os.access(path, os.W_OK) else None
    except OSError:
        return None


def _seen(key: str) -> bool:
    if key in _CHECKED:
        return True
    d = _marker_dir()
    if d is not None and (d / key).exists():
        _CHECKED.add(key)
        return True
    return False


def _remember(key: str) -> None:
    _CHECKED.add(key)
    d = _marker_dir()
    if d is not None:
        try:
            (d / key).touch()
        except OSError:
            pass


@lru_cache(maxsize=None)
def _key(kind: str, kernels: tuple, *layout) -> str:
    """The name of a check: the package, the kernels' source (and what they bind), the layout."""
    parts = [package_digest(), kind, *map(_kernel_stamp, kernels), *map(str, layout)]
    return hashlib.sha1("|".join(parts).encode()).hexdigest()


def _kernel_stamp(fn) -> str:
    bound = getattr(getattr(fn, "py_func", fn), "__bound__", ())
    return _stamp(fn) + "".join(f"|{k}={_stamp(v)}" for k, v in bound if callable(v))


# -- terms -------------------------------------------------------------------------------------
def _signals(controller, signals, rng):
    n = controller.n_joints
    q, dq, q_d, dq_d, ddq_d = (rng.uniform(-1.0, 1.0, n) for _ in range(5))
    lam = np.asarray(controller.law.lam)
    e, de = q - q_d, dq - dq_d
    values = dict(q=q, dq=dq, q_d=q_d, dq_d=dq_d, ddq_d=ddq_d, e=e, de=de, s=de + lam @ e, dq_r=dq_d - lam @ e,
                  ddq_r=ddq_d - lam @ de)
    sig = {k: _buffer(v, f"S.{k}", "input") for k, v in values.items()}
    constants = np.require(controller.model.constants, np.float64, "C")
    return signals(**sig, constants=constants), values


def _regressor_for_check(model, owner: str):
    n, p = model.n_joints, model.n_params

    def REGRESSOR(q, dq, dq_r, ddq_r, c, Y, y0):
        for name, arr, shape in (("Y", Y, (n, p)), ("y0", y0, (n,))):
            if np.shape(arr) != shape:
                what = getattr(arr, "_what", "an array")
                raise KernelError(f"{owner}: its kernel hands REGRESSOR {what} of shape {np.shape(arr)} as {name}; "
                                  f"the regressor writes {shape} (N_JOINTS x N_PARAMS)")
        args = [np.array(v, dtype=np.float64) for v in (q, dq, dq_r, ddq_r)]
        was, _Watch.active = _Watch.active, False
        try:
            Yv, y0v = model.regressor(*args)
            Y[...] = Yv
            y0[...] = y0v
        finally:
            _Watch.active = was

    REGRESSOR._dualadapt_checked_stub = True
    return REGRESSOR


def _inverse_for_check(model, owner: str):
    n, p = model.n_joints, model.n_params

    def INVERSE(q, dq, ddq, a, c, tau):
        for name, arr, shape in (("a", a, (p,)), ("tau", tau, (n,))):
            if np.shape(arr) != shape:
                what = getattr(arr, "_what", "an array")
                raise KernelError(f"{owner}: its kernel hands INVERSE {what} of shape {np.shape(arr)} as {name}; "
                                  f"the inverse dynamics take {shape}")
        was, _Watch.active = _Watch.active, False
        try:
            tau[...] = model.with_params(np.array(a, dtype=np.float64)).inverse_dynamics(
                *(np.array(v, dtype=np.float64) for v in (q, dq, ddq)))
        finally:
            _Watch.active = was

    INVERSE._dualadapt_checked_stub = True
    return INVERSE


def check_terms(controller, signals) -> None:
    """Run each term kernel of ``controller`` (and its finishing kernel) once as Python on
    buffers of its declared sizes; :class:`KernelError` where one breaks the contract.
    ``signals`` is the law's :class:`~dualadapt.controllers.law.Signals` (what the kernels read)."""
    model = controller.model
    n, p = model.n_joints, model.n_params
    rng = None
    for k, (term, lt, call) in enumerate(zip(controller.terms, controller.lowered, controller.calls)):
        who = f"term {k + 1} of controller {controller.name!r} ({term.kind or type(term).__name__}, " \
              f"{_origin(type(term))})"
        kernels = (lt.kernel,) + (() if lt.finish is None else (lt.finish,))
        key = _key("term", kernels, lt.data_layout.signature, tuple((st.name, st.shape) for st in lt.states),
                   lt.scratch_layout.signature, n, p)
        if _seen(key):
            continue
        for kern in kernels:
            _signature_check(kern, who, 7, TERM_SIGNATURE)
        if rng is None:
            rng = np.random.default_rng(20261222)
            S, _ = _signals(controller, signals, rng)
        bindings = {name: value for name, value in controller.bindings() if isinstance(value, int)}
        bindings["REGRESSOR"] = _regressor_for_check(model, who)
        if bindings.get("HAS_INVERSE"):
            bindings["INVERSE"] = _inverse_for_check(model, who)
        data_blocks = tuple((b.name, b.shape, b.start) for b in lt.data_layout.blocks)
        zb = state_blocks(lt.states)
        wb = tuple((b.name, b.shape, b.start) for b in lt.scratch_layout.blocks)
        z0 = np.concatenate([st.initial.reshape(-1) for st in lt.states]) if lt.states else np.zeros(0)
        d = _Views.of(data_blocks, lt.packed, "d", "input", scalars=True)
        z = _Views.of(zb, z0, "z", "input")
        dz_flat = np.full(lt.state_size, np.nan)
        dz = _Views.of(zb, dz_flat, "dz", "output")
        w = _Views.of(wb, np.full(lt.scratch_size, np.nan), "w", "output")
        tau, fhat = _buffer(np.zeros(n), "tau", "inout"), _buffer(np.zeros(n), "fhat", "inout")
        for kern in kernels:
            _run(_python(kern, bindings, {}), (S, d, z, dz, w, tau, fhat), who, kern)
        written = np.concatenate([np.asarray(v).reshape(-1) for v in dz]) if lt.states else np.zeros(0)
        labels = {st.name: st.labels for st in lt.states}
        missing = _unwritten(zb, written, lambda name: labels[name])
        if missing:
            raise KernelError(f"{who}: its kernel leaves {', '.join('dz.' + m for m in missing)} unwritten; a kernel "
                              "writes every entry of its states' derivative (0 where a state holds)"
                              + "".join(map(_defined, kernels)))
        for name, arr in (("tau", tau), ("fhat", fhat)):
            if not np.all(np.isfinite(np.asarray(arr))):
                raise KernelError(f"{who}: its kernel makes {name} {np.asarray(arr).tolist()} from finite inputs")
        _remember(key)


# -- friction models ---------------------------------------------------------------------------
def check_friction(model, where: str = "the plant") -> None:
    """Run the kernel of the friction ``model`` once as Python on buffers of its declared sizes
    (module docstring); ``where`` says whose friction it is in the message."""
    kernel = type(model).kernel
    who = f"friction model {model.kind or type(model).__name__} of {where} ({_origin(type(model))})"
    layout = model.data_layout
    st = model.state
    states = () if st is None else (st,)
    n = model.n_joints
    key = _key("friction", (kernel,), layout.signature, tuple((s.name, s.shape) for s in states), n)
    if _seen(key):
        return
    _signature_check(kernel, who, 6, FRICTION_SIGNATURE)
    rng = np.random.default_rng(20261222)
    q = _buffer(rng.uniform(-1.0, 1.0, n), "q", "input")
    dq = _buffer(rng.uniform(-1.0, 1.0, n), "dq", "input")
    blocks = tuple((b.name, b.shape, b.start) for b in layout.blocks)
    d = _Views.of(blocks, model.packed_data, "d", "input", scalars=True)
    zb = state_blocks(states)
    z0 = st.initial.reshape(-1) if st is not None else np.zeros(0)
    z = _Views.of(zb, z0, "z", "input")
    dz = _Views.of(zb, np.full(z0.size, np.nan), "dz", "output")
    F = _buffer(np.full(n, np.nan), "F", "output")
    _run(_python(kernel, {}, {}), (q, dq, d, z, dz, F), who, kernel)
    if np.any(np.isnan(np.asarray(F))):
        bad = np.nonzero(np.isnan(np.asarray(F)))[0] + 1
        raise KernelError(f"{who}: its kernel leaves F of joints {bad.tolist()} unwritten; it writes the friction "
                          f"torque of every joint (F has {n} entries){_defined(kernel)}")
    written = np.concatenate([np.asarray(v).reshape(-1) for v in dz]) if states else np.zeros(0)
    missing = _unwritten(zb, written, lambda name: st.labels)
    if missing:
        raise KernelError(f"{who}: its kernel leaves {', '.join('dz.' + m for m in missing)} unwritten; a kernel "
                          f"writes every entry of its state's derivative{_defined(kernel)}")
    _remember(key)

