"""Small dense linear algebra for the compiled hot path.

At two to seven joints the call overhead of LAPACK (through ``np.linalg``) is larger than the
arithmetic, so the closed loop solves ``D(q) ddq = rhs`` with this in-place Cholesky
factorisation.  Outside the hot path, use SciPy.
"""

from __future__ import annotations

import math

import numpy as np
from numba.core import cgutils, types
from numba.core.imputils import impl_ret_borrowed
from numba.extending import intrinsic, overload
from numba.np.arrayobj import make_array, populate_array

from ._jit import helper

__all__ = ["cholesky_solve", "matvec_add", "all_finite", "all_finite_rows", "tanh", "as_matrix", "stack_array"]


def as_matrix(a, rows, cols):
    """The first ``rows * cols`` entries of the contiguous 1-D array ``a`` as a C-ordered
    ``(rows, cols)`` view.

    In compiled code this builds the view's header directly (numba's ``reshape`` calls a C helper
    on every use, about 60 ns here: more than a small gain matrix's arithmetic).  Like numba's
    indexing, the compiled view is not bounds-checked: ``a`` must hold at least ``rows * cols``
    entries (a term's kernel reads the data its own ``lower`` laid out)."""
    return a[:rows * cols].reshape((rows, cols))


@intrinsic
def _matrix_view(typingctx, a, rows, cols):
    if not (isinstance(a, types.Array) and a.ndim == 1 and a.layout == "C"):
        return None
    ret = types.Array(a.dtype, 2, "C", readonly=not a.mutable)

    def codegen(context, builder, sig, args):
        arr, r, c = args
        src = make_array(sig.args[0])(context, builder, arr)
        out = make_array(sig.return_type)(context, builder)
        r = context.cast(builder, r, sig.args[1], types.intp)
        c = context.cast(builder, c, sig.args[2], types.intp)
        item = context.get_constant(types.intp, context.get_abi_sizeof(context.get_data_type(sig.args[0].dtype)))
        populate_array(out, data=src.data, shape=cgutils.pack_array(builder, [r, c]),
                       strides=cgutils.pack_array(builder, [builder.mul(c, item), item]), itemsize=src.itemsize,
                       meminfo=src.meminfo, parent=src.parent)
        # a view: it borrows the array's memory (a reference taken where reference counting is on)
        return impl_ret_borrowed(context, builder, sig.return_type, out._getvalue())

    return ret(a, rows, cols), codegen


@overload(as_matrix, inline="always", jit_options={"_nrt": True})
def _as_matrix_compiled(a, rows, cols):
    def impl(a, rows, cols):
        return _matrix_view(a, rows, cols)

    return impl


def stack_array(size, times=1):
    """A float64 work array of ``size * times`` entries (both compile-time constants) on the
    stack of the compiled function that calls it: no allocation, no reference counting, freed on
    return.  Its entries are undefined until written.  In Python (``NUMBA_DISABLE_JIT=1``) a NumPy
    array.

    For kernels whose signature has no work array (a model's dynamics), whose every caller,
    the real-time step among them, must not allocate."""
    return np.empty(size * times)


@intrinsic(prefer_literal=True)
def _stack_doubles(typingctx, size):
    if not isinstance(size, types.IntegerLiteral):
        return None
    count = int(size.literal_value)
    ret = types.Array(types.float64, 1, "C")

    def codegen(context, builder, sig, args):
        # in the function's entry block: one frame slot, however often the call is reached
        data = cgutils.alloca_once(builder, context.get_value_type(types.float64), size=count)
        out = make_array(ret)(context, builder)
        item = context.get_constant(types.intp, 8)
        populate_array(out, data=data, shape=cgutils.pack_array(builder, [context.get_constant(types.intp, count)]),
                       strides=cgutils.pack_array(builder, [item]), itemsize=item, meminfo=None)
        return out._getvalue()

    return ret(size), codegen


