"""The result of a simulation: frozen, time-major arrays and a status.

Array layout (``N`` samples, ``n`` joints, ``p`` parameters, ``m`` fuzzy sets per joint):

==========================  ============  ============================================
attribute                   shape         meaning
==========================  ============  ============================================
``t``                       ``(N,)``      time, s
``q, dq``                   ``(N, n)``    plant joint position (rad) and velocity (rad/s)
``q_d, dq_d, ddq_d``        ``(N, n)``    reference
``e, de``                   ``(N, n)``    ``q - q_d`` and ``dq - dq_d``
``tau``                     ``(N, n)``    control torque, N m
``s``                       ``(N, n)``    sliding variable ``de + Lambda e``
``friction_estimate``       ``(N, n)``    the controller's friction compensation, N m
``friction``                ``(N, n)``    the plant's true friction, N m
``states[name]``            ``(N, ...)``  every state of the closed loop beyond ``q, dq``,
                                          by name: the plant's parts' (a friction state),
                                          then the controller's terms' (``a_hat (N, p)``
                                          parameter estimates, ``theta (N, n, m)`` fuzzy
                                          weights, any other term's); also attributes
                                          (``result.a_hat``)
==========================  ============  ============================================

Row ``k`` is the state at ``t[k]`` and the torque the controller applies there.  A run that
diverged keeps only its rows up to the last finite state: ``status`` says why, ``diverged_at``
when.
"""

from __future__ import annotations

import csv
import enum
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ._linalg import all_finite_rows

__all__ = ["Status", "SimulationResult", "DivergedError"]


class DivergedError(RuntimeError):
    """Raised when a diverged result is asked for something only a complete run has."""


class Status(enum.Enum):
    """How a simulation ended."""

    OK = "ok"
    NONFINITE = "diverged: state not finite"
    BOUND = "diverged: state exceeded the divergence bound"
    SINGULAR = "diverged: plant inertia matrix not positive definite"

    @classmethod
    def from_code(cls, code: int) -> "Status":
        return (cls.OK, cls.NONFINITE, cls.BOUND, cls.SINGULAR)[code]

    @property
    def diverged(self) -> bool:
        return self is not Status.OK


