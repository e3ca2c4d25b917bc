"""The scripts in examples/: each runs as a user would run it (``python examples/NAME.py``, in a
fresh working directory) and prints the numbers it promises, checked here."""

from __future__ import annotations

import ast
import importlib.util
import math
import re
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
TESTED = {"own_arm.py", "urdf_robot.py", "realtime_loop.py", "montecarlo_pandas.py", "franka_torque_loop.py"}
FLOAT = r"[-+]?\d+(?:\.\d*)?(?:e[-+]?\d+)?"


def run_example(name: str, cwd: Path, timeout: float = 180.0) -> str:
    """Run one script with this interpreter in ``cwd``; return its stdout (stderr shown on failure)."""
    proc = subprocess.run([sys.executable, str(EXAMPLES / name)], cwd=cwd, capture_output=True, text=True,
                          timeout=timeout)
    assert proc.returncode == 0, f"{name} exited {proc.returncode}:\n{proc.stdout}\n{proc.stderr}"
    return proc.stdout


def numbers(pattern: str, text: str) -> list[float]:
    """The floats after ``pattern`` on the first line that has it."""
    m = re.search(pattern + r"(.*)", text)
    assert m, f"no line with {pattern!r} in:\n{text}"
    return [float(v) for v in re.findall(FLOAT, m.group(1))]


def test_every_example_is_tested_and_says_what_it_shows_and_how_to_run_it():
    scripts = {p.name for p in EXAMPLES.glob("*.py")}
    assert scripts == TESTED, "a new example needs its test here"
    for name in scripts:
        doc = ast.get_docstring(ast.parse((EXAMPLES / name).read_text()))
        assert doc and "Shows:" in doc and f"python examples/{name}" in doc, name


def test_own_arm(tmp_path):
    out = run_example("own_arm.py", tmp_path)
    # alpha = I1 + m1 lc1^2 + Ie + me lce^2 + me l1^2 from the script's physical values
    alpha = 2.0 * 0.6**2 / 12 + 2.0 * 0.3**2 + 0.02 + 1.2 * 0.35**2 + 1.2 * 0.6**2
    assert numbers("true parameters a:", out)[0] == pytest.approx(alpha, abs=1e-4)
    assert numbers("min eigenvalue of D", out)[0] > 0
    assert numbers("regressor identity", out)[-1] < 1e-10
    for j in (1, 2):
        rms, second_half, peak = numbers(rf"joint {j}: RMS error", out)
        assert 0 < second_half < 0.01 < rms < 0.1  # the error of the 0.5 rad start, then tracking
        assert 0 < peak < 1000
    assert len(numbers("final estimates", out)) == 4


@pytest.mark.skipif(importlib.util.find_spec("pinocchio") is None
                    or importlib.util.find_spec("example_robot_data") is None,
                    reason="the robots extra is not installed: pip install -e '.[robots]'")
def test_urdf_robot(tmp_path):
    out = run_example("urdf_robot.py", tmp_path)
    assert "7 joints, 70 inertial parameters" in out
    dual, ctc = numbers(r"dual: RMS error \[rad\] per joint:", out), numbers(r"ctc: RMS error \[rad\] per joint:", out)
    assert len(dual) == len(ctc) == 7
    assert all(0 < d < c for d, c in zip(dual, ctc))  # adaptation beats the same wrong model, every joint
    assert max(dual) < 0.1


def test_realtime_loop(tmp_path):
    out = run_example("realtime_loop.py", tmp_path)
    mean, std, worst, late, periods = numbers("control period: mean", out)[:5]
    assert periods == 999
    assert mean == pytest.approx(1000.0, rel=0.2)  # lenient: the machine running the tests is shared
    assert 0 <= std and 0 <= worst and 0 <= late <= periods
    cost = numbers("step call: mean", out)[0]
    assert 0 < cost < 1000  # the law fits in its period
    rms = numbers(r"RMS tracking error \[rad\]:", out)
    assert len(rms) == 2 and all(math.isfinite(v) and 0 < v < 0.05 for v in rms)
    # the hand-written loop is the simulator's sampled-data loop
    assert numbers(r"max \|q - q of simulate", out)[-1] < 1e-9


@pytest.mark.skipif(importlib.util.find_spec("pinocchio") is None
                    or importlib.util.find_spec("example_robot_data") is None,
                    reason="the robots extra is not installed: pip install -e '.[robots]'")
def test_franka_torque_loop(tmp_path):
    out = run_example("franka_torque_loop.py", tmp_path, timeout=400.0)
    cycles, rms = numbers("cycles:", out)[0], numbers(r"RMS tracking error over the last second \[rad\]:", out)[0]
    assert cycles == 2000 and 0 < rms < 0.05
    command, rate = numbers(r"largest command \[N m\] \(gravity excluded\):", out)[0], \
        numbers(r"largest rate \[N m/s\]:", out)[0]
    assert 0 < command < 12  # the Panda's gravity (tens of N m) is the robot's, not in the command
    assert rate == pytest.approx(1000.0, rel=1e-6)  # the rate limit holds, and binds
    # the loop of readOnce / step / writeOnce is the sampled-data simulation, to the bit
    assert numbers(r"max \|q - q_sim\| =", out)[0] == 0.0
    assert numbers(r"max \|tau - tau_sim\| =", out)[0] == 0.0


@pytest.mark.skipif(importlib.util.find_spec("pandas") is None,
                    reason="pandas is not installed: pip install -e '.[pandas]'")
def test_montecarlo_pandas(tmp_path):
    out = run_example("montecarlo_pandas.py", tmp_path)
    assert numbers(r"\n(?=\d+ runs returned)", out)[:2] == [16, 16]
    # the groupby: controller, runs, ok, then the medians and maxima of joints 1 and 2
    dual, ctc = numbers(r"\ndual ", out), numbers(r"\nctc ", out)
    assert dual[:2] == ctc[:2] == [8, 8]
    assert all(0 < d < c < 1 for d, c in zip(dual[2:], ctc[2:]))
    assert numbers("computed torque's median error on joint 1 is", out)[0] >= 5
    assert list(tmp_path.iterdir()) == []  # the study went to a temporary folder, now gone
