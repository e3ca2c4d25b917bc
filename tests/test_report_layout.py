"""report.html is readable (issue: legends, captions, width, contents, a diverged controller):
every figure has a caption saying what it shows and, where one corresponds, which figure of the
paper it is; the contents' links resolve; a diverged controller keeps its row of estimates."""

from __future__ import annotations

import dataclasses
import re
from html.parser import HTMLParser

import pytest

pytest.importorskip("matplotlib")

import dualadapt as da  # noqa: E402
from dualadapt.metrics import compute_metrics  # noqa: E402
from dualadapt.report.output import write_run  # noqa: E402
from dualadapt.report.page import CSS, figure_caption, render_report  # noqa: E402


class _Page(HTMLParser):
    """The ids, the in-page links, the figures (id, caption text) and the table rows of a page."""

    def __init__(self, text: str):
        super().__init__()
        self.ids, self.links, self.figures, self.rows = [], [], [], []
        self._caption = self._row = None
        self._figure = None
        self.feed(text)

    def handle_starttag(self, tag, attrs):
        attrs = dict(attrs)
        if "id" in attrs:
            self.ids.append(attrs["id"])
        if tag == "a" and attrs.get("href", "").startswith("#"):
            self.links.append(attrs["href"][1:])
        if tag == "figure":
            self._figure = attrs.get("id")
        if tag == "figcaption":
            self._caption = ""
        if tag == "tr":
            self._row = {"class": attrs.get("class", ""), "cells": []}
        if tag == "td" and self._row is not None:
            self._row["cells"].append("")

    def handle_endtag(self, tag):
        if tag == "figcaption":
            self.figures.append((self._figure, self._caption))
            self._caption = None
        if tag == "tr" and self._row is not None:
            self.rows.append(self._row)
            self._row = None

    def handle_data(self, data):
        if self._caption is not None:
            self._caption += data
        if self._row is not None and self._row["cells"]:
            self._row["cells"][-1] += data


@pytest.fixture(scope="module")
def diverged_run():
    """dual diverges at t = 0.273 s (its estimates leave the bound), ctc does not."""
    sc = dataclasses.replace(da.paper_scenario(t_final=1.0, controllers=("dual", "ctc")), divergence_bound=9.0)
    results = sc.run()
    assert not results["dual"].ok and results["ctc"].ok
    return sc, results


@pytest.fixture(scope="module")
def page(diverged_run, tmp_path_factory):
    sc, results = diverged_run
    out = write_run(tmp_path_factory.mktemp("run") / "run", sc, results, elapsed=0.1).path
    return (out / "report.html").read_text()


def test_every_figure_has_a_numbered_caption_that_says_what_it_shows(page, diverged_run):
    sc, results = diverged_run
    p = _Page(page)
    # memberships, dual's and ctc's five, errors, estimates-dual, friction-dual
    assert len(p.figures) == page.count("<img ") == 14
    for i, (ident, caption) in enumerate(p.figures, 1):
        name = ident.removeprefix("fig-")
        assert caption.startswith(f"Figure {i}. ") and caption.endswith(f"{name}.png"), caption
        text = caption.removeprefix(f"Figure {i}. ").removesuffix(f"{name}.png").strip()
        assert text != name and len(text) > 50, caption
    captions = {ident.removeprefix("fig-"): c for ident, c in p.figures}
    # the paper's numbering (its Figs 3-6 for the dual law, 7-10 for computed torque)
    for name, number in {"dual-position": 3, "dual-position-error": 4, "dual-velocity": 5, "dual-torque": 6,
                         "ctc-position": 7, "ctc-position-error": 8, "ctc-velocity": 9, "ctc-torque": 10}.items():
        assert f"The paper's Fig. {number}." in captions[name], captions[name]
    for name in ("dual-velocity-error", "ctc-velocity-error", "errors", "estimates-dual"):
        assert "paper's Fig. " not in captions[name] or "No figure of the paper" in captions[name], captions[name]
    # the diverged controller is said to be, where its curves are
    for name in ("dual-position", "errors", "estimates-dual"):
        assert "dual diverged" in captions[name] and "0.273" in captions[name], captions[name]
    assert "diverged" not in captions["ctc-position"]
    assert "dual diverged" in captions["friction-dual"] and "dotted" not in captions["friction-dual"]


def test_the_contents_link_every_section_and_figure_and_every_link_resolves(page):
    p = _Page(page)
    assert len(set(p.ids)) == len(p.ids)  # unique
    assert p.links and set(p.links) <= set(p.ids)
    assert {"scenario", "metrics", "parameters", "figures"} <= set(p.links)
    assert {ident for ident, _ in p.figures} <= set(p.links)
    assert page.index("class='toc'") < page.index("id='scenario'")  # at the top


def test_the_figures_take_the_page_width():
    assert re.search(r"figure img \{[^}]*\bwidth: 100%", CSS)


def test_a_diverged_controller_keeps_its_row_of_last_finite_estimates(page, diverged_run, tmp_path):
    sc, results = diverged_run
    r = results["dual"]
    table = page[page.index("id='parameters'"):]
    rows = {row["cells"][0]: row for row in _Page(table[:table.index("</table>")]).rows}
    assert set(rows) == {"dual", "ctc"}
    dual = rows["dual"]
    assert dual["class"] == "diverged"
    assert any(f"diverged at t = {r.diverged_at:.4g} s" in c and "last finite estimates" in c for c in dual["cells"])
    for name, value, true in zip(r.param_names, r.a_hat[-1], r.a_true):
        assert f"{name} = {value:.4g} (true {true:.4g})" in dual["cells"], dual
    # the same page rendered on its own from the results
    metrics = {name: compute_metrics(res) for name, res in results.items()}
    alone = render_report(sc, metrics, {}, results=results)
    assert f"alpha = {r.a_hat[-1, 0]:.4g} (true" in alone and "last finite estimates" in alone


def test_a_caption_claims_a_paper_figure_only_for_the_paper_arm(diverged_run):
    sc, results = diverged_run
    metrics = {name: compute_metrics(r) for name, r in results.items()}
    realistic = dataclasses.replace(sc, control_period=1e-3)
    assert figure_caption("dual-position", sc, metrics).endswith("The paper's Fig. 3. dual diverged: state exceeded "
                                                                 "the divergence bound at t = 0.273 s (dotted line); "
                                                                 "its curves stop at its last finite state.")
    assert "counterpart of the paper's Fig. 3" in figure_caption("dual-position", realistic, metrics)
    assert figure_caption("filmstrip", sc, metrics) == "filmstrip"  # unknown: its name (report/output.py gives its own)
