"""Compilation helpers shared by every kernel of the package.

Every piece of math in dualadapt (model dynamics, regressors, friction, the fuzzy basis,
reference trajectories, the control law, the integrator) is written **once**, as a plain
NumPy-style function compiled with numba.  The compiled closed loop receives the model,
friction and reference kernels as *first-class function* arguments of fixed signatures
(below), so one compiled loop serves every combination and is cached on disk across
processes.  Setting ``NUMBA_DISABLE_JIT=1`` runs the very same source as pure Python.

Kernel signatures (all arrays C-contiguous float64; outputs are written in place):

=============  ==========================================================================
mass           ``mass(q, a, c, D)``: ``D <- D(q)``, shape ``(n, n)``
coriolis       ``coriolis(q, dq, a, c, C)``: ``C <- C(q, dq)``, shape ``(n, n)``
gravity        ``gravity(q, a, c, G)``: ``G <- G(q)``, shape ``(n,)``
regressor      ``regressor(q, dq, dq_r, ddq_r, c, Y, y0)``: ``Y (n, p)`` and ``y0 (n,)`` with
               ``D ddq_r + C(q, dq) dq_r + G = Y a + y0``
friction       ``friction(dq, f, F)``: ``F <- F(dq)`` from the per-joint parameter rows ``f``
reference      ``reference(t, r, q_d, dq_d, ddq_d)``: desired motion at time ``t``
=============  ==========================================================================

``a`` is a model's parameter vector (the unknowns an adaptive law learns) and ``c`` its known
constants (gravity, structural options).
"""

from __future__ import annotations

import types as _pytypes
from functools import lru_cache

import numba as nb
from numba import types

__all__ = [
    "A1",
    "A2",
    "MASS_SIG",
    "CORIOLIS_SIG",
    "GRAVITY_SIG",
    "REGRESSOR_SIG",
    "FRICTION_SIG",
    "REFERENCE_SIG",
    "kernel",
    "helper",
    "higher_order",
    "python_twin",
]

A1 = types.float64[::1]
A2 = types.float64[:, ::1]

MASS_SIG = types.void(A1, A1, A1, A2)
CORIOLIS_SIG = types.void(A1, A1, A1, A1, A2)
GRAVITY_SIG = types.void(A1, A1, A1, A1)
REGRESSOR_SIG = types.void(A1, A1, A1, A1, A1, A2, A1)
FRICTION_SIG = types.void(A1, A2, A1)
REFERENCE_SIG = types.void(types.float64, A1, A1, A1, A1)

MASS_FN = types.FunctionType(MASS_SIG)
CORIOLIS_FN = types.FunctionType(CORIOLIS_SIG)
GRAVITY_FN = types.FunctionType(GRAVITY_SIG)
REGRESSOR_FN = types.FunctionType(REGRESSOR_SIG)
FRICTION_FN = types.FunctionType(FRICTION_SIG)
REFERENCE_FN = types.FunctionType(REFERENCE_SIG)


def kernel(signature):
    """Compile a pluggable kernel with a fixed signature (eagerly, cached on disk)."""
    return nb.njit(signature, cache=True, nogil=True)


def helper(fn):
    """Compile an internal helper lazily (specialised on first use, cached on disk)."""
    return nb.njit(cache=True, nogil=True)(fn)


_HIGHER_ORDER: set[int] = set()


def higher_order(fn):
    """Compile a helper that receives kernels as arguments (the law, the closed loop).

    Such a helper also has a :func:`python_twin`, used when a model's kernels are Python
    callables (a Pinocchio model, for instance) that compiled code cannot call.
    """
    compiled = helper(fn)
    _HIGHER_ORDER.add(id(compiled))
    return compiled


@lru_cache(maxsize=None)
def python_twin(fn):
    """The same source as ``fn``, run by Python, calling the Python twins of the higher-order
    helpers it uses (leaf helpers stay compiled)."""
    src = getattr(fn, "py_func", fn)
    glb = dict(src.__globals__)
    for name in src.__code__.co_names:
        obj = glb.get(name)
        if obj is not None and id(obj) in _HIGHER_ORDER:
            glb[name] = python_twin(obj)
    return _pytypes.FunctionType(src.__code__, glb, src.__name__, src.__defaults__, src.__closure__)


def jit_enabled() -> bool:
    """False when numba runs everything as Python (``NUMBA_DISABLE_JIT=1``)."""
    return not nb.config.DISABLE_JIT
