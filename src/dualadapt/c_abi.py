"""The controller step and the plant step as C functions, for a loop outside Python.

:meth:`RealTimeController.compiled <dualadapt.RealTimeController.compiled>` gives
:func:`controller_function`, a numba ``cfunc`` with the plain C signature ::

    int32_t step(double t, const double *q, const double *dq, const double *z,
                 double *z_next, double *tau);

``q, dq`` (``n``) measured; ``z`` (the controller's state, ``n_states``) in, ``z_next`` out;
``tau`` (``n``) out, and in: with a torque-rate limit the torque is kept within its rate of the
``tau`` it is handed, the torque sent at the previous sample (a loop that keeps one buffer for
it, as a robot's reports its last command, has it there; zeros at the first).  It returns 1
where the torque was clipped to its limit, 0 otherwise, and a negative code where an input is
not finite (-1 ``q``, -2 ``dq``, -3 ``z``, -4 to -6 the bound reference's position, velocity or
acceleration; nothing is written then).  The law's data, the reference and the step's work
arrays are bound when it is built: their addresses are constants of its machine code, the arrays
kept alive by the returned :class:`CFunction`.  It is the very step of
:meth:`~dualadapt.RealTimeController.step` (the same compiled function on the same numbers: the
same torque to the bit), called without Python: no GIL, no allocation (its arrays are views of
the bound memory and of the caller's), so a real-time thread in C, Rust or C++ can call it
through its address.  Like a
:class:`~dualadapt.RealTimeController`, one function serves one loop (its work arrays are its
own).

:func:`plant_function` gives the simulated robot one control period at a time, ::

    int32_t plant(double t, double *x, const double *tau);

``x = [q, dq, the plant's parts' states]`` advanced in place over the period by the plant's RK4
steps with ``tau`` held (:func:`dualadapt.simulate.plant_period`, the sampled-data loop's own);
0, or 1 (not finite) / 3 (``D(q)`` not positive definite).  Each keeps its work on the stack,
about 64 kB for a URDF robot's kernels: a thread that calls them needs a stack of at least 1 MB
(the harness gives its loop 8 MB).  :mod:`dualadapt.harness` runs both in
a POSIX thread.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import carray, cfunc, types
from numba.extending import intrinsic

from ._jit import calls_python, instantiate, jit_enabled
from .plant import PlantWork, plant_bindings
from .simulate import plant_period

__all__ = ["CFunction", "controller_function", "plant_function"]


def _pointer_at(item):
    """An intrinsic giving the ``item *`` at an integer address (a constant of the generated
    code)."""
    ptr = types.CPointer(item)

    def typer(typingctx, address):
        if not isinstance(address, types.Integer):
            return None

        def codegen(context, builder, sig, args):
            return builder.inttoptr(args[0], context.get_value_type(ptr))

        return ptr(address), codegen

    typer.__name__ = f"{item}_at"
    return intrinsic(typer)


_f64_at = _pointer_at(types.float64)  # double *
_i64_at = _pointer_at(types.int64)  # int64_t *


@dataclass(frozen=True, eq=False)
class CFunction:
    """A compiled function with a C ABI: its ``address`` (what a C caller takes), its C
    ``prototype``, a ``ctypes`` function to call it from Python (tests, the fallback loop), the
    arrays its machine code reads by address (kept alive as long as this object) and ``meta``,
    the sizes and period it was built for (``kind``, ``n``, ``nz`` or ``nx``, ``period``)."""

    address: int
    prototype: str
    ctypes: Any
    keep: tuple
    cfunc: Any
    meta: dict

    def __call__(self, *args):
        return self.ctypes(*args)


def _array_expr(name: str, a: np.ndarray) -> str:
    at = "_i64_at" if a.dtype == np.int64 else "_f64_at"
    return f"carray({at}({a.ctypes.data}), {tuple(int(k) for k in a.shape)!r})"


def _bound(arrays: dict) -> tuple[list[str], list]:
    """Source lines binding each named array (or named tuple of arrays) to its memory, and the
    arrays to keep alive."""
    lines, keep = [], []
    for name, value in arrays.items():
        if isinstance(value, tuple):  # a named tuple of arrays
            parts = []
            for k, a in enumerate(value):
                a = _owned(a)
                keep.append(a)
                parts.append(_array_expr(f"{name}_{k}", a))
            lines.append(f"    {name} = {type(value).__name__}({', '.join(parts)})")
        else:
            a = _owned(value)
            keep.append(a)
            lines.append(f"    {name} = {_array_expr(name, a)}")
    return lines, keep


def _owned(a) -> np.ndarray:
    """``a`` as a C-contiguous, writeable float64 or int64 array of its own (a copy where it is
    not one already: the machine code keeps its address)."""
    a = np.asarray(a)
    if a.dtype not in (np.float64, np.int64):
        raise TypeError(f"a C function binds float64 and int64 arrays only, got {a.dtype}")
    return np.require(a, requirements=("C", "W", "O"))


def _compile(source: str, name: str, signature, glb: dict, prototype: str, keep: tuple, meta: dict) -> CFunction:
    ns = dict(glb, carray=carray, _f64_at=_f64_at, _i64_at=_i64_at)
    exec(compile(source, f"<dualadapt c_abi:{name}>", "exec"), ns)
    fn = cfunc(signature, nopython=True, boundscheck=False)(ns[name])  # (carray views own no memory)
    return CFunction(fn.address, prototype, fn.ctypes, keep, fn, meta)


_CONTROLLER_SIGNATURE = types.int32(types.float64, *([types.CPointer(types.float64)] * 5))
CONTROLLER_PROTOTYPE = ("int32_t step(double t, const double *q, const double *dq, const double *z, "
                        "double *z_next, double *tau)")
_PLANT_SIGNATURE = types.int32(types.float64, types.CPointer(types.float64), types.CPointer(types.float64))
PLANT_PROTOTYPE = "int32_t plant(double t, double *x, const double *tau)"


def _refuse_python(model, what: str) -> None:
    if not (model.compiled and jit_enabled()):
        raise ValueError(f"{what}: a C function needs compiled kernels (numba is disabled, or the model is Python)")
    if calls_python(model.kernels):
        note = getattr(model, "dynamics_note", None)
        raise ValueError(f"{what}: its model's dynamics call Python (Pinocchio's callbacks"
                         + (f": {note.split(': ', 2)[-1]}" if note else ", dynamics = \"pinocchio\"")
                         + "), which a C function cannot run without the GIL; use the compiled dynamics")


def controller_function(rt) -> CFunction:
    """The C step of a :class:`~dualadapt.RealTimeController` (module docstring): its own
    reference is bound, so it must have one."""
    if rt.reference is None:
        raise ValueError("a compiled step binds its reference: give the RealTimeController a reference")
    _refuse_python(rt.controller.model, "RealTimeController.compiled()")
    n, nz = rt._n, rt._nz
    arrays = {"F": rt._law_f, "I": rt._law_i, "r": rt.reference.data, "S": np.zeros_like(rt._scratch),
              "buf": np.zeros(3 * n + nz), "refs": np.zeros(3 * n)}
    lines, keep = _bound(arrays)
    source = "\n".join([
        "def controller_c_step(t, q_p, dq_p, z_p, z_next_p, tau_p):",
        f"    q = carray(q_p, ({n},))",
        f"    dq = carray(dq_p, ({n},))",
        f"    z = carray(z_p, ({nz},))",
        f"    z_next = carray(z_next_p, ({nz},))",
        f"    tau = carray(tau_p, ({n},))",
        *lines,
        f"    for i in range({n}):",
        "        buf[i] = tau[i]",
        "    code = STEP(t, q, dq, z, r, refs, F, I, S, buf)",
        "    if code < 0:",
        "        return code",
        f"    for i in range({n}):",
        "        tau[i] = buf[i]",
        f"    for j in range({nz}):",
        f"        z_next[j] = buf[{3 * n} + j]",
        "    return code",
    ]) + "\n"
    return _compile(source, "controller_c_step", _CONTROLLER_SIGNATURE, {"STEP": rt._step},
                    CONTROLLER_PROTOTYPE, tuple(keep),
                    {"kind": "controller", "n": n, "nz": nz, "period": float(rt.control_period)})


def plant_function(plant, control_period: float, dt: float) -> CFunction:
    """The C plant step of ``plant`` (module docstring): one ``control_period`` in RK4 steps of
    ``dt`` (a whole number of them), the torque held, the plant's events and friction included."""
    from .layout import closed_loop_layout
    from .plant import PlantData

    if plant.engine is not None:
        raise ValueError("a C plant step runs the package's own dynamics, not MuJoCo's (plant.engine)")
    _refuse_python(plant.model, "the plant")
    nsub = int(round(control_period / dt))
    if nsub < 1 or abs(nsub * dt - control_period) > 1e-9 * control_period:
        raise ValueError(f"control_period must be a whole number of dt steps, got {control_period} with dt={dt}")
    n = plant.n_joints
    pe = closed_loop_layout(n, plant.state_specs, ()).plant.size + 2 * n
    step = instantiate(plant_period, plant_bindings(plant) + (("N_JOINTS", n),), True)
    arrays = {"PD": plant.data(), "P": PlantWork.allocate(n, pe - 2 * n), "K": np.zeros((6, pe))}
    lines, keep = _bound(arrays)
    source = "\n".join([
        "def plant_c_step(t, x_p, tau_p):",
        f"    x = carray(x_p, ({pe},))",
        f"    tau = carray(tau_p, ({n},))",
        *lines,
        f"    return STEP(x, {pe}, t, {float(dt)!r}, {nsub}, tau, PD, P, K)",
    ]) + "\n"
    return _compile(source, "plant_c_step", _PLANT_SIGNATURE,
                    {"STEP": step, "PlantData": PlantData, "PlantWork": PlantWork}, PLANT_PROTOTYPE, tuple(keep),
                    {"kind": "plant", "n": n, "nx": pe, "period": float(control_period)})
