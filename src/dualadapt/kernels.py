"""What the kernel of a new term or friction model is written with.

A term's kernel (:mod:`dualadapt.controllers.term`) is a :func:`template`: a plain function the
law binds and inlines at compile time, which may call the controller model's ``REGRESSOR`` and
read the compile-time constants ``N_JOINTS`` and ``N_PARAMS`` by global name (declare them with
:func:`unbound`).  A friction model's kernel (:mod:`dualadapt.friction.model`) is a compiled
:func:`kernel`.  Both are the very same source run by Python under ``NUMBA_DISABLE_JIT=1``.

``as_matrix(d, rows, cols)`` reads a slice of a term's data as a C-ordered matrix (no copy) and
``matvec_add(A, x, alpha, y, rows, cols)`` adds ``alpha A x`` into ``y``: the two helpers the
built-in terms use for their gains.  ``docs/architecture.md`` writes a term and a friction model
from scratch.
"""

from ._jit import higher_order as template
from ._jit import kernel, unbound
from ._linalg import as_matrix, matvec_add

__all__ = ["template", "kernel", "unbound", "as_matrix", "matvec_add"]
