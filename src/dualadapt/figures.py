"""Figures of a run, in the paper's arrangement (both joints on each figure).

Needs matplotlib (``pip install 'dualadapt[plot]'``); the rest of the package does not import
this module.

* ``memberships``: the fuzzy sets on each joint's velocity (paper, Fig. 2);
* per controller ``<name>-position``, ``-position-error``, ``-velocity``, ``-velocity-error``,
  ``-torque`` (paper, Figs 3-6 for the dual controller and 7-10 for computed torque);
* ``errors``: |e| of every controller on a log scale;
* ``estimates-<name>``: a^(t) against the true parameters, for each adaptive controller;
* ``friction-<name>``: the learnt F^(dq) = Theta(T)^T xi(dq) against the true friction curve.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

try:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
except ImportError as exc:  # pragma: no cover - depends on the environment
    raise ImportError("figures need matplotlib: pip install 'dualadapt[plot]'") from exc

from .controllers import FuzzyFriction
from .fuzzy import FuzzyBasis
from .result import SimulationResult
from .scenario import Scenario

__all__ = ["write_figures", "save_figure", "FORMATS"]

FORMATS = ("png", "svg")
_COLORS = {"dual": "C0", "slotine_li": "C2", "fuzzy": "C4", "ctc": "C3"}
_SPARE = ("C1", "C5", "C6", "C8", "C9", "C7")


def _colors(names) -> dict:
    spare = iter(_SPARE * 4)
    return {n: _COLORS.get(n) or next(spare) for n in names}


#: at most this many samples are drawn per curve (every k-th sample; 20 s at 1 ms is 20 001)
MAX_POINTS = 4000


def _every(n_samples: int) -> slice:
    return slice(None, None, max(1, -(-n_samples // MAX_POINTS)))


def save_figure(fig, folder: Path, name: str) -> Path:
    """Write ``fig`` as ``<name>.png`` and ``.svg`` in ``folder`` and close it; returns the PNG."""
    # (reproducible files: no date in an SVG, and its element ids from a fixed salt)
    with matplotlib.rc_context({"svg.hashsalt": "dualadapt"}):
        for ext in FORMATS:
            fig.savefig(folder / f"{name}.{ext}", dpi=110, metadata={"Date": None} if ext == "svg" else None)
    plt.close(fig)
    return folder / f"{name}.png"


def _joint_axes(n: int, title: str):
    fig, axes = plt.subplots(n, 1, figsize=(7.0, 1.9 + 1.6 * n), sharex=True, squeeze=False)
    fig.suptitle(title)
    return fig, axes[:, 0]


def _mark_events(ax, r: SimulationResult):
    for t, label in r.events:
        ax.axvline(t, color="0.4", ls="-.", lw=0.9)
        ax.text(t, ax.get_ylim()[0], f" {label}", va="bottom", fontsize=7, color="0.3")


def _mark_divergence(ax, r: SimulationResult):
    if r.diverged_at is not None:
        ax.axvline(r.diverged_at, color="k", ls=":", lw=1)
        ax.text(r.diverged_at, ax.get_ylim()[1], f" diverged at {r.diverged_at:.3g} s", va="top", fontsize=8)


_PER_CONTROLLER = ("position", "position-error", "velocity", "velocity-error", "torque")


def _per_controller(folder, name, r: SimulationResult, key: str) -> Path:
    n = r.n_joints
    k = _every(len(r.t))
    t = r.t[k]
    tag = f"[{name}]" + ("" if r.ok else f" DIVERGED at t = {r.diverged_at:.3g} s")
    title, series, unit = {
        "position": ("position tracking", [(r.q, "q", "-"), (r.q_d, "q_d", "--")], "rad"),
        "position-error": ("position error e = q - q_d", [(r.e, "e", "-")], "rad"),
        "velocity": ("velocity tracking", [(r.dq, "dq", "-"), (r.dq_d, "dq_d", "--")], "rad/s"),
        "velocity-error": ("velocity error", [(r.de, "de", "-")], "rad/s"),
        "torque": ("control input", [(r.tau, "tau", "-")], "N m"),
    }[key]
    fig, axes = _joint_axes(n, f"{tag} {title}")
    for i, ax in enumerate(axes):
        for arr, label, ls in series:
            ax.plot(t, arr[k, i], ls, lw=1.1, label=f"{label}{i + 1}")
        ax.set_ylabel(f"joint {i + 1} [{unit}]")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
        _mark_events(ax, r)
        _mark_divergence(ax, r)
    axes[-1].set_xlabel("t [s]")
    fig.tight_layout()
    return save_figure(fig, folder, f"{name}-{key}")


def _memberships(folder, basis: FuzzyBasis, v_span: float) -> Path:
    fig, axes = _joint_axes(basis.n_joints, "fuzzy sets on joint velocity (paper, Fig. 2)")
    v = np.linspace(-v_span, v_span, 801)
    for i, ax in enumerate(axes):
        mu = basis.memberships(i, v)
        for k in range(basis.n_sets):
            ax.plot(v, mu[:, k], lw=1.2, label=f"set {k + 1} (c = {basis.centres[i, k]:.3g})")
        ax.plot(v, basis(i, v).max(axis=1), "k:", lw=0.8, label="largest normalised xi")
        ax.set_ylabel(f"joint {i + 1}")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="center right")
    axes[-1].set_xlabel("dq [rad/s]")
    fig.tight_layout()
    return save_figure(fig, folder, "memberships")


def _errors(folder, results) -> Path:
    n = next(iter(results.values())).n_joints
    fig, axes = _joint_axes(n, "tracking error |e| of every controller")
    colors = _colors(results)
    for i, ax in enumerate(axes):
        for name, r in results.items():
            k = _every(len(r.t))
            ax.semilogy(r.t[k], np.maximum(np.abs(r.e[k, i]), 1e-12), lw=0.9, color=colors[name],
                        label=name + ("" if r.ok else " (diverged)"))
        ax.set_ylabel(f"joint {i + 1} [rad]")
        _mark_events(ax, next(iter(results.values())))
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=8, loc="upper right")
    axes[-1].set_xlabel("t [s]")
    fig.tight_layout()
    return save_figure(fig, folder, "errors")


def _estimates_many(folder, name, r: SimulationResult) -> Path:
    """Many parameters (a URDF robot): each estimate relative to its true value, on one axis."""
    fig, ax = plt.subplots(1, 1, figsize=(7.0, 4.0))
    k = _every(len(r.t))
    truth = r.a_true if r.a_true is not None else r.a_hat[0]
    shown = np.abs(truth) > 1e-9 * max(1.0, float(np.abs(truth).max()))
    ratio = r.a_hat[k][:, shown] / truth[shown]
    ax.plot(r.t[k], ratio, lw=0.6, alpha=0.7)
    ax.axhline(1.0, color="k", ls="--", lw=0.9)
    ax.set_ylabel("a^ / a (true)")
    ax.set_xlabel("t [s]")
    ax.set_title(f"[{name}] {int(shown.sum())} parameter estimates relative to the truth "
                 f"({r.a_hat.shape[1] - int(shown.sum())} zero parameters not shown)", fontsize=9)
    ax.grid(alpha=0.3)
    _mark_events(ax, r)
    fig.tight_layout()
    return save_figure(fig, folder, f"estimates-{name}")


def _estimates(folder, name, r: SimulationResult) -> Path:
    p = r.a_hat.shape[1]
    if p > 8:
        return _estimates_many(folder, name, r)
    fig, axes = plt.subplots(p, 1, figsize=(7.0, 1.3 + 1.2 * p), sharex=True, squeeze=False)
    fig.suptitle(f"[{name}] parameter estimates a^(t)" + ("" if r.a_true is not None else " (true values unknown)"))
    for j, ax in enumerate(axes[:, 0]):
        k = _every(len(r.t))
        ax.plot(r.t[k], r.a_hat[k, j], lw=1.1, label=f"{r.param_names[j]}^")
        if r.a_true_history:
            ts = [t for t, _ in r.a_true_history] + [float(r.t[-1])]
            vs = [a[j] for _, a in r.a_true_history]
            ax.step(ts, vs + vs[-1:], where="post", color="k", ls="--", lw=0.9, label="true")
        _mark_events(ax, r)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="upper right")
    axes[-1, 0].set_xlabel("t [s]")
    fig.tight_layout()
    return save_figure(fig, folder, f"estimates-{name}")


def _friction(folder, name, r: SimulationResult, basis: FuzzyBasis, friction) -> Path:
    n = r.n_joints
    v_span = max(1.2 * float(np.abs(r.dq).max()), float(np.abs(basis.centres).max()) * 1.5)
    v = np.linspace(-v_span, v_span, 601)
    fig, axes = _joint_axes(n, f"[{name}] learnt F^(dq) = Theta(T)^T xi(dq) against the true friction")
    for i, ax in enumerate(axes):
        est = basis(i, v) @ r.theta[-1, i]
        dq = np.zeros((v.shape[0], n))
        dq[:, i] = v
        true = np.array([friction.steady_state(row)[i] for row in dq]) if friction is not None else 0 * v
        ax.plot(v, true, "k--", lw=1.0, label="true F(dq)")
        ax.plot(v, est, lw=1.2, label="F^(dq), t = T")
        hi = np.abs(r.dq[:, i]).max()
        ax.axvspan(-hi, hi, color="C1", alpha=0.08, label="velocities visited")
        ax.set_ylabel(f"joint {i + 1} [N m]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="upper left")
    axes[-1].set_xlabel("dq [rad/s]")
    fig.tight_layout()
    return save_figure(fig, folder, f"friction-{name}")


def _fuzzy_basis(controller) -> FuzzyBasis | None:
    """The fuzzy sets of a controller's fuzzy friction term, if it has one."""
    term = controller.term(FuzzyFriction)
    return None if term is None else controller.lowered_term(term).values["basis"]


