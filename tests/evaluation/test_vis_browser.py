"""The u6d-vis gallery in a real browser (Debian's Chromium driven by Playwright): every
picture loads and the console stays clean."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from u6d_bench.datasets.base import open_dataset
from u6d_bench.datasets.build import build_bundle
from u6d_bench.datasets.synth import make_synthetic
from u6d_bench.evaluation.vis import make_gallery
from u6d_bench.records import ResultTable

CHROMIUM = "/usr/bin/chromium"
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync"]


def test_gallery_opens_in_chromium_without_console_errors(tmp_path):
    sync_api = pytest.importorskip("playwright.sync_api",
                                   reason="pip install 'u6d-bench[leaderboard-test]'")
    if not Path(CHROMIUM).exists():
        pytest.skip("Chromium not installed: apt-get install -y chromium")
    os.environ.setdefault("PLAYWRIGHT_SKIP_BROWSER_DOWNLOAD", "1")  # never download one
    tree = make_synthetic(tmp_path / "tree", preset="tiny", seed=2, scenes=1, frames=1)
    bundle = build_bundle(open_dataset("synthetic", tree), tmp_path / "b.u6d")
    g = bundle.gt
    n = len(g)
    t = g.t_m + np.linspace(0, 0.03, n)[:, None] * [1, 0, 0]
    res = ResultTable(scene_id=g.scene_id, im_id=g.im_id, obj_id=g.obj_id,
                      score=np.linspace(1, 0.5, n), R=g.R, t_m=t, time_s=np.full(n, 0.1),
                      line=np.arange(n) + 2)
    gallery = make_gallery(bundle, res, tmp_path / "vis", worst=3, images=["0/0"],
                           symmetric=True)
    problems = []
    with sync_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=ARGS)
        try:
            page = browser.new_page(viewport={"width": 1100, "height": 900})
            page.on("console", lambda m: problems.append(m.text) if m.type == "error" else None)
            page.on("pageerror", lambda e: problems.append(str(e)))
            page.on("requestfailed", lambda r: problems.append(f"failed: {r.url}"))
            page.goto(gallery.index.as_uri())
            page.wait_for_load_state("load")
            loaded = page.eval_on_selector_all(
                "img", "els => els.map(e => e.complete && e.naturalWidth > 0)")
            shot = Path(os.environ.get("U6D_TEST_ARTIFACTS", tmp_path)) / "vis-gallery.png"
            page.screenshot(path=str(shot))
        finally:
            browser.close()
    assert problems == []
    assert loaded == [True] * len(gallery.panels)
    assert shot.stat().st_size > 10_000
