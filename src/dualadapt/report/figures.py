"""Figures of a run, in the paper's arrangement (both joints on each figure).

Needs matplotlib (``pip install 'dualadapt[plot]'``); the rest of the package does not import
this module.

* ``memberships``: the fuzzy sets on each joint's velocity (paper, Fig. 2);
* per controller ``<name>-position``, ``-position-error``, ``-velocity``, ``-velocity-error``,
  ``-torque`` (for ``dual``, the paper's Figs 3, 4, 5 and 6 -- its Fig. 6 is the control input,
  no figure of the paper shows the velocity error --, and Figs 7-10 likewise for ``ctc``);
  ``-velocity-error`` has a second column after the transient, on its own y scale;
* ``errors``: |e| of every controller on a log scale;
* ``estimates-<name>``: a^(t) against the true parameters, for each adaptive controller;
* ``friction-<name>``: the learnt F^(dq) = Theta(T)^T xi(dq) against the true friction curve.

Legends sit outside the axes (constrained layout), never on the curves; a diverged run is marked
(a dotted line and its time) on every figure against time.  The report's captions are
:func:`dualadapt.report.page.figure_caption`.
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

from ..controllers import FuzzyFriction
from ..fuzzy import FuzzyBasis
from ..result import SimulationResult
from ..scenario import Scenario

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


def plain_log_ticks(axis) -> None:
    """A log axis ticked at 1, 2, 5 times the powers of ten with plain numbers (such axes often
    span less than a decade, where matplotlib labels its minor ticks as 6 x 10^1)."""
    from matplotlib import ticker

    axis.set_major_locator(ticker.LogLocator(base=10.0, subs=(1.0, 2.0, 5.0)))
    axis.set_major_formatter(ticker.FuncFormatter(lambda v, _: f"{v:g}"))
    axis.set_minor_formatter(ticker.NullFormatter())


def save_figure(fig, folder: Path, name: str) -> Path:
    """Write ``fig`` as ``<name>.png`` and ``.svg`` in ``folder`` and close it; returns the PNG."""
    engine = fig.get_layout_engine()
    if engine is not None:  # lay the figure out once, not once per file (half its drawing time)
        engine.execute(fig)
        # no engine left at all: with one (even "none", a placeholder) savefig draws the figure
        # once more before drawing it into the file
        with matplotlib.rc_context({"figure.autolayout": False, "figure.constrained_layout.use": False}):
            fig.set_layout_engine(None)
    # (reproducible files: no date in an SVG, and its element ids from a fixed salt)
    with matplotlib.rc_context({"svg.hashsalt": "dualadapt"}):
        for ext in FORMATS:
            fig.savefig(folder / f"{name}.{ext}", dpi=110, metadata={"Date": None} if ext == "svg" else None)
    plt.close(fig)
    return folder / f"{name}.png"


#: figure width [in]: 1100 px at the PNG's 110 dpi, the report's column, so the page shows them 1:1
WIDTH = 10.0
#: the velocity-error figure's second column shows t >= this (or the last three quarters of a
#: shorter run), on its own y scale: the first second's transient would flatten the rest
ZOOM_AFTER = 3.0


def _joint_axes(n: int, title: str, *, ncols: int = 1):
    # constrained layout: the legends outside the axes (fig.legend(loc="outside ...")) get room
    fig, axes = plt.subplots(n, ncols, figsize=(WIDTH, 2.1 + 1.6 * n), sharex="col", squeeze=False,
                             layout="constrained")
    fig.suptitle(title)
    return fig, (axes[:, 0] if ncols == 1 else axes)


def _legend_below(fig, ax, ncols: int | None = None):
    """One legend for the figure, below its axes (every axis has the same entries as ``ax``)."""
    handles, labels = ax.get_legend_handles_labels()
    if handles:
        fig.legend(handles, labels, loc="outside lower center", ncols=ncols or min(len(handles), 5),
                   fontsize=8, frameon=False)


def _mark_events(ax, r: SimulationResult):
    for t, label in r.events:
        if ax.get_xlim()[0] <= t <= ax.get_xlim()[1]:
            ax.axvline(t, color="0.4", ls="-.", lw=0.9)
            ax.text(t, 0.02, f" {label}", transform=ax.get_xaxis_transform(), va="bottom", fontsize=7,
                    color="0.3", bbox=dict(fc="white", ec="none", alpha=0.8, pad=1.0))


def _diverged(r: SimulationResult) -> str:
    """A title's note of a divergence ("" for a run that did not diverge)."""
    return "" if r.ok else f" (DIVERGED at t = {r.diverged_at:.3g} s)"