def _jobs(scenario: Scenario, results: dict[str, SimulationResult]) -> list:
    """Every figure as ``(name, function, arguments)``, in the report's order; each function
    writes its figure (PNG and SVG) into the folder given as its first argument and returns the
    PNG's path.  What a result shows is found by name: ``a_hat`` gives the estimates figure,
    ``theta`` (the state of a fuzzy friction term) the learnt friction curve."""
    jobs = []
    bases = [_fuzzy_basis(c) for c in scenario.controllers if c.name in results]
    bases = [b for b in bases if b is not None]
    if bases:
        basis = bases[0]
        span = max(1.5 * float(np.abs(basis.centres).max()), 1.0)
        jobs.append(("memberships", _memberships, (basis, span)))
    for name, r in results.items():
        jobs += [(f"{name}-{key}", _per_controller, (name, r, key)) for key in _PER_CONTROLLER]
    jobs.append(("errors", _errors, (results,)))
    for c in scenario.controllers:
        r = results.get(c.name)
        if r is None:
            continue
        if "a_hat" in r.states:
            jobs.append((f"estimates-{c.name}", _estimates, (c.name, r)))
        if "theta" in r.states and isinstance(c.state_owner("theta"), FuzzyFriction):
            jobs.append((f"friction-{c.name}", _friction,
                         (c.name, r, _fuzzy_basis(c), scenario.plant.friction)))
    return jobs


def write_figures(folder, scenario: Scenario, results: dict[str, SimulationResult], *,
                  workers: int = 1) -> dict[str, Path]:
    """Write every figure (PNG and SVG) into ``folder``; returns ``{name: png path}`` in the
    report's order.

    ``workers > 1`` draws them in up to that many forked processes on Linux (matplotlib spends
    most of the time in Python, laying out text and ticks: about 0.5 s a figure on a 2 GHz core,
    26 figures for the paper's four controllers; see :func:`dualadapt._forked.run_jobs`).
    Elsewhere they are drawn here, one after the other.  The files are the same either way (and
    from run to run: the SVGs carry no date and fixed ids)."""
    from ._forked import run_jobs

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    jobs = [(f"figure {name}", fn, (folder, *args)) for name, fn, args in _jobs(scenario, results)]
    return {p.stem: p for p in run_jobs(jobs, workers)}
