"""Small dense linear algebra for the compiled hot path.

At two to seven joints the call overhead of LAPACK (through ``np.linalg``) is larger than the
arithmetic, so the closed loop solves ``D(q) ddq = rhs`` with this in-place Cholesky
factorisation.  Outside the hot path, use SciPy.
"""

from __future__ import annotations

import math

from ._jit import helper

__all__ = ["cholesky_solve", "matvec_add", "all_finite", "tanh"]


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


@helper
def all_finite(a):
    """True if every entry of the 1-D array ``a`` is finite."""
    for i in range(a.shape[0]):
        if not math.isfinite(a[i]):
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