@dataclass(frozen=True, eq=False)
class SimulationResult:
    """Time-major simulation data (layout in the module docstring) and how the run ended."""

    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    q_d: np.ndarray
    dq_d: np.ndarray
    ddq_d: np.ndarray
    tau: np.ndarray
    s: np.ndarray
    friction_estimate: np.ndarray
    friction: np.ndarray
    #: every state beyond ``q, dq`` by name, time-major in its shape (plant parts' first)
    states: dict
    #: each state's entry labels (column names ``<name>_<label>``)
    state_labels: dict
    status: Status
    dt: float
    t_final: float
    controller_name: str
    param_names: tuple[str, ...]
    #: the controller model's parameters (its fixed model, or a_hat(0) when it adapts)
    model_params: np.ndarray
    a_true: np.ndarray | None
    diverged_at: float | None = None
    message: str = ""
    #: ``(t, label)`` of every plant event (payload, friction change) within the run
    events: tuple[tuple[float, str], ...] = ()
    #: ``(t, a)``: the plant's true parameters from each time on (one entry without events);
    #: ``a_true`` is the last, in force at the end of the run
    a_true_history: tuple = ()
    #: the names in ``states`` that belong to the plant's parts
    plant_states: tuple[str, ...] = ()
    #: rows are every ``record_every``-th step (or control sample) of the run
    record_every: int = 1
    #: where ``record_every > 1``: ``(accumulators, steps, step)`` of the metrics taken over every
    #: step in the loop (:func:`dualadapt.metrics.metrics_from_steps`)
    step_metrics: tuple | None = None
    #: the controller's sparse states (:attr:`~dualadapt.layout.StateSpec.sparse`) by name, at
    #: the times ``sparse_t`` (every ``sparse_every``-th row and the last; a run that diverged or
    #: was stopped ends at the last such multiple before): their row ``k`` is at ``sparse_t[k]``,
    #: not ``t[k]``
    sparse_states: dict = field(default_factory=dict)
    sparse_t: np.ndarray | None = None

    def __post_init__(self):
        for name in ("t", "q", "dq", "q_d", "dq_d", "ddq_d", "tau", "s", "friction_estimate", "friction"):
            getattr(self, name).setflags(write=False)
        for arr in (*self.states.values(), *self.sparse_states.values()):
            arr.setflags(write=False)

    def __getattr__(self, name: str):
        # only for names that are not fields: a state by name (result.a_hat)
        if name.startswith("__"):
            raise AttributeError(name)
        states = self.__dict__.get("states")
        if states is not None and name in states:
            return states[name]
        sparse = self.__dict__.get("sparse_states") or {}
        if name in sparse:
            return sparse[name]
        raise AttributeError(f"{type(self).__name__} has no attribute or state {name!r}"
                             + (f"; its states are {list(states) + list(sparse)}" if states is not None else ""))

    @classmethod
    def from_record(cls, rec, rows, status, *, dt, layout, plant, controller, divergence_bound, every: int = 1,
                    sparse_every: int = 1):
        """The result of a loop that ran ``rows`` steps of ``dt`` (recording every ``every``-th
        into ``rec``) and ended with ``status``."""
        nsteps = (rec.x.shape[0] - 1) * every
        steps = rows
        rows = (rows - 1) // every + 1  # the rows of rec that hold data
        # rows holds the recorded samples; as a last guard, never keep a row with a non-finite value
        keep = rows
        for arr in rec.series():
            block = arr[:keep].reshape(keep, -1)
            if not all_finite_rows(block):  # compiled scan of the strided block, no copy; rarely false
                keep = int(np.argmin(np.isfinite(block).all(axis=1)))
        if keep < rows and not status.diverged:
            status = Status.NONFINITE
        keep = max(keep, 1)
        n = layout.n
        x = rec.x[:keep]
        t = np.arange(keep) * dt if every == 1 else (np.arange(keep) * every) * dt
        a_true = None
        history = ()
        if plant.model.param_names == controller.model.param_names:
            history = [(0.0, np.asarray(plant.model.params))]
            for ev in plant.events:
                if ev.params is not None and ev.t <= nsteps * dt:
                    history.append((float(ev.t), np.asarray(ev.params)))
            a_true = history[-1][1]
            history = tuple(history)
        diverged_at = None
        message = "completed"
        if status.diverged:
            diverged_at = float(steps * dt) if status is not Status.SINGULAR else float((steps - 1) * dt)
            message = (
                f"{controller.name}: {status.value} at t = {diverged_at:.4g} s "
                f"(bound {divergence_bound:g}); data kept up to t = {t[-1]:.4g} s"
            )
        cut = lambda a: a[:keep]  # noqa: E731  (views of the freshly allocated record: no copy)
        named, thin = layout.recorded_states(sparse_every > 1)
        states = named.split(x)
        labels = {sl.name: sl.labels for sl in named.slices}
        sparse_states, sparse_t = {}, None
        if thin.names:  # every sparse_every-th row of those kept, and the last
            rows_kept = np.arange(keep)
            at = rows_kept[(rows_kept % sparse_every == 0) | (rows_kept == rec.x.shape[0] - 1)]
            slots = np.where(at % sparse_every == 0, at // sparse_every, rec.xs.shape[0] - 1)
            sparse_states = thin.split(rec.xs[slots])
            sparse_t = t[at]
        controller_states = {k: v for k, v in states.items() if k not in layout.plant.names}
        for name, (values, names) in controller.reported_states(controller_states).items():
            states[name], labels[name] = values, names
        return cls(
            t=t,
            q=x[:, :n],
            dq=x[:, n:2 * n],
            q_d=cut(rec.q_d), dq_d=cut(rec.dq_d), ddq_d=cut(rec.ddq_d),
            tau=cut(rec.tau), s=cut(rec.s),
            friction_estimate=cut(rec.fhat), friction=cut(rec.f),
            states=states, state_labels=labels, sparse_states=sparse_states, sparse_t=sparse_t,
            status=status, dt=dt * every, t_final=nsteps * dt, controller_name=controller.name,
            param_names=tuple(controller.model.param_names), model_params=np.asarray(controller.model.params),
            a_true=a_true, diverged_at=diverged_at, message=message,
            events=tuple((ev.t, ev.label or "plant change") for ev in plant.events if ev.t <= nsteps * dt),
            a_true_history=history, plant_states=layout.plant.names, record_every=every,
            step_metrics=None if every == 1 or status.diverged else (rec.acc.copy(), nsteps, dt),
        )

    @property
    def final_params(self) -> np.ndarray:
        """The controller's model parameters at the end: ``a_hat(T)`` where it adapts them, its
        fixed model otherwise."""
        a = self.states.get("a_hat")
        return np.asarray(a[-1]) if a is not None else np.asarray(self.model_params)

    # -- derived --------------------------------------------------------------------------
    @property
    def e(self) -> np.ndarray:
        """Position error ``q - q_d``, ``(N, n)``."""
        return self.q - self.q_d

    @property
    def de(self) -> np.ndarray:
        """Velocity error ``dq - dq_d``, ``(N, n)``."""
        return self.dq - self.dq_d

    @property
    def ok(self) -> bool:
        return self.status is Status.OK

    @property
    def n_joints(self) -> int:
        return int(self.q.shape[1])

    def require_ok(self) -> "SimulationResult":
        """Return self, or raise :class:`DivergedError` with the reason if the run diverged."""
        if not self.ok:
            raise DivergedError(self.message)
        return self

    # -- export ---------------------------------------------------------------------------
    def columns(self) -> dict[str, np.ndarray]:
        """Flat, named columns (one per joint, and one per entry of every state:
        ``a_hat_<parameter>``, ``theta_<joint>_<set>``, ...), for tables and CSV."""
        n = self.n_joints
        cols: dict[str, np.ndarray] = {"t": self.t}
        for name in ("q", "dq", "q_d", "dq_d", "ddq_d", "e", "de", "tau", "s", "friction_estimate", "friction"):
            arr = getattr(self, name)
            for i in range(n):
                cols[f"{name}_{i + 1}"] = arr[:, i]
        for name, arr in self.states.items():
            flat = arr.reshape(arr.shape[0], -1)
            for j, label in enumerate(self.state_labels[name]):
                cols[f"{name}_{label}"] = flat[:, j]
        return cols

    def to_pandas(self):
        """A :class:`pandas.DataFrame` of :meth:`columns` indexed by ``t`` (needs pandas)."""
        try:
            import pandas as pd
        except ImportError as exc:  # pragma: no cover - depends on the environment
            raise ImportError("to_pandas() needs pandas: pip install 'dualadapt[pandas]'") from exc
        cols = self.columns()
        return pd.DataFrame(cols).set_index("t")

    def to_csv(self, path, *, overwrite: bool = False) -> Path:
        """Write :meth:`columns` as CSV (header row, full precision); returns the path.

        An existing file is kept (``FileExistsError``) unless ``overwrite``.  Written to a
        temporary file and renamed, so an interrupted write leaves no partial file.
        """
        path = Path(path)
        if path.exists() and not overwrite:
            raise FileExistsError(f"{path} exists; pass overwrite=True to replace it")
        cols = self.columns()
        tmp = path.with_name(f".{path.name}.part")
        try:
            with open(tmp, "w", newline="") as fh:
                w = csv.writer(fh)
                w.writerow(cols.keys())
                w.writerows(np.column_stack(list(cols.values())).tolist())
            tmp.replace(path)
        finally:
            tmp.unlink(missing_ok=True)
        return path

    def to_parquet(self, path, *, overwrite: bool = False) -> Path:
        """Write :meth:`columns` as a Parquet file (float64 columns, zstd); returns the path.

        Needs pyarrow (``pip install 'dualadapt[parquet]'``).  About a third of the CSV's size
        and exact; kept and replaced as :meth:`to_csv` does.
        """
        try:
            import pyarrow as pa
            import pyarrow.parquet as pq
        except ImportError as exc:
            raise ImportError("to_parquet() needs pyarrow: pip install 'dualadapt[parquet]'") from exc
        path = Path(path)
        if path.exists() and not overwrite:
            raise FileExistsError(f"{path} exists; pass overwrite=True to replace it")
        table = pa.table({k: pa.array(np.ascontiguousarray(v), pa.float64()) for k, v in self.columns().items()})
        tmp = path.with_name(f".{path.name}.part")
        try:
            pq.write_table(table, tmp, compression="zstd")
            tmp.replace(path)
        finally:
            tmp.unlink(missing_ok=True)
        return path

