"""Figures drawn in worker processes are the files drawn in this one, in the report's order, and
a figure that fails in a worker fails the call here; no legend covers the data, the velocity
error has a panel after the transient, and a diverged run is marked on every figure against time."""

from __future__ import annotations

import sys

import numpy as np
import pytest

pytest.importorskip("matplotlib")

import dualadapt as da  # noqa: E402
from dualadapt.report import figures  # noqa: E402

needs_fork = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="figures are drawn in this process "
                                "where fork is not used")


@pytest.fixture(scope="module")
def ctc_run():
    sc = da.paper_scenario(controllers=("ctc",), t_final=0.5)
    return sc, sc.run()


@needs_fork
def test_figures_drawn_in_workers_are_the_files_drawn_here(tmp_path, ctc_run):
    sc, results = ctc_run
    here = figures.write_figures(tmp_path / "here", sc, results, workers=1)
    workers = figures.write_figures(tmp_path / "workers", sc, results, workers=2)
    expected = [f"ctc-{k}" for k in ("position", "position-error", "velocity", "velocity-error", "torque")] + ["errors"]
    assert list(here) == list(workers) == expected
    for name in expected:
        assert workers[name].parent == tmp_path / "workers"
        assert workers[name].read_bytes() == here[name].read_bytes()
        svg = workers[name].with_suffix(".svg").read_bytes()
        assert svg == here[name].with_suffix(".svg").read_bytes() and b"<dc:date>" not in svg


@needs_fork
def test_a_figure_failing_in_a_worker_fails_the_call(tmp_path, ctc_run, monkeypatch):
    sc, results = ctc_run

    def broken(folder, name, r, key):
        raise ValueError(f"cannot draw {name}-{key}")

    monkeypatch.setattr(figures, "_per_controller", broken)  # before the workers are forked
    with pytest.raises(RuntimeError, match="figure ctc-position: ValueError: cannot draw ctc-position"):
        figures.write_figures(tmp_path / "f", sc, results, workers=2)


# -- what the figures show (issue: a readable report) ----------------------------------------------

def _drawn(tmp_path, monkeypatch, sc, results, check, only=None):
    """Draw the figures of ``results`` (those named in ``only``, default all), calling
    ``check(name, fig, renderer)`` on each once it is laid out and drawn as it is saved; returns
    the names checked."""
    save = figures.save_figure
    seen = []

    def checked(fig, folder, name):
        fig.canvas.draw()  # runs the layout engine, as savefig does
        check(name, fig, fig.canvas.get_renderer())
        seen.append(name)
        return save(fig, folder, name)

    monkeypatch.setattr(figures, "save_figure", checked)
    for name, fn, args in figures._jobs(sc, results):
        if only is None or name in only:
            fn(tmp_path, *args)
    return seen


def _overlaps(a, b) -> bool:
    return a.x0 < b.x1 and b.x0 < a.x1 and a.y0 < b.y1 and b.y0 < a.y1


@pytest.fixture(scope="module")
def paper_run():
    sc = da.paper_scenario(t_final=5.0)
    return sc, sc.run()


def test_no_legend_covers_the_data_of_any_axes(tmp_path, monkeypatch, paper_run):
    sc, results = paper_run
    with_legend = []

    def check(name, fig, renderer):
        legends = list(fig.legends) + [ax.get_legend() for ax in fig.axes if ax.get_legend() is not None]
        if legends:
            with_legend.append(name)
        for legend in legends:
            box = legend.get_window_extent(renderer)
            for ax in fig.axes:
                assert not _overlaps(box, ax.get_window_extent(renderer)), (name, ax.get_ylabel())
            # and within the figure: not cut off at its edges
            assert fig.bbox.x0 - 1 <= box.x0 and box.x1 <= fig.bbox.x1 + 1 and fig.bbox.y0 - 1 <= box.y0, name

    seen = _drawn(tmp_path, monkeypatch, sc, results, check)
    assert len(seen) == 26
    # the ones the issue named, and every figure with more than one kind of curve
    assert {"memberships", "errors", "estimates-dual", "estimates-slotine_li", "friction-dual",
            "dual-position", "dual-velocity", "ctc-position"} <= set(with_legend)


def test_the_velocity_error_has_a_panel_after_the_transient_on_its_own_scale(tmp_path, monkeypatch, paper_run):
    sc, results = paper_run

    def check(name, fig, renderer):
        axes = fig.axes
        assert len(axes) == 2 * results["dual"].n_joints
        for whole, late in zip(axes[0::2], axes[1::2]):
            assert whole.get_xlim()[0] < 0.5 and late.get_xlim()[0] >= figures.ZOOM_AFTER - 0.2
            span = lambda ax: ax.get_ylim()[1] - ax.get_ylim()[0]  # noqa: E731
            assert span(late) < 0.2 * span(whole)  # the transient no longer sets the scale

    assert _drawn(tmp_path, monkeypatch, sc, results, check, only={"dual-velocity-error"}) == ["dual-velocity-error"]


def test_a_diverged_run_is_marked_where_it_diverged_on_every_time_figure(tmp_path, monkeypatch):
    import dataclasses

    sc = dataclasses.replace(da.paper_scenario(t_final=1.0, controllers=("dual", "ctc")), divergence_bound=9.0)
    results = sc.run()
    t_div = results["dual"].diverged_at
    assert t_div is not None and results["ctc"].ok
    timed = {f"dual-{k}" for k in figures._PER_CONTROLLER} | {"errors", "estimates-dual"}

    def check(name, fig, renderer):
        for ax in fig.axes:
            lines = [ln for ln in ax.get_lines() if np.allclose(ln.get_xdata(), t_div)]
            texts = [t.get_text() for t in ax.texts if "diverged at" in t.get_text()]
            if name in timed:
                assert lines and texts, (name, ax.get_ylabel())
            else:  # the controller that did not diverge
                assert not texts, name

    seen = _drawn(tmp_path, monkeypatch, sc, results, check, only=timed | {"ctc-position", "ctc-torque"})
    assert set(seen) == timed | {"ctc-position", "ctc-torque"}
