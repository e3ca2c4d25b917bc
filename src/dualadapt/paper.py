"""The paper's simulation study (section VI) as a :class:`~dualadapt.Scenario`:
:func:`paper_scenario`, the built-in ``paper`` scenario (defined once, in
:mod:`dualadapt.config.builtin`) with the project's defaults for everything the paper leaves out,
printed with every result (:meth:`Scenario.describe`):

* plant: :meth:`TwoLinkArm.paper` (``a = [6.7333, 3.4, 3, 0]``, ``e1 = -7/12``, ``e2 = 9.81``)
  with friction ``0.5 dq + 0.2 sign(dq)`` on each joint;
* reference ``q_d = sin t`` on both joints; ``q(0) = [0.5, 0.5]``, ``dq(0) = 0``; ``T = 20`` s,
  RK4 with ``dt = 1`` ms;
* every controller's model: the same arm with ``a_hat(0) = 0.7 a``;
* gains :data:`dualadapt.controllers.DEFAULT_GAINS`: Lambda = 5 I, K_D = 50 I, Gamma = 2 I,
  1/lambda_i = 20, W = 0.5 I, phi = 0.05; computed torque Kp = 25 I, Kv = 10 I;
  fuzzy sets: the paper's five, Theta(0) = 0.
"""

from __future__ import annotations

import numpy as np

from .controllers import DEFAULT_GAINS, Gains
from .fuzzy import FuzzyBasis
from .scenario import Scenario

__all__ = ["paper_scenario", "PAPER_ESTIMATE_SCALE"]

#: a_hat(0) = PAPER_ESTIMATE_SCALE * a_true in the paper scenario.
PAPER_ESTIMATE_SCALE = 0.7


def paper_scenario(
    *,
    gains: Gains = DEFAULT_GAINS,
    coriolis_form: str = "christoffel",
    estimate_scale: float = PAPER_ESTIMATE_SCALE,
    basis: FuzzyBasis | None = None,
    t_final: float = 20.0,
    dt: float = 1e-3,
    controllers=("dual", "slotine_li", "fuzzy", "ctc"),
) -> Scenario:
    """The paper's simulation study (section VI): the built-in ``paper`` scenario
    (:data:`dualadapt.config.PAPER_DOCUMENT`, defaults in the module docstring), with these
    values changed.

    ``coriolis_form="printed"`` reproduces the paper's (non-skew) Coriolis matrix in every model;
    ``basis`` must hold the same sets on every joint (a scenario document states them once).
    """
    import copy

    # (imported here: importing the package does not load the scenario-file schema)
    from .config import GAINS_USED, PAPER_DOCUMENT, ScenarioError, build, validate

    doc = copy.deepcopy(PAPER_DOCUMENT)
    doc.update(t_final=float(t_final), dt=float(dt))
    doc["robot"]["coriolis_form"] = coriolis_form
    unknown = [c for c in controllers if c not in GAINS_USED]
    if unknown:
        raise ValueError(f"unknown controller {unknown[0]!r}; built-in: {sorted(GAINS_USED)}")
    fuzzy = None
    if basis is not None:
        c = np.asarray(basis.centres)
        w = np.asarray(basis.widths)
        if not (np.all(c == c[0]) and np.all(w == w[0])):
            raise ValueError("paper_scenario: basis must hold the same sets on every joint")
        fuzzy = {"centres": c[0].tolist(), "width": w[0].tolist()}
    doc["controllers"] = []
    for name in controllers:
        entry = {"name": name, "kind": name, "model_scale": float(estimate_scale),
                 "gains": {k: np.asarray(getattr(gains, k), dtype=float).tolist() for k in GAINS_USED[name]}}
        if fuzzy is not None and name in ("dual", "fuzzy"):
            entry["fuzzy"] = fuzzy
        doc["controllers"].append(entry)
    try:
        return build(validate(doc, "paper_scenario"))
    except ScenarioError as exc:
        raise ValueError(str(exc)) from None