def _mark_divergence(ax, r: SimulationResult, *, color="k", label: str = "", row: int = 0):
    """A dotted vertical line at ``r.diverged_at`` and the time written beside it (at the top of
    the axes, one row lower for each earlier ``row`` of labels); nothing for a run that did not
    diverge, or whose divergence lies outside the axes' time range."""
    t = r.diverged_at
    if t is None:
        return
    lo, hi = ax.get_xlim()
    if not lo <= t <= hi + 1e-9 * max(1.0, abs(hi)):
        return
    ax.axvline(t, color=color, ls=":", lw=1.2)
    ax.text(t, 0.97 - 0.12 * row, f" {label}diverged at {t:.3g} s", transform=ax.get_xaxis_transform(),
            va="top", ha="left" if t < lo + 0.6 * (hi - lo) else "right", fontsize=8, color=color,
            bbox=dict(fc="white", ec="none", alpha=0.8, pad=1.0))


_PER_CONTROLLER = ("position", "position-error", "velocity", "velocity-error", "torque")


def _per_controller(folder, name, r: SimulationResult, key: str) -> Path:
    n = r.n_joints
    k = _every(len(r.t))
    t = r.t[k]
    diverged = _diverged(r)
    title, series, unit = {
        "position": ("position tracking", [(r.q, "$q$ (measured)", "-"), (r.q_d, r"$q_d$ (desired)", "--")],
                     "rad"),
        "position-error": (r"position error $e = q - q_d$", [(r.e, "e", "-")], "rad"),
        "velocity": ("velocity tracking", [(r.dq, r"$\dot q$ (measured)", "-"),
                                           (r.dq_d, r"$\dot q_d$ (desired)", "--")], "rad/s"),
        "velocity-error": (r"velocity error $\dot e = \dot q - \dot q_d$", [(r.de, r"\dot e", "-")], "rad/s"),
        "torque": (r"control input $\tau$", [(r.tau, r"\tau", "-")], "N m"),
    }[key]
    # the errors get a second column, after the transient on their own scale: the 0.5 rad start
    # would flatten the steady error the paper is about
    zoom = key in ("position-error", "velocity-error")
    fig, axes = _joint_axes(n, f"[{name}] {title}{diverged}", ncols=2 if zoom else 1)
    if zoom:  # right: the same after the transient, on its own scale
        t_end = float(r.t[-1])
        t_zoom = ZOOM_AFTER if t_end > 4.0 * ZOOM_AFTER / 3.0 else t_end / 4.0
        late = t >= t_zoom
        axes[0, 0].set_title("whole run", fontsize=9)
        axes[0, 1].set_title(f"$t \\geq {t_zoom:g}$ s, own y scale", fontsize=9)
    for i in range(n):
        for ax, cut in ([(axes[i, 0], slice(None)), (axes[i, 1], late)] if zoom else [(axes[i], slice(None))]):
            for arr, label, ls in series:
                ax.plot(t[cut], arr[k, i][cut], ls, lw=1.1, label=label)
            ax.grid(alpha=0.3)
            _mark_events(ax, r)
            _mark_divergence(ax, r)
        left = axes[i, 0] if zoom else axes[i]
        left.set_ylabel(f"joint {i + 1} [{unit}]" if len(series) > 1 else f"${series[0][1]}_{i + 1}$ [{unit}]")
    for ax in (axes[-1] if zoom else axes[-1:]):
        ax.set_xlabel("$t$ [s]")
    if len(series) > 1:
        _legend_below(fig, axes[0])
    return save_figure(fig, folder, f"{name}-{key}")


