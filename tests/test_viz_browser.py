"""The HTML viewer in a real browser: Debian's headless Chromium driven by playwright (``make test`` installs
both: ``apt-get install chromium`` and the ``dev`` extra).  Playwright's own browser download is never
used; the page is opened from a file URL with the network off.

The test plays the trial, follows a robot by clicking it, reads the decision panel, jumps to a decision, and
checks that a rationale holding ``</script><script>`` and ``<img onerror>`` is shown as text and runs
nothing; it leaves a screenshot.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from llmforage.viz.decisions import trial_decisions
from llmforage.viz.html import write_viewer
from needs import need_file, need_module
from watch_data import HOSTILE, record_run

CHROMIUM = os.environ.get("LLMFORAGE_CHROMIUM") or shutil.which("chromium") or "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]


def _browser_or_skip():
    """playwright's driver and Debian's Chromium: a skip without them, a failure under CI (tests/needs.py)"""
    sync_api = need_module(
        "playwright.sync_api",
        "BROWSER TEST: the playwright package is missing (pip install -e '.[dev]'; make test does it)",
    )
    need_file(
        CHROMIUM,
        "BROWSER TEST: `make test` installs Debian's chromium with apt-get when it runs as root "
        "(or set LLMFORAGE_CHROMIUM to a Chromium binary)",
    )
    return sync_api.sync_playwright


def wait_until(page, expression: str, seconds: float) -> None:
    """Poll ``expression`` from outside the page: the viewer's CSP forbids the eval that playwright's
    ``wait_for_function`` runs inside it."""
    for _ in range(int(seconds * 10)):
        if page.evaluate(expression):
            return
        page.wait_for_timeout(100)
    raise AssertionError(f"{expression} still false after {seconds} s")


@pytest.fixture(scope="module")
def viewer(tmp_path_factory):
    folder = tmp_path_factory.mktemp("browser")
    traj, records, _, _ = record_run(folder)
    placed = trial_decisions(traj, 0, records)
    return write_viewer(traj, 0, folder / "viewer.html", decisions=placed), placed


def test_viewer_in_chromium_plays_follows_lists_decisions_and_shows_llm_text_as_text(viewer, tmp_path):
    sync_playwright = _browser_or_skip()
    path, placed = viewer
    problems, requests = [], []
    with sync_playwright() as driver:
        browser = driver.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:
            page = browser.new_page(viewport={"width": 1300, "height": 1000})
            page.on("pageerror", lambda exc: problems.append(f"page error: {exc}"))
            page.on("console", lambda msg: problems.append(msg.text) if msg.type == "error" else None)
            page.on("request", lambda request: requests.append(request.url))
            page.on("dialog", lambda dialog: problems.append(f"dialog: {dialog.message}"))
            page.goto(path.resolve().as_uri())
            assert page.evaluate("typeof globalThis.llmforageViewer") == "object", problems

            # play, let it advance, pause
            page.select_option("#speed", "120")
            page.click("#play")
            wait_until(page, "llmforageViewer.state().frame > 20", seconds=20)
            page.click("#play")
            state = page.evaluate("llmforageViewer.state()")
            assert not state["playing"] and state["frame"] > 20
            assert f"frame {state['frame'] + 1} /" in page.text_content("#info")

            # click a robot on the canvas: it is followed
            x, y = page.evaluate("llmforageViewer.robotPixel(2)")
            box = page.locator("#arena").bounding_box()
            page.mouse.click(box["x"] + x, box["y"] + y)
            assert page.evaluate("llmforageViewer.state().followed") == 2
            follow = page.text_content("#follow")
            assert follow.startswith("robot 2") and "state" in follow and "trip" in follow

            # the decision panel lists the decisions up to the current time
            t = page.evaluate("llmforageViewer.data.times[llmforageViewer.state().frame]")
            visible = page.locator("#decisions li:visible")
            assert visible.count() == sum(d.time <= t + 1e-9 for d in placed)
            assert f"decisions: {visible.count()} of {len(placed)}" in page.text_content("#decisions-title")

            # scrub to the end, then click the (newest) decision whose rationale is an injection attempt
            page.evaluate(
                "(() => { const s = document.getElementById('slider'); s.value = s.max;"
                " s.dispatchEvent(new Event('input')); })()"
            )
            assert page.locator("#decisions li:visible").count() == len(placed)
            hostile_rows = page.locator("#decisions li", has_text="</script><script>")
            assert hostile_rows.count() == sum(d.rationale == HOSTILE for d in placed) > 0
            hostile_rows.first.click()
            k = max(i for i, d in enumerate(placed) if d.rationale == HOSTILE)
            state = page.evaluate("llmforageViewer.state()")
            assert state["selected"] == k and state["followed"] == placed[k].robot
            assert page.evaluate(f"llmforageViewer.frameAt({placed[k].time})") == state["frame"]
            detail = page.text_content("#detail")
            assert HOSTILE in detail and "prompt fields" in detail and "robot_id: tb0_0" in detail
            assert "latency" in detail and "fallback" in detail

            # shown as text, executed nothing
            assert page.evaluate("window.__pwned") is None
            assert page.evaluate("document.images.length") == 0
            assert page.evaluate("document.scripts.length") == 2
            assert "&lt;/script&gt;&lt;script&gt;" in hostile_rows.first.inner_html()
            fallback_rows = page.locator("#decisions li", has_text="fallback: not_allowed")
            assert fallback_rows.count() == sum(d.fallback == "not_allowed" for d in placed) > 0

            shot = tmp_path / "viewer.png"
            page.screenshot(path=str(shot), full_page=True)
        finally:
            browser.close()
    assert not problems, problems
    assert requests and all(url.startswith("file://") for url in requests), requests
    with Image.open(shot) as img:
        assert img.size[0] >= 1300
        assert np.asarray(img.convert("RGB")).std() > 10  # a picture, not a blank page
    keep = os.environ.get("LLMFORAGE_SCREENSHOT_DIR")
    if keep:
        Path(keep).mkdir(parents=True, exist_ok=True)
        shutil.copy(shot, Path(keep) / "viewer_browser_test.png")
