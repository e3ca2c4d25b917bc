"""Figures drawn in worker processes are the files drawn in this one, in the report's order, and
a figure that fails in a worker fails the call here."""

from __future__ import annotations

import sys

import pytest

pytest.importorskip("matplotlib")

import dualadapt as da  # noqa: E402
from dualadapt import figures  # noqa: E402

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