def _memberships(folder, basis: FuzzyBasis, v_span: float) -> Path:
    fig, axes = _joint_axes(basis.n_joints, "fuzzy sets on joint velocity (paper, Fig. 2)")
    v = np.linspace(-v_span, v_span, 801)
    same = bool(np.all(basis.centres == basis.centres[0]))
    for i, ax in enumerate(axes):
        mu = basis.memberships(i, v)
        for k in range(basis.n_sets):
            ax.plot(v, mu[:, k], lw=1.2, label=f"set {k + 1} ($c$ = {basis.centres[i, k]:.3g})")
        ax.plot(v, basis(i, v).max(axis=1), "k:", lw=0.8, label=r"largest normalised $\xi_k$")
        ax.set_ylabel(f"membership $\\mu_k(\\dot q_{i + 1})$, joint {i + 1}", fontsize=8)
        ax.grid(alpha=0.3)
        if not same:  # each joint's own centres, beside its axes
            ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.01, 0.5))
    if same:
        fig.legend(*axes[0].get_legend_handles_labels(), loc="outside right center", fontsize=7)
    axes[-1].set_xlabel(r"joint velocity $\dot q$ [rad/s]")
    return save_figure(fig, folder, "memberships")


def _errors(folder, results) -> Path:
    n = next(iter(results.values())).n_joints
    fig, axes = _joint_axes(n, "tracking error $|e|$ of every controller")
    colors = _colors(results)
    for i, ax in enumerate(axes):
        for name, r in results.items():
            k = _every(len(r.t))
            ax.semilogy(r.t[k], np.maximum(np.abs(r.e[k, i]), 1e-12), lw=0.9, color=colors[name],
                        label=name + ("" if r.ok else f" (diverged at {r.diverged_at:.3g} s)"))
        ax.set_ylabel(f"$|e_{i + 1}|$ [rad]")
        _mark_events(ax, next(iter(results.values())))
        diverged = [(name, r) for name, r in results.items() if not r.ok]
        for row, (name, r) in enumerate(diverged):
            _mark_divergence(ax, r, color=colors[name], label=f"{name} ", row=row)
        ax.grid(alpha=0.3, which="both")
    axes[-1].set_xlabel("$t$ [s]")
    _legend_below(fig, axes[0], ncols=min(len(results), 6))
    return save_figure(fig, folder, "errors")


def _estimates_many(folder, name, r: SimulationResult) -> Path:
    """Many parameters (a URDF robot): each estimate relative to its true value, on one axis."""
    fig, ax = plt.subplots(1, 1, figsize=(WIDTH, 4.5), layout="constrained")
    k = _every(len(r.t))
    truth = r.a_true if r.a_true is not None else r.a_hat[0]
    shown = np.abs(truth) > 1e-9 * max(1.0, float(np.abs(truth).max()))
    ratio = r.a_hat[k][:, shown] / truth[shown]
    ax.plot(r.t[k], ratio, lw=0.6, alpha=0.7)
    ax.axhline(1.0, color="k", ls="--", lw=0.9)
    ax.set_ylabel(r"$\hat a_j(t)\,/\,a_j$ (estimate over the true value)")
    ax.set_xlabel("$t$ [s]")
    ax.set_title(f"[{name}] {int(shown.sum())} parameter estimates relative to the truth "
                 f"({r.a_hat.shape[1] - int(shown.sum())} zero parameters not shown)"
                 + _diverged(r), fontsize=9)
    ax.grid(alpha=0.3)
    _mark_events(ax, r)
    _mark_divergence(ax, r)
    return save_figure(fig, folder, f"estimates-{name}")


