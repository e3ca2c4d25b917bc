"""A Monte-Carlo study from Python, its table analysed with pandas.

Shows: the paper's scenario as a document (``load_scenario``), shortened to 4 s and two
controllers, a study over 8 perturbed arms (``montecarlo.make_spec`` with the scenario's own
perturbations: end-body mass and inertia, friction, start), ``run_study`` into a temporary
folder, its exported ``table.csv`` (one row per sample and controller) read by pandas, and a ``groupby``
per controller of the second-half RMS tracking error.  Needs pandas
(``pip install -e '.[pandas]'``).  Run it with ``python examples/montecarlo_pandas.py``.
"""

import tempfile
from pathlib import Path

import pandas as pd

from dualadapt.config import load_scenario
from dualadapt.studies import montecarlo as mc

# The built-in scenario with two `--set`s, as the command line would apply them.
_, doc = load_scenario("paper", ["t_final=4"])
doc["controllers"] = [c for c in doc["controllers"] if c["name"] in ("dual", "ctc")]
perturb = doc["montecarlo"]["perturb"]  # e.g. "robot.physical.me=normal:0.2:rel"
print("perturbations:", ", ".join(perturb))

# Sample i draws from default_rng([seed, i]): the same seed gives the same table.
spec = mc.make_spec(doc, seed=1, n=8, perturb=perturb)
with tempfile.TemporaryDirectory() as tmp:
    rows = mc.run_study(spec, Path(tmp) / "study", workers=2)  # the rows, as strings, sorted
    df = pd.read_csv(Path(tmp) / "study" / "table.csv")  # the same rows, typed by pandas

metrics = [f"rms_error_second_half_{j}" for j in (1, 2)]  # empty (NaN) where a run diverged
print(f"{len(rows)} runs returned, {len(df)} rows in table.csv; the first sample's arm and start:")
print(df.loc[df["sample"] == 0, ["controller", "robot.physical.me", "initial.q", *metrics]].to_string(index=False))

# One line per controller: how many runs, how many ended "ok", and the error's spread.
summary = df.groupby("controller", sort=False).agg(
    runs=("status", "size"), ok=("status", lambda s: int((s == "ok").sum())),
    **{f"median_{m[-1]}": (m, "median") for m in metrics}, **{f"max_{m[-1]}": (m, "max") for m in metrics})
print("second-half RMS error [rad], joints 1 and 2:")
print(summary.to_string(float_format=lambda v: f"{v:.3e}"))
ratio = summary.loc["ctc", "median_1"] / summary.loc["dual", "median_1"]
print(f"computed torque's median error on joint 1 is {ratio:.0f}x the dual law's")
