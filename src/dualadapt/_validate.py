"""Input checks with messages that name the argument, what was given and what is allowed."""

from __future__ import annotations

import numpy as np

__all__ = [
    "as_vector",
    "unknown_name",
    "as_gain_matrix",
    "as_positive_vector",
    "as_positive",
]


def as_vector(name: str, value, n: int | None = None, *, finite: bool = True) -> np.ndarray:
    """Return ``value`` as a C-contiguous float64 vector of length ``n`` (any length if None)."""
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a vector of numbers, got {value!r}") from exc
    if arr.ndim == 0 and n is not None:
        arr = np.full(n, float(arr))
    if arr.ndim != 1 or (n is not None and arr.shape[0] != n):
        want = f"shape ({n},)" if n is not None else "a 1-D array"
        raise ValueError(f"{name} must have {want}, got shape {arr.shape}")
    if finite and not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr.tolist()}")
    return np.ascontiguousarray(arr)


def as_positive_vector(name: str, value, n: int) -> np.ndarray:
    """A length-``n`` vector of strictly positive, finite numbers (a scalar is broadcast)."""
    arr = as_vector(name, value, n)
    if not np.all(arr > 0):
        raise ValueError(f"{name} must be > 0 on every entry, got {arr.tolist()}")
    return arr


def as_positive(name: str, value) -> float:
    """A strictly positive, finite scalar."""
    try:
        x = float(value)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a number > 0, got {value!r}") from exc
    if not (np.isfinite(x) and x > 0):
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    return x


def as_whole(name: str, value) -> int:
    """A whole number >= 1 (an int, not a bool or a float)."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"{name} must be a whole number >= 1, got {value!r}")
    return int(value)


def as_nonnegative(name: str, value) -> float:
    """A finite scalar >= 0."""
    try:
        x = float(value)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a number >= 0, got {value!r}") from exc
    if not (np.isfinite(x) and x >= 0):
        raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
    return x


def is_diagonal(arr: np.ndarray) -> bool:
    """True if the square matrix ``arr`` has no nonzero entry off its diagonal."""
    return not np.any(arr - np.diag(np.diag(arr)))


def as_gain_matrix(name: str, value, n: int, *, allow_zero: bool = False) -> np.ndarray:
    """A symmetric positive definite ``(n, n)`` gain.

    A scalar ``k`` means ``k I``; a vector means ``diag(k)``; a matrix must be symmetric
    positive definite (positive semi-definite when ``allow_zero``).
    """
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a number, a vector or a matrix, got {value!r}") from exc
    if arr.ndim == 0:
        arr = float(arr) * np.eye(n)
    elif arr.ndim == 1:
        if arr.shape[0] != n:
            raise ValueError(f"{name} as a vector must have length {n}, got {arr.shape[0]}")
        arr = np.diag(arr)
    elif arr.shape != (n, n):
        raise ValueError(f"{name} must be a scalar, a length-{n} vector or ({n}, {n}), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr.tolist()}")
    if is_diagonal(arr):  # the usual case (scalar or vector given): no eigensolver
        eig = np.diag(arr)
    elif not np.allclose(arr, arr.T, rtol=1e-12, atol=1e-12):
        raise ValueError(f"{name} must be symmetric, got {arr.tolist()}")
    else:
        eig = np.linalg.eigvalsh(arr)
    ok = eig.min() >= 0 if allow_zero else eig.min() > 0
    if not ok:
        what = "positive semi-definite" if allow_zero else "positive definite (every gain > 0)"
        raise ValueError(f"{name} must be {what}; its smallest eigenvalue is {eig.min():.6g}")
    return np.ascontiguousarray(arr)


def unknown_name(what: str, name, known) -> str:
    """The message for an unknown ``name`` of ``what`` (a term kind, a friction model): the
    closest registered name, the registered ones, and how user code registers more."""
    import difflib

    known = list(known)
    close = difflib.get_close_matches(str(name), known, n=1, cutoff=0.6)
    hint = f"; did you mean {close[0]!r}? registered" if close else "; registered"
    return (f"unknown {what} {name!r}{hint}: {', '.join(known)} (one defined in your own module is registered "
            "once the module is imported: name it in the file's plugins, or pass --import MODULE)")