#: units of the two-link arm's parameters (its module docstring): alpha, beta, eps, eta are
#: inertias [kg m^2]; the parameters of a URDF robot are named ``<body>.<quantity>``
_PARAMETER_UNITS = {"alpha": r"$\alpha$ [kg m$^2$]", "beta": r"$\beta$ [kg m$^2$]",
                    "eps": r"$\varepsilon$ [kg m$^2$]", "eta": r"$\eta$ [kg m$^2$]"}


def _parameter_label(name: str) -> str:
    """An estimate's axis label: the symbol and unit of a known parameter, else its name."""
    return _PARAMETER_UNITS.get(name, name.replace("_", r"\_"))


def _estimates(folder, name, r: SimulationResult) -> Path:
    p = r.a_hat.shape[1]
    if p > 8:
        return _estimates_many(folder, name, r)
    fig, axes = plt.subplots(p, 1, figsize=(WIDTH, 1.6 + 1.2 * p), sharex=True, squeeze=False,
                             layout="constrained")
    fig.suptitle(f"[{name}] parameter estimates $\\hat a(t)$"
                 + ("" if r.a_true is not None else " (true values unknown)")
                 + _diverged(r))
    for j, ax in enumerate(axes[:, 0]):
        k = _every(len(r.t))
        ax.plot(r.t[k], r.a_hat[k, j], lw=1.1, label=r"estimate $\hat a(t)$")
        if r.a_true_history:
            ts = [t for t, _ in r.a_true_history] + [float(r.t[-1])]
            vs = [a[j] for _, a in r.a_true_history]
            ax.step(ts, vs + vs[-1:], where="post", color="k", ls="--", lw=0.9, label="true value")
        ax.set_ylabel(_parameter_label(r.param_names[j]), fontsize=8)
        _mark_events(ax, r)
        _mark_divergence(ax, r)
        ax.grid(alpha=0.3)
    axes[-1, 0].set_xlabel("$t$ [s]")
    _legend_below(fig, axes[0, 0])
    return save_figure(fig, folder, f"estimates-{name}")


def _friction(folder, name, r: SimulationResult, basis: FuzzyBasis, friction) -> Path:
    n = r.n_joints
    v_span = max(1.2 * float(np.abs(r.dq).max()), float(np.abs(basis.centres).max()) * 1.5)
    v = np.linspace(-v_span, v_span, 601)
    when = "$t = T$" if r.ok else f"$t$ = {float(r.t[-1]):.3g} s, the last finite state"
    fig, axes = _joint_axes(n, f"[{name}] learnt $\\hat F(\\dot q) = \\Theta^T \\xi(\\dot q)$ at {when} against "
                               "the true friction")
    for i, ax in enumerate(axes):
        est = basis(i, v) @ r.theta[-1, i]
        dq = np.zeros((v.shape[0], n))
        dq[:, i] = v
        true = np.array([friction.steady_state(row)[i] for row in dq]) if friction is not None else 0 * v
        ax.plot(v, true, "k--", lw=1.0, label=r"true $F(\dot q)$")
        ax.plot(v, est, lw=1.2, label=r"learnt $\hat F(\dot q)$, " + ("$t = T$" if r.ok else "last finite state"))
        hi = np.abs(r.dq[:, i]).max()
        ax.axvspan(-hi, hi, color="C1", alpha=0.08, label="velocities visited")
        ax.set_ylabel(f"friction $F_{i + 1}$ [N m]")
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel(r"joint velocity $\dot q$ [rad/s]")
    _legend_below(fig, axes[0])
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
    from .._forked import run_jobs

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    jobs = [(f"figure {name}", fn, (folder, *args)) for name, fn, args in _jobs(scenario, results)]
    return {p.stem: p for p in run_jobs(jobs, workers)}