@overload(stack_array, prefer_literal=True, inline="always", jit_options={"_nrt": True})
def _stack_array_compiled(size, times=1):
    if not isinstance(size, types.IntegerLiteral):  # (numba then tries the literal)
        return None
    if isinstance(times, types.IntegerLiteral):
        factor = int(times.literal_value)
    elif isinstance(times, (types.Omitted, int)):
        factor = 1
    else:
        return None
    count = int(size.literal_value) * factor

    def impl(size, times=1):
        return _stack_doubles(count)

    return impl


@helper
def cholesky_solve(D, b, L, out):
    """Solve ``D out = b`` for symmetric positive definite ``D``.

    ``L`` is an ``(n, n)`` work array.  Returns ``False`` (and leaves ``out`` undefined) if ``D``
    is not numerically positive definite, so the caller can report a diverged run.
    """
    n = b.shape[0]
    for j in range(n):
        acc = D[j, j]
        for k in range(j):
            acc -= L[j, k] * L[j, k]
        if not acc > 0.0:  # also catches NaN
            return False
        ljj = math.sqrt(acc)
        L[j, j] = ljj
        for i in range(j + 1, n):
            acc = D[i, j]
            for k in range(j):
                acc -= L[i, k] * L[j, k]
            L[i, j] = acc / ljj
    # forward substitution L y = b
    for i in range(n):
        acc = b[i]
        for k in range(i):
            acc -= L[i, k] * out[k]
        out[i] = acc / L[i, i]
    # back substitution L^T x = y
    for i in range(n - 1, -1, -1):
        acc = out[i]
        for k in range(i + 1, n):
            acc -= L[k, i] * out[k]
        out[i] = acc / L[i, i]
    return True


@helper
def matvec_add(M, x, alpha, out, rows=-1, cols=-1):
    """``out += alpha * M @ x`` without allocating.  ``rows, cols``: M's shape, given as
    compile-time constants by the closed loop so that the compiler unrolls the loops."""
    n, m = (M.shape[0], M.shape[1]) if rows < 0 else (rows, cols)
    for i in range(n):
        acc = 0.0
        for j in range(m):
            acc += M[i, j] * x[j]
        out[i] += alpha * acc


@helper(inline=True)
def max_abs(v, n):
    """:math:`\\max_{i < n} |v_i|` (0 for ``n = 0``): a dead zone's test of ``s``."""
    out = 0.0
    for i in range(n):
        if abs(v[i]) > out:
            out = abs(v[i])
    return out


@helper
def all_finite(a):
    """True if every entry of the 1-D array ``a`` is finite."""
    for i in range(a.shape[0]):
        if not math.isfinite(a[i]):
            return False
    return True


@helper
def all_finite_rows(a):
    """True if every entry of the 2-D array ``a`` (any strides: a block of a record's columns)
    is finite; no temporary."""
    for i in range(a.shape[0]):
        for j in range(a.shape[1]):
            if not math.isfinite(a[i, j]):
                return False
    return True


@helper
def tanh(x):
    """``tanh x`` from one exponential: relative error below ``5e-16`` for every ``x``.

    ``(1 - t)/(1 + t)`` with ``t = exp(-2|x|)`` (no overflow anywhere) for ``|x| >= 0.1``, the
    odd Taylor series to ``x^15`` below, where the quotient would cancel.  The C library's
    ``tanh`` goes through ``expm1`` and costs twice as much; the robust term of the law calls it
    for every joint at every evaluation.  NaN gives NaN.
    """
    a = abs(x)
    if a < 0.1:
        z = x * x
        return x * (1.0 + z * (-1.0 / 3.0 + z * (2.0 / 15.0 + z * (-17.0 / 315.0 + z * (
            62.0 / 2835.0 + z * (-1382.0 / 155925.0 + z * (21844.0 / 6081075.0 + z * (
                -929569.0 / 638512875.0))))))))
    t = math.exp(-2.0 * a)
    y = (1.0 - t) / (1.0 + t)
    return -y if x < 0.0 else y
