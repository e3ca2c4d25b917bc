"""The cost of physical consistency: one :meth:`RealTimeController.step` on the Panda for each
adaptive law (the gradient law Euclidean, natural and log-Cholesky; composite least squares
Euclidean and log-Cholesky), alternated round by round in one process, best of the rounds."""

from __future__ import annotations

import time

import numpy as np

__all__ = ["geometry_step_costs", "GEOMETRY_TARGET_US"]

#: the natural law's step may cost at most this much over the Euclidean gradient law's (us)
GEOMETRY_TARGET_US = 10.0


def _controllers(panda):
    from ..controllers import CompositeAdaptation, Controller, ModelCompensation, SlidingFeedback

    start = panda.perturbed(0.2, 1)
    kd = SlidingFeedback(kd=[20.0, 43.7, 27.9, 20.7, 0.846, 1.21, 0.14])
    laws = {
        "slotine_li_euclidean": ModelCompensation(gamma=0.1),
        "slotine_li_natural": ModelCompensation(gamma=2.0, geometry="natural"),
        "slotine_li_log_cholesky": ModelCompensation(gamma=0.1, geometry="log_cholesky"),
        "composite_ls_euclidean": CompositeAdaptation(gamma=0.1),
        "composite_ls_log_cholesky": CompositeAdaptation(gamma=0.1, geometry="log_cholesky"),
    }
    return {name: Controller(start, (term, kd), lam=10.0, name=name) for name, term in laws.items()}


def geometry_step_costs(rounds: int = 5, steps: int = 2000) -> dict | None:
    """``{law: us per step}`` on the Panda (compiled dynamics), and ``natural_over_euclidean_us``;
    None without the robots extra."""
    try:
        from ..models.pinocchio_model import PinocchioModel
    except ImportError:
        return None
    from ..realtime import RealTimeController
    from ..trajectories import Sinusoid

    panda = PinocchioModel.from_example_robot("panda", locked_joints=("panda_finger_joint1", "panda_finger_joint2"))
    q0 = np.array([0.0, -0.3, 0.0, -2.0, 0.0, 1.8, 0.8])
    loops = {}
    for name, c in _controllers(panda).items():
        rt = RealTimeController(c, 1e-3, reference=Sinusoid(7, amplitude=0.1, offset=q0))
        state = rt.initial_state()
        rt.step(0.0, q0, np.zeros(7), state)  # (compiled or loaded here, not in the timing)
        loops[name] = (rt, state)
    best = {name: float("inf") for name in loops}
    for r in range(rounds):
        for name, (rt, state) in loops.items():
            t0 = time.perf_counter()
            for k in range(1 + steps * r, 1 + steps * (r + 1)):  # (time only goes forward)
                out = rt.step(k * 1e-3, q0, np.zeros(7), state)
            best[name] = min(best[name], (time.perf_counter() - t0) / steps * 1e6)
            assert np.all(np.isfinite(out.tau))
    return {"us": best, "natural_over_euclidean_us": best["slotine_li_natural"] - best["slotine_li_euclidean"],
            "target_us": GEOMETRY_TARGET_US, "rounds": rounds, "steps": steps}
