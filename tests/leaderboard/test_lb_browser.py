"""A real browser (Debian's Chromium driven by Playwright) submits through the web form,
waits for scoring and finds the entry ranked on the split's page."""

from __future__ import annotations

import os
import shutil
import time
from pathlib import Path

import lb_helpers
import lb_stack
import pytest

lb_stack.require_stack()

CHROMIUM = "/usr/bin/chromium"
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync"]


@pytest.fixture(scope="module")
def browser():
    sync_api = pytest.importorskip("playwright.sync_api",
                                   reason="pip install 'u6d-bench[leaderboard-test]'")
    if not Path(CHROMIUM).exists():
        pytest.skip("Chromium not installed: apt-get install -y chromium chromium-driver")
    os.environ.setdefault("PLAYWRIGHT_SKIP_BROWSER_DOWNLOAD", "1")  # never download one
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=ARGS)
        try:
            yield b
        finally:
            b.close()


def _artefact_dir(tmp_path: Path) -> Path:
    d = Path(os.environ.get("U6D_TEST_ARTIFACTS", tmp_path / "artifacts"))
    d.mkdir(parents=True, exist_ok=True)
    return d


@pytest.mark.parametrize("live", ["sqlite"], indirect=True)
def test_browser_submit_and_see_ranked(live, procs, browser, bundle, tmp_path):
    import httpx

    url, tmp = live["url"], live["tmp"]
    procs.append(lb_helpers.start_worker(live["data"], live["db"], tmp / "bw.log",
                                         "--scorer", "lb_scorer:score"))
    # two entries by another team to be ranked against: one better, one worse
    rival = live["team"]("Rival Group")
    for noise, name in ((0.5, "RivalNet-precise"), (20.0, "RivalNet-coarse")):
        f = lb_helpers.results_csv(bundle, tmp / f"rival{noise}.csv", noise_mm=noise, seed=7)
        with open(f, "rb") as fh:
            r = httpx.post(f"{url}/api/v1/submissions", headers={
                "Authorization": f"Bearer {rival}"}, data={"split": "tiny", "method": name,
                "link": "https://example.org/rival"}, files={"file": (f.name, fh)}, timeout=60)
        assert r.status_code == 202, r.text

    token = live["team"]("Browser Lab")
    results = lb_helpers.results_csv(bundle, tmp / "browser.csv", noise_mm=6.0, seed=11)
    page = browser.new_page(viewport={"width": 1200, "height": 800})
    page.set_default_timeout(60_000)
    page.goto(f"{url}/login")
    page.fill("#token", token)
    page.click("#login")
    page.wait_for_url(f"{url}/me")
    assert "Browser Lab" in page.content()

    page.goto(f"{url}/submit?split=tiny")
    page.select_option("#split", "tiny")
    page.set_input_files("#file", str(results))
    page.fill("#method", "BrowserNet <v2>")
    page.fill("#description", "Submitted through the web form by a headless Chromium.")
    page.fill("#link", "https://example.org/browsernet")
    page.click("#submit")
    page.wait_for_url(f"{url}/submissions/*")
    sub_id = int(page.url.rstrip("/").rsplit("/", 1)[1])

    deadline = time.monotonic() + 90
    while page.text_content("#status").strip() != "scored":
        assert page.text_content("#status").strip() in ("queued", "scoring")
        assert time.monotonic() < deadline, "not scored in time"
        page.wait_for_timeout(500)
        page.reload()
    assert page.locator("#per-object tbody tr").count() == 2  # box and cylinder
    assert page.locator("img.chart").first.evaluate("i => i.naturalWidth") > 0

    # the rivals are scored too: then the split page ranks all three
    def rivals_scored():
        e = httpx.get(f"{url}/api/v1/splits/tiny/leaderboard").json()["entries"]
        return len([x for x in e if x["team"] in ("Rival Group", "Browser Lab")]) == 3

    lb_helpers.wait_for(rivals_scored, timeout=90, every=0.5, what="rivals scored")
    api = httpx.get(f"{url}/api/v1/submissions/{sub_id}").json()
    page.goto(f"{url}/splits/tiny")
    row = page.locator("#leaderboard tbody tr", has_text="BrowserNet <v2>")
    assert row.count() == 1
    cells = row.locator("td").all_text_contents()
    assert cells[0] == str(api["rank"]) and cells[2] == "Browser Lab"
    iadd = cells[3].split("[")[0]  # under it: its 95 % interval
    assert float(iadd) == pytest.approx(api["scores"]["iadd"], abs=0.01)
    methods = page.locator("#leaderboard tbody tr td:nth-child(2) a:first-child")
    order = [m for m in methods.all_text_contents() if "Net" in m]
    assert order.index("RivalNet-precise") < order.index("BrowserNet <v2>") < \
        order.index("RivalNet-coarse")
    # sort by a column header, then compare two entries from the page
    page.click("#leaderboard thead a:text('ADD-S')")
    page.wait_for_url("**sort=adds**")
    page.goto(f"{url}/splits/tiny")
    shot = _artefact_dir(tmp_path) / "leaderboard-split.png"
    page.screenshot(path=str(shot), full_page=True)
    assert shot.stat().st_size > 10_000
    if os.environ.get("U6D_DOCS_SCREENSHOT"):
        shutil.copyfile(shot, os.environ["U6D_DOCS_SCREENSHOT"])
    page.goto(f"{url}/submissions/{sub_id}")
    page.screenshot(path=str(_artefact_dir(tmp_path) / "leaderboard-submission.png"),
                    full_page=True)
    page.close()
