"""Convert the Panda log of Gaz et al. (RA-L 2019) into a log ``dualadapt identify`` reads.

The log is not shipped with dualadapt (its repository is GPL-3.0); fetch it and convert it:

    git clone --depth 1 https://github.com/marcocognetti/FrankaEmikaPandaDynModel
    python docs/scripts/gaz_log.py FrankaEmikaPandaDynModel gaz_panda.npz
    dualadapt identify panda-gaz --log gaz_panda.npz --held-out 0.333

Its ``rbt_log`` folder holds plain text, one value a line: the stamps (s) and, for positions,
velocities and torques, 7 values a sample, sample after sample.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

FOLDER = Path("matlab/data/Exciting_Traj/Trajectory_1/rbt_log")
JOINTS = [f"panda_joint{i}" for i in range(1, 8)]


def convert(clone: Path, out: Path) -> Path:
    folder = clone / FOLDER
    if not folder.is_dir():
        raise SystemExit(f"{folder} not found: give the folder of a clone of marcocognetti/FrankaEmikaPandaDynModel")
    t = np.loadtxt(folder / "exciting_traj_time.txt")
    arrays = {k: np.loadtxt(folder / f"exciting_traj_{name}.txt").reshape(-1, 7)
              for k, name in (("q", "positions"), ("dq", "velocity"), ("tau", "torques"))}
    np.savez(out, t=t, joint_names=np.array(JOINTS), **arrays)
    print(f"wrote {out}: {t.size} samples over {t[-1] - t[0]:.3g} s")
    return out


if __name__ == "__main__":
    if len(sys.argv) != 3:
        raise SystemExit("usage: python docs/scripts/gaz_log.py CLONE_FOLDER OUT.npz")
    convert(Path(sys.argv[1]), Path(sys.argv[2]))
