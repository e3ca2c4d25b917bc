"""A study's rows kept by SQLite (``study.sqlite``): one row per sample and controller under a
unique key, written in transactions, so that a kill, a resume or two commands on one folder can
neither lose nor duplicate a row.

Tables (the file can be read with any SQLite client while a study runs):

* ``runs``: the study's columns (``sample``, ``controller``, the varied values as JSON text,
  ``status``, ``diverged_at`` and every metric per joint as REAL, NULL where it has none), primary
  key ``(sample, controller)``;
* ``claims``: the samples a running command has taken (``sample`` unique), with its owner;
* ``owners``: each running command (host and process start, pid, last time seen), so that the claims of a command
  that was killed are taken over by the next one.

A command claims a batch of samples no live command holds (one ``BEGIN IMMEDIATE`` transaction),
runs them, and writes each sample's rows in one transaction that also drops its claim.  The
database uses a write-ahead log with ``synchronous=NORMAL``: a killed process loses nothing
committed; a machine that loses power may lose the last commits, which are run again.
"""

from __future__ import annotations

import math
import os
import socket
import sqlite3
import time
import uuid
from contextlib import contextmanager
from pathlib import Path
from typing import Iterable

__all__ = ["StudyTable", "FILE_NAME", "count_rows"]

FILE_NAME = "study.sqlite"

#: a command on another host whose heartbeat is older than this is taken to be gone [s]
_REMOTE_STALE_S = 120.0


def _quote(name: str) -> str:
    return '"' + name.replace('"', '""') + '"'


#: how long a command waits for another's transaction on the table, seconds
_TIMEOUT_S = 60.0


def _write_ahead_log(db) -> None:
    """Switch ``db`` to its write-ahead log.  Two commands opening one new table at once: SQLite
    answers the second's switch "database is locked" at once, without its busy timeout (measured:
    68 of 300 simultaneous opens), so the switch is retried until the first's is done."""
    deadline = time.monotonic() + _TIMEOUT_S
    while True:
        try:
            db.execute("PRAGMA journal_mode=WAL")
            return
        except sqlite3.OperationalError as exc:
            if "locked" not in str(exc) or time.monotonic() > deadline:
                raise
            time.sleep(0.01)


