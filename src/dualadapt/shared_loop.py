r"""Several controllers of one scenario in one compiled closed loop.

A controller's loop is compiled with its own law: :func:`~dualadapt.controllers.law.control_law`
with only its terms bound and inlined.  Most of what is compiled, though, is what every loop
repeats: the integrator, the plant, the reference, the recorder; the laws themselves are the
smaller part (``docs/performance.md``, "One loop per worker", has the figures).

:func:`shared_law` writes the laws of several controllers into one function that evaluates the
one its law data names, ::

    def chosen_law(q, dq, z, ..., L, ...):
        k = L.which[0]
        if k == 0:
            return LAW_0(q, dq, z, ..., L, ...)
        if k == 1:
            return LAW_1(q, dq, z, ..., L, ...)
        ...

bound in the loop in the place of the law.  Each ``LAW_k`` is its controller's law as it is
compiled alone, its terms inlined and nothing chosen inside it; the choice is one branch per
evaluation, taken the same way for a whole run.  A run in a shared loop gives, to the bit, the
numbers of its controller's own loop (the same operations in the same order; tested).

:meth:`dualadapt.Scenario.run` compiles a scenario's controllers in one such loop per worker
process (:func:`loop_groups`), so that a first run compiles that many loops instead of one per
controller; ``simulate(..., loop_with=...)`` is how it asks for one.
"""

from __future__ import annotations

from functools import lru_cache
from typing import NamedTuple

import numpy as np

from ._jit import CALLS_PYTHON, bound_template, calls_python, generated_template
from .controllers import law as _law
from .controllers.law import LawData, control_law

__all__ = ["ChosenLaw", "chosen", "shared_law", "shared_bindings", "loop_groups"]

ChosenLaw = NamedTuple("ChosenLaw", [*LawData.__annotations__.items(), ("which", np.ndarray)])
ChosenLaw.__doc__ = ("A controller's :class:`~dualadapt.controllers.law.LawData` and ``which`` (int64, (1,)): its "
                     "index among the laws of a shared loop.")

_ARGS = "q, dq, z, q_d, dq_d, ddq_d, L, W, limit, tau, dz, s, fhat"


def chosen(law: LawData, which: int) -> ChosenLaw:
    """``law`` as the ``which``-th law of a shared loop."""
    return ChosenLaw(*law, np.array([which], dtype=np.int64))


@lru_cache(maxsize=None)
def _source(count: int) -> str:
    lines = [f"def chosen_law({_ARGS}):",
             f'    """The law of the controller ``L.which`` names, of {count}."""',
             "    k = L.which[0]"]
    for k in range(count - 1):
        lines += [f"    if k == {k}:", f"        return LAW_{k}({_ARGS})"]
    lines.append(f"    return LAW_{count - 1}({_ARGS})")
    return "\n".join(lines) + "\n"


@lru_cache(maxsize=None)
def shared_law(laws: tuple):
    """The template that evaluates one of several controllers' laws, chosen at run time by
    ``L.which`` (a :class:`ChosenLaw`); ``laws`` holds each controller's
    :meth:`~dualadapt.Controller.bindings`.  Each is bound into its own copy of
    :func:`~dualadapt.controllers.law.control_law`, with the same signature."""
    bound = {f"LAW_{k}": bound_template(control_law, **dict(b)) for k, b in enumerate(laws)}
    fn = generated_template(_source(len(laws)), "chosen_law", vars(_law), **bound)
    if calls_python(v for b in laws for _, v in b):
        setattr(fn, CALLS_PYTHON, True)  # (the loop keeps the GIL: see instantiate)
    return fn


def shared_bindings(controllers) -> tuple:
    """``instantiate`` bindings of the law part of a loop shared by ``controllers`` (each then runs
    with :func:`chosen` law data): the chosen law in the place of ``control_law``, and the joint
    count the loop's other templates read (every controller must have the plant's)."""
    counts = {c.n_joints for c in controllers}
    if len(counts) != 1:
        raise ValueError(f"controllers sharing a loop must have the same number of joints, got {sorted(counts)}")
    return (("control_law", shared_law(tuple(c.bindings() for c in controllers))), ("N_JOINTS", int(counts.pop())))


def loop_groups(controllers, count: int) -> list[tuple]:
    """``controllers`` split into at most ``count`` groups of about equal compilation (a
    controller weighs its number of terms, plus one), each group in the given order: the
    controllers that share one loop, one group per worker."""
    controllers = list(controllers)
    count = max(1, min(int(count), len(controllers)))
    weight = [1 + len(c.terms) for c in controllers]
    groups: list[list[int]] = [[] for _ in range(count)]
    loads = [0] * count
    for i in sorted(range(len(controllers)), key=lambda i: -weight[i]):  # the heaviest first
        g = min(range(count), key=lambda k: loads[k])
        groups[g].append(i)
        loads[g] += weight[i]
    return [tuple(controllers[i] for i in sorted(g)) for g in groups if g]
