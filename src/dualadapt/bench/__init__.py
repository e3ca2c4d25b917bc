"""Benchmarks: the paper's closed loop against baselines measured in the same run.

``dualadapt bench`` (or ``python -m dualadapt.bench``) prints, for the paper's scenario (20 s at
dt = 1 ms, RK4, four closed-loop evaluations a step):

* ``compiled``: :func:`dualadapt.simulate` once warm (median and minimum of ``--repeat`` runs),
  for every built-in controller;
* ``numpy-loop``: the same RK4 written as a plain Python/NumPy loop over the public API
  (``Controller.output`` and ``RobotModel.forward_dynamics``), the way one would write it first;
* ``solve_ivp``: SciPy's adaptive RK45 (rtol 1e-8, atol 1e-10) on the same compiled closed-loop
  right-hand side, called from Python;
* ``sampled``: the dual controller as a 1 kHz digital controller (plant RK4 at 0.5 ms);
* ``step API``: the cost of one :meth:`RealTimeController.step` (validation included);
* ``montecarlo``: ``--montecarlo N`` samples of the paper's Monte-Carlo study (dual and computed
  torque) on one and on two worker processes, and the time that projects to 1000 samples;
* ``panda``: the built-in 7-joint Panda scenario, one 20 s run per controller (robots extra);
* ``mujoco``: ``paper-mujoco`` and ``panda-mujoco``, one 20 s run per controller beside MuJoCo
  stepping the same plant alone (:mod:`~dualadapt.bench.mujoco`; mujoco extra);
* ``cold``: a fresh process with an empty compilation cache (import plus compilation plus one
  run) and a second fresh process that finds the cache;
* ``reference``: the calibration loop (computed torque on the paper's arm written out by hand
  for numba, :mod:`~dualadapt.bench.reference`), warm and compiled in a fresh process: the
  targets were set on a machine where it ran in 3.4 ms and compiled in 2.8 s, so its time here
  scales those targets to this machine;
* ``fused dual``: the paper's dual law and its plant written out by hand as one numba loop doing
  the package loop's work (:func:`~dualadapt.bench.reference.reference_dual_loop`): what the
  package's generic loop costs over hand-written code, on the same answer;
* ``--baseline DIR``: the warm runs, the step API, the Panda run and the cold first
  ``dualadapt run paper`` of this checkout and of another one (a git worktree of an earlier
  commit), in fresh processes, alternated: the ratios say what a change cost or gained.

Every baseline's second-half RMS tracking error is printed next to its time, so the speed-up is
shown on the same answer.  Timings are of this machine at this moment: compare ratios, not
absolute figures, across machines.
"""

from .compare import check_checkout, compare_checkouts, format_comparison
from .report import check_json_path, format_report, write_json
from .run import run_benchmarks

__all__ = ["run_benchmarks", "format_report", "compare_checkouts", "format_comparison", "check_checkout",
           "check_json_path", "write_json"]