class StudyTable:
    """The rows of one study in ``folder/study.sqlite``.

    ``fields``: every column, in order (``sample`` and ``controller`` first); ``numeric``: those
    held as REAL (the metrics and ``diverged_at``).  Rows go in and come out as dicts of strings,
    as the CSV export writes them (``repr`` of a float, ``""`` for none), so a value read back is
    the value written, bit for bit.
    """

    def __init__(self, folder, fields: list[str], numeric: Iterable[str]):
        self.path = Path(folder) / FILE_NAME
        self.fields = list(fields)
        self.numeric = set(numeric)
        self.owner = uuid.uuid4().hex
        self._db = sqlite3.connect(self.path, timeout=_TIMEOUT_S, isolation_level=None)
        try:
            _write_ahead_log(self._db)
            self._db.execute("PRAGMA synchronous=NORMAL")
            with self._transaction():
                cols = ", ".join(f"{_quote(f)} {'REAL' if f in self.numeric else 'TEXT'}"
                                 for f in self.fields if f not in ("sample", "controller"))
                self._db.execute(f"CREATE TABLE IF NOT EXISTS runs (sample INTEGER NOT NULL, controller TEXT NOT "
                                 f"NULL, {cols}, PRIMARY KEY (sample, controller))")
                self._db.execute("CREATE TABLE IF NOT EXISTS claims (sample INTEGER PRIMARY KEY, owner TEXT NOT NULL)")
                self._db.execute("CREATE TABLE IF NOT EXISTS owners (owner TEXT PRIMARY KEY, host TEXT, pid INTEGER, "
                                 "seen REAL)")
                have = [r[1] for r in self._db.execute("PRAGMA table_info(runs)")]
                if have != self.fields:
                    raise ValueError(f"{self.path} has other columns than this study")
                self._db.execute("INSERT OR REPLACE INTO owners VALUES (?, ?, ?, ?)",
                                 (self.owner, _process_id(os.getpid()), os.getpid(), time.time()))
        except BaseException:
            self._db.close()  # (after the transaction's rollback)
            raise

    # -- transactions -----------------------------------------------------------------------------
    @contextmanager
    def _transaction(self):
        try:
            self._db.execute("BEGIN IMMEDIATE")
            yield
        except BaseException:
            # (also when BEGIN itself was interrupted, Ctrl-C's KeyboardInterrupt arriving as it
            # returns: the transaction it opened is rolled back, not left open for the next one)
            if self._db.in_transaction:
                self._db.execute("ROLLBACK")
            raise
        self._db.execute("COMMIT")

    def close(self) -> None:
        """Drop this command's claims and its owner entry; the rows stay."""
        try:
            with self._transaction():
                self._db.execute("DELETE FROM claims WHERE owner = ?", (self.owner,))
                self._db.execute("DELETE FROM owners WHERE owner = ?", (self.owner,))
        finally:
            self._db.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # -- rows -------------------------------------------------------------------------------------
    def add(self, rows: list[dict]) -> None:
        """Write one sample's rows (one transaction; a row already there is kept as it is) and
        release the sample's claim."""
        marks = ", ".join("?" * len(self.fields))
        values = [tuple(self._to_db(f, r.get(f, "")) for f in self.fields) for r in rows]
        with self._transaction():
            self._db.executemany(f"INSERT OR IGNORE INTO runs VALUES ({marks})", values)
            self._db.executemany("DELETE FROM claims WHERE sample = ?", {(int(r["sample"]),) for r in rows})
            self._db.execute("UPDATE owners SET seen = ? WHERE owner = ?", (time.time(), self.owner))

    def rows(self) -> dict[int, dict[str, dict]]:
        """Every row, by sample and controller."""
        out: dict[int, dict[str, dict]] = {}
        for values in self._db.execute(f"SELECT {', '.join(map(_quote, self.fields))} FROM runs"):
            row = {f: self._from_db(f, v) for f, v in zip(self.fields, values)}
            out.setdefault(int(values[0]), {})[row["controller"]] = row
        return out

    def _to_db(self, field, value):
        if field == "sample":
            return int(value)
        if field in self.numeric:
            return None if value in ("", None) else float(value)
        return str(value)

    def _from_db(self, field, value):
        if field == "sample":
            return str(value)
        if field in self.numeric:
            return "" if value is None else repr(float(value))
        return value

    # -- claims -----------------------------------------------------------------------------------
    def claim(self, wanted: list[int], limit: int) -> tuple[list[int], set[int]]:
        """Take up to ``limit`` of the samples ``wanted`` (in their order) that have no row and that
        no live command holds; the claims of commands that are gone are taken over first.

        Returns the samples taken and those of ``wanted`` found to have rows already (another
        command ran them), which the caller need not ask for again."""
        taken: list[int] = []
        settled: set[int] = set()
        with self._transaction():
            now = time.time()
            self._db.execute("UPDATE owners SET seen = ? WHERE owner = ?", (now, self.owner))
            gone = [o for o, host, pid, seen in self._db.execute("SELECT owner, host, pid, seen FROM owners")
                    if o != self.owner and not _alive(host, pid, seen, now)]
            for o in gone:
                self._db.execute("DELETE FROM claims WHERE owner = ?", (o,))
                self._db.execute("DELETE FROM owners WHERE owner = ?", (o,))
            chunk = max(limit, 500)
            for start in range(0, len(wanted), chunk):
                part = [int(s) for s in wanted[start:start + chunk]]
                marks = ", ".join("?" * len(part))
                done = {s for (s,) in self._db.execute(f"SELECT DISTINCT sample FROM runs WHERE sample IN ({marks})",
                                                       part)}
                held = {s for (s,) in self._db.execute(f"SELECT sample FROM claims WHERE sample IN ({marks})", part)}
                settled |= done
                for s in part:
                    if s not in done and s not in held:
                        taken.append(s)
                        if len(taken) == limit:
                            break
                if len(taken) == limit:
                    break
            self._db.executemany("INSERT INTO claims VALUES (?, ?)", [(s, self.owner) for s in taken])
        return taken, settled

    def release(self, samples: Iterable[int]) -> None:
        """Give back claims on samples this command will not run (it stopped early)."""
        with self._transaction():
            self._db.executemany("DELETE FROM claims WHERE sample = ? AND owner = ?",
                                 [(int(s), self.owner) for s in samples])


def _process_id(pid: int) -> str:
    """This host and, where the system tells it, the process's start time: a pid used again by
    another process is not taken for the owner."""
    try:
        started = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[19]
    except (OSError, IndexError):
        started = ""
    return f"{socket.gethostname()} {started}"


def _alive(host: str, pid: int, seen: float, now: float) -> bool:
    if host.split(" ")[0] == socket.gethostname():
        try:
            os.kill(int(pid), 0)
        except ProcessLookupError:
            return False
        except PermissionError:
            pass
        return _process_id(int(pid)) == host
    return math.isfinite(seen) and now - seen < _REMOTE_STALE_S


def count_rows(folder) -> int:
    """How many rows the study in ``folder`` holds (0 where it has none yet); read-only, so it can
    watch a study that is running."""
    path = Path(folder) / FILE_NAME
    if not path.exists():
        return 0
    db = sqlite3.connect(f"file:{path}?mode=ro", uri=True, timeout=_TIMEOUT_S)
    try:
        return db.execute("SELECT count(*) FROM runs").fetchone()[0]
    except sqlite3.OperationalError:  # created, its tables not yet
        return 0
    finally:
        db.close()
