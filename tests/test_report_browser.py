"""report.html renders in headless Chromium with the network off (issue: a self-contained page),
its figures at the page's width (issue: a readable report).

Runs where Chromium is installed (Debian: ``apt-get install chromium``); the structural checks
(no external resource, every figure embedded) run everywhere, in test_cli.py.  The manual
equivalent is in docs/report.md.
"""

from __future__ import annotations

import shutil
import subprocess

import numpy as np
import pytest

import dualadapt as da

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser") or shutil.which("google-chrome")
pytestmark = pytest.mark.skipif(CHROMIUM is None, reason="Chromium not installed (apt-get install chromium)")


def test_report_renders_with_figures_offline(tmp_path):
    from matplotlib.image import imread

    from dualadapt.report.output import write_run

    sc = da.paper_scenario(t_final=2.0, controllers=("dual", "ctc"))
    out = write_run(tmp_path / "run", sc, sc.run(), elapsed=0.1).path
    shot = tmp_path / "shot.png"
    cmd = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
           "--disable-background-networking", "--disable-component-update", "--disable-sync",
           f"--user-data-dir={tmp_path / 'profile'}", "--proxy-server=127.0.0.1:9",  # no network
           "--window-size=1200,2400", f"--screenshot={shot}", (out / "report.html").as_uri()]
    subprocess.run(cmd, check=True, capture_output=True, timeout=120)
    img = imread(shot)
    assert img.shape[0] == 2400 and img.shape[1] == 1200
    rgb = img[..., :3]
    # the page is not blank: text, a table and plotted figures give many distinct colours
    assert rgb.std() > 0.05
    assert len(np.unique((rgb[::4, ::4].reshape(-1, 3) * 255).astype(int), axis=0)) > 50
    # the figures take the page's width (issue: figures at the page's width): the grey border of
    # an image (#ddd) runs down its left and right edges, at least 1000 of the 1200 px apart
    border = np.all(np.abs(rgb - 221 / 255) < 0.02, axis=2)
    run = longest = np.zeros(border.shape[1], dtype=int)
    for row in border:
        run = np.where(row, run + 1, 0)
        longest = np.maximum(longest, run)
    edges = np.flatnonzero(longest >= 300)  # a figure is some 500 px high
    assert edges.size >= 2 and edges[-1] - edges[0] >= 1000, edges
