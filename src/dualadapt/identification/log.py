r"""A robot's measured log: time stamps, joint positions, optional velocities, joint torques.

:func:`load_log` reads

- **CSV** with a header: ``t, q_1..q_n, dq_1..dq_n, tau_1..tau_n`` (the ``dq`` columns optional),
  or the robot's joint names as ``q_<name>``, ``dq_<name>``, ``tau_<name>``; other columns are
  ignored, so the time series ``dualadapt run`` writes (``series.csv``, ``series.parquet``) is a
  log: a simulated run can be identified like a robot's;
- **Parquet** with the same columns (needs the ``parquet`` extra);
- **NumPy** ``.npz`` with arrays ``t`` (N,), ``q`` (N, n), ``tau`` (N, n), optionally ``dq`` (N, n)
  and ``joint_names``;
- **ROS bags**: a ROS 1 ``.bag`` file or a ROS 2 bag folder (SQLite or MCAP storage) with
  ``sensor_msgs/JointState`` messages, read by ``rosbags`` (pure Python, the ``logs`` extra): the
  topic ``/joint_states`` or the only JointState topic, the robot's joints picked by name from
  each message (``position``, ``velocity`` where every message has it, ``effort``), stamped by
  the header (by the recording time where the header's stamp is zero).

The loader checks what identification relies on and refuses, naming the fault (:class:`LogError`):
missing columns or joints, a joint count other than the robot's, values that are not finite, time
that goes backwards or repeats, and positions that look like degrees (a revolute joint that
sweeps more than a turn).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["RobotLog", "LogError", "load_log", "FORMATS"]

#: the file endings :func:`load_log` reads (and a ROS 2 bag's folder)
FORMATS = (".csv", ".parquet", ".npz", ".bag")


class LogError(ValueError):
    """A log identification cannot use; the message says what is wrong and what is expected."""


@dataclass(frozen=True, eq=False)
class RobotLog:
    """A measured (or simulated) log.

    Attributes
    ----------
    t : ndarray, shape (N,)
        Time stamps (s), strictly increasing.
    q, tau : ndarray, shape (N, n)
        Joint positions (rad) and joint torques (N m).
    dq : ndarray, shape (N, n) or None
        Joint velocities (rad/s) where the log has them.
    joints : tuple of str
        The joints, in the robot's order.
    source : str
        Where it came from (a path).
    """

    t: np.ndarray
    q: np.ndarray
    tau: np.ndarray
    dq: np.ndarray | None
    joints: tuple[str, ...]
    source: str = ""

    @property
    def n_samples(self) -> int:
        return int(self.t.shape[0])

    @property
    def n_joints(self) -> int:
        return int(self.q.shape[1])

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0])

    def describe(self) -> str:
        dt = np.diff(self.t)
        rate = 1.0 / float(np.median(dt))
        return (f"{self.n_samples} samples over {self.duration:.3g} s ({rate:.4g} Hz median, steps "
                f"{dt.min() * 1e3:.3g}-{dt.max() * 1e3:.3g} ms), {self.n_joints} joints, "
                + ("velocities measured" if self.dq is not None else "no velocities"))

    def save_npz(self, path) -> Path:
        """Write the log as ``.npz`` (what :func:`load_log` reads back)."""
        path = Path(path)
        arrays = dict(t=self.t, q=self.q, tau=self.tau, joint_names=np.array(self.joints))
        if self.dq is not None:
            arrays["dq"] = self.dq
        np.savez(path, **arrays)
        return path


def _columns_csv(path: Path) -> dict[str, np.ndarray]:
    import csv

    try:
        with open(path, newline="", encoding="utf-8-sig") as fh:  # (utf-8-sig: a spreadsheet's BOM)
            header = next(csv.reader(fh), None)
    except UnicodeDecodeError:
        raise LogError(f"{path}: not a text file; a CSV log is text with a header row") from None
    if not header:
        raise LogError(f"{path}: empty file, expected a CSV header 't, q_1..q_n, [dq_1..dq_n,] tau_1..tau_n'")
    header = [h.strip() for h in header]
    if header[0].startswith("#"):  # (numpy.savetxt's default comment)
        header[0] = header[0].lstrip("#").strip()
    wanted = [j for j, h in enumerate(header) if h == "t" or h.split("_", 1)[0] in ("q", "dq", "tau")]
    import warnings

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # (numpy warns of an empty file: said below)
            data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2, dtype=np.float64, usecols=wanted or None,
                              encoding="utf-8-sig")
    except ValueError as exc:
        raise LogError(f"{path}: a row is not numbers, or has fewer values than the header names ({exc})") from None
    if data.size == 0:
        raise LogError(f"{path}: the header has no rows under it: no samples")
    names = [header[j] for j in wanted] if wanted else header
    if data.shape[1] != len(names):
        raise LogError(f"{path}: the rows have {data.shape[1]} values, the header names {len(names)}")
    return {h: data[:, j] for j, h in enumerate(names)}


def _columns_parquet(path: Path) -> dict[str, np.ndarray]:
    try:
        import pyarrow.parquet as pq
    except ImportError:
        raise LogError(f"{path}: Parquet logs need pyarrow: pip install 'dualadapt[parquet]'") from None
    try:
        schema = pq.read_schema(path)
        names = [c for c in schema.names if c == "t" or c.split("_", 1)[0] in ("q", "dq", "tau")]
        table = pq.read_table(path, columns=names)
        return {name: np.asarray(table.column(name), dtype=np.float64) for name in names}
    except (OSError, ValueError, TypeError) as exc:  # (pyarrow's ArrowInvalid is a ValueError)
        raise LogError(f"{path}: not a Parquet log this command can read ({exc})") from None


def _from_bag(path: Path, joints: tuple[str, ...], topic: str = "/joint_states"):
    try:
        from rosbags.highlevel import AnyReader
    except ImportError:
        raise LogError(f"{path}: ROS bags are read by rosbags: pip install 'dualadapt[logs]'") from None
    try:
        reader = AnyReader([path])
        reader.open()
    except Exception as exc:  # (rosbags names what it could not read)
        raise LogError(f"{path}: not a readable ROS bag ({exc})") from None
    try:
        states = [c for c in reader.connections if c.msgtype == "sensor_msgs/msg/JointState"]
        if not states:
            topics = ", ".join(sorted({f"{c.topic} ({c.msgtype})" for c in reader.connections})) or "none"
            raise LogError(f"{path}: no sensor_msgs/JointState topic; its topics: {topics}")
        chosen = [c for c in states if c.topic == topic] or states
        if len({c.topic for c in chosen}) > 1:
            raise LogError(f"{path}: several JointState topics ({', '.join(sorted({c.topic for c in chosen}))}) and "
                           f"none is {topic}")
        t, q, dq, tau = [], [], [], []
        for conn, stamp, raw in reader.messages(connections=chosen):
            msg = reader.deserialize(raw, conn.msgtype)
            names = list(msg.name)
            missing = [j for j in joints if j not in names]
            if len(missing) == len(joints):
                continue  # (another device's states on the same topic, a gripper's say)
            if missing:
                raise LogError(f"{path}: a JointState message at {stamp * 1e-9:.6g} s has no joint "
                               f"{', '.join(missing)}; it names {', '.join(names)}")
            idx = [names.index(j) for j in joints]
            pos, vel, eff = (np.asarray(a, dtype=np.float64) for a in (msg.position, msg.velocity, msg.effort))
            if pos.size != len(names):
                raise LogError(f"{path}: a JointState message at {stamp * 1e-9:.6g} s has {pos.size} positions for "
                               f"{len(names)} joints")
            if eff.size != len(names):
                raise LogError(f"{path}: a JointState message at {stamp * 1e-9:.6g} s has {eff.size} efforts for "
                               f"{len(names)} joints: identification needs the torques")
            h = msg.header.stamp
            t.append(h.sec + 1e-9 * h.nanosec if (h.sec or h.nanosec) else 1e-9 * stamp)
            q.append(pos[idx])
            tau.append(eff[idx])
            dq.append(vel[idx] if vel.size == len(names) else None)
    finally:
        reader.close()
    if not t:
        raise LogError(f"{path}: the JointState topic has no message with the robot's joints ({', '.join(joints)})")
    has_dq = all(v is not None for v in dq)
    return np.asarray(t), np.asarray(q), (np.asarray(dq) if has_dq else None), np.asarray(tau)


def _from_columns(cols: dict[str, np.ndarray], joints: tuple[str, ...], path: Path):
    n = len(joints)
    if "t" not in cols:
        raise LogError(f"{path}: no column 't' (the time stamps, s); it has {', '.join(list(cols)[:8])}")

    def block(prefix, required):
        by_index = [f"{prefix}_{i + 1}" for i in range(n)]
        by_name = [f"{prefix}_{j}" for j in joints]
        for names in (by_index, by_name):
            if all(c in cols for c in names):
                return np.column_stack([cols[c] for c in names])
        present = sorted(c for c in cols if c.startswith(prefix + "_"))
        if not required and not present:
            return None
        missing = [c for c in by_index if c not in cols]
        raise LogError(f"{path}: the robot has {n} joints ({', '.join(joints)}), so the log needs columns "
                       f"{by_index[0]}..{by_index[-1]} or {by_name[0]}..{by_name[-1]}; "
                       + (f"it has {', '.join(present)}" if present else f"{missing[0]} is missing"))

    extra = [c for c in cols if c.startswith("q_") and c not in {f"q_{i + 1}" for i in range(n)}
             and c[2:] not in joints and not c[2:].isdigit()]
    complete = all(f"q_{i + 1}" in cols for i in range(n)) or all(f"q_{j}" in cols for j in joints)
    if extra and not complete:
        raise LogError(f"{path}: unknown joint names {', '.join(c[2:] for c in extra)}; the robot's joints are "
                       f"{', '.join(joints)}")
    more = [c for c in cols if c.startswith("q_") and c[2:].isdigit() and int(c[2:]) > n]
    if more and not all(f"q_{j}" in cols for j in joints):
        raise LogError(f"{path}: the log has joint columns up to {max(more, key=lambda c: int(c[2:]))}, "
                       f"the robot has {n} joints ({', '.join(joints)})")
    return cols["t"], block("q", True), block("dq", False), block("tau", True)


def load_log(path, joints, *, revolute=None) -> RobotLog:
    """Read and check a log (module docstring) for a robot with joints named ``joints``.

    ``revolute``: one flag per joint (default all), the joints whose positions are angles and so
    must not sweep more than a turn."""
    path = Path(path)
    joints = tuple(joints)
    n = len(joints)
    if path.is_dir() and (path / "metadata.yaml").is_file():
        ext = "rosbag2"
    elif not path.is_file():
        raise LogError(f"{path}: no such file" + (" (a folder is read as a ROS 2 bag: it needs its metadata.yaml)"
                                                  if path.is_dir() else ""))
    else:
        ext = path.suffix.lower()
    if ext in (".bag", "rosbag2"):
        t, q, dq, tau = _from_bag(path, joints)
    elif ext == ".npz":
        import zipfile

        try:
            z = np.load(path, allow_pickle=False)
            if not isinstance(z, np.lib.npyio.NpzFile):
                raise ValueError("a single array, not an archive of named arrays")
            with z:
                arrays = {k: z[k] for k in z.files}
        except (ValueError, OSError, zipfile.BadZipFile, EOFError) as exc:
            raise LogError(f"{path}: not a NumPy .npz archive of t, q, tau ({exc})") from None
        for k in ("t", "q", "tau"):
            if k not in arrays:
                raise LogError(f"{path}: no array '{k}'; an .npz log holds t (N,), q (N, n), tau (N, n) "
                               f"and optionally dq (N, n), joint_names (n,)")
        if "joint_names" in arrays:
            names = tuple(x.decode() if isinstance(x, bytes) else str(x) for x in arrays["joint_names"])
            if len(set(names)) != len(names):
                raise LogError(f"{path}: joint_names repeats a joint ({', '.join(names)})")
            unknown = [j for j in names if j not in joints]
            if unknown:
                raise LogError(f"{path}: unknown joint names {', '.join(unknown)}; the robot's joints are "
                               f"{', '.join(joints)}")
            if len(names) != n:
                raise LogError(f"{path}: the log has {len(names)} joints, the robot {n} ({', '.join(joints)})")
            order = [names.index(j) for j in joints]
        else:
            order = None
        try:
            t = np.asarray(arrays["t"], dtype=np.float64).reshape(-1)
            q, tau = (np.asarray(arrays[k], dtype=np.float64) for k in ("q", "tau"))
            dq = np.asarray(arrays["dq"], dtype=np.float64) if "dq" in arrays else None
        except (ValueError, TypeError) as exc:
            raise LogError(f"{path}: t, q, dq and tau must be numbers ({exc})") from None
        for name, a in (("q", q), ("tau", tau), ("dq", dq)):
            if a is not None and (a.ndim != 2 or a.shape[0] != t.shape[0]):
                raise LogError(f"{path}: '{name}' has shape {a.shape}, expected ({t.shape[0]}, {n}): one row a "
                               f"time stamp")
            if a is not None and a.shape[1] != n:
                raise LogError(f"{path}: the log has {a.shape[1]} joints in '{name}', the robot {n} "
                               f"({', '.join(joints)})")
        if order is not None:
            q, tau = q[:, order], tau[:, order]
            dq = dq[:, order] if dq is not None else None
    elif ext in (".csv", ".parquet"):
        cols = _columns_csv(path) if ext == ".csv" else _columns_parquet(path)
        t, q, dq, tau = _from_columns(cols, joints, path)
    else:
        raise LogError(f"{path}: unknown log format '{ext or path.name}'; allowed: {', '.join(FORMATS)}")
    return checked(RobotLog(np.ascontiguousarray(t), np.ascontiguousarray(q), np.ascontiguousarray(tau),
                            None if dq is None else np.ascontiguousarray(dq), joints, str(path)), revolute)


def checked(log: RobotLog, revolute=None) -> RobotLog:
    """``log`` if identification can use it; else :class:`LogError` naming the first fault."""
    where = log.source or "log"
    for name in ("t", "q", "dq", "tau"):
        a = getattr(log, name)
        if a is None:
            continue
        bad = ~np.isfinite(a)
        if bad.any():
            rows = np.flatnonzero(bad.reshape(a.shape[0], -1).any(axis=1))
            if name == "t":
                raise LogError(f"{where}: {rows.size} time stamps are not finite (NaN or inf), the first at sample "
                               f"{rows[0]}")
            raise LogError(f"{where}: '{name}' is not finite (NaN or inf) in {rows.size} rows, the first at sample "
                           f"{rows[0]} (t = {log.t[rows[0]]:g} s)")
    dt = np.diff(log.t)
    if dt.size and np.any(dt <= 0):
        k = int(np.flatnonzero(dt <= 0)[0])
        what = "repeats" if dt[k] == 0 else "goes backwards"
        raise LogError(f"{where}: time {what} at sample {k + 1} (t = {log.t[k]:.6g} s, then {log.t[k + 1]:.6g} s); "
                       f"the stamps must increase strictly")
    if log.n_samples < 2:
        raise LogError(f"{where}: {log.n_samples} sample(s); a log needs many (at least a few seconds at the "
                       f"control rate)")
    rev = np.ones(log.n_joints, bool) if revolute is None else np.asarray(revolute, bool)
    sweep = np.ptp(log.q, axis=0)
    deg = rev & (sweep > 2 * math.pi)
    if deg.any():
        j = int(np.flatnonzero(deg)[0])
        raise LogError(f"{where}: joint {log.joints[j]} sweeps {sweep[j]:.4g} rad, more than a turn: are its "
                       f"positions in degrees? The log's positions and velocities must be in rad and rad/s "
                       f"(multiply degrees by pi/180)")
    return log
