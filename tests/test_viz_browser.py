"""The HTML viewer in a real browser: Debian's headless Chromium driven by playwright (``make test`` installs
both: ``apt-get install chromium`` and the ``dev`` extra).  Playwright's own browser download is never
used; the page is opened from a file URL with the network off.

The test plays the trial, follows a robot by clicking it, reads the decision panel, jumps to a decision, and
checks that a rationale holding ``</script><script>`` and ``<img onerror>`` is shown as text and runs
nothing; it leaves a screenshot.  A trial of four dynamic depots (docs/mpfa.md, "Dynamic depots") is
scrubbed through: the canvas is red at every depot where the trajectory has it in that frame, and its track
is drawn from where it started.
"""

from __future__ import annotations

import contextlib
import os
import shutil
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from llmforage.viz.decisions import trial_decisions
from llmforage.viz.html import write_viewer
from needs import need_file, need_module
from nests_data import record_four_depots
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


@contextlib.contextmanager
def chromium_page(path: Path, shot: Path, kept_as: str):
    """The viewer at ``path`` in headless Chromium.  On leaving, a full-page screenshot goes to ``shot``
    (and to ``LLMFORAGE_SCREENSHOT_DIR`` as ``kept_as`` when that is set), and the page must have shown
    no error or dialog and requested nothing beyond its own file."""
    sync_playwright = _browser_or_skip()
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
            yield page
            page.screenshot(path=str(shot), full_page=True)
        finally:
            browser.close()
    assert not problems, problems
    assert requests and all(url.startswith("file://") for url in requests), requests
    keep = os.environ.get("LLMFORAGE_SCREENSHOT_DIR")
    if keep:
        Path(keep).mkdir(parents=True, exist_ok=True)
        shutil.copy(shot, Path(keep) / kept_as)


def scrub(page, frame: int) -> None:
    page.evaluate(
        f"(() => {{ const s = document.getElementById('slider'); s.value = '{frame}';"
        " s.dispatchEvent(new Event('input')); })()"
    )


@pytest.fixture(scope="module")
def viewer(tmp_path_factory):
    folder = tmp_path_factory.mktemp("browser")
    traj, records, _, _ = record_run(folder)
    placed = trial_decisions(traj, 0, records)
    return write_viewer(traj, 0, folder / "viewer.html", decisions=placed), placed


def test_viewer_in_chromium_plays_follows_lists_decisions_and_shows_llm_text_as_text(viewer, tmp_path):
    path, placed = viewer
    shot = tmp_path / "viewer.png"
    with chromium_page(path, shot, "viewer_browser_test.png") as page:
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
        scrub(page, page.evaluate("llmforageViewer.data.frames") - 1)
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

    with Image.open(shot) as img:
        assert img.size[0] >= 1300
        assert np.asarray(img.convert("RGB")).std() > 10  # a picture, not a blank page


#: The canvas's pixel (r, g, b) at canvas coordinates (x, y), read in the page.
PIXEL = (
    "([x, y]) => Array.from(document.getElementById('arena').getContext('2d')"
    ".getImageData(Math.round(x), Math.round(y), 1, 1).data).slice(0, 3)"
)


def _near(page, pixel, radius: int, test) -> float:
    """The fraction of pixels within ``radius`` canvas pixels of ``pixel`` for which ``test(rgb)`` holds."""
    hits = total = 0
    for dx in range(-radius, radius + 1):
        for dy in range(-radius, radius + 1):
            if dx * dx + dy * dy <= radius * radius:
                total += 1
                hits += bool(test(page.evaluate(PIXEL, [pixel[0] + dx, pixel[1] + dy])))
    return hits / total


def nest_red(rgb) -> bool:
    return rgb[0] > 180 and rgb[1] < 80 and rgb[2] < 80


def track_red(rgb) -> bool:
    """The depot track's dark red over the floor: neither the nest's red nor the arrival ring's pink."""
    return rgb[0] < 190 and rgb[0] > rgb[1] + 40 and rgb[0] > rgb[2] + 40


def test_viewer_in_chromium_draws_every_depot_where_it_is_and_its_track(tmp_path):
    traj = record_four_depots()
    path = write_viewer(traj, 0, tmp_path / "depots.html")
    track = traj.nest_positions(0)
    with chromium_page(path, tmp_path / "depots.png", "viewer_depots_browser_test.png") as page:
        legend = page.text_content("#legend")
        assert "nest (its number)" in legend and "arrival zone" in legend and "depot track" in legend
        scale = page.evaluate("document.getElementById('arena').width") / (traj.arena_size[0] * 1.06)
        disk = max(1, int(0.7 * traj.nest_radius * scale))
        last = page.evaluate("llmforageViewer.data.frames") - 1
        for frame in (0, last // 2, last):
            scrub(page, frame)
            assert page.evaluate("llmforageViewer.state().frame") == frame
            drawn = np.array(page.evaluate(f"llmforageViewer.nestsAt({frame})"), dtype=float) / 1000
            np.testing.assert_allclose(drawn, track[frame], atol=6e-4)
            robots = traj.poses[frame, 0, :, :2]
            for k in range(4):
                centre = page.evaluate(f"llmforageViewer.nestPixel({k})")
                red = _near(page, centre, disk, nest_red)
                # robots are drawn over the nests: one standing on a depot hides part of it
                covered = np.hypot(*(robots - track[frame, k]).T).min() < traj.nest_radius + traj.robot_radius
                assert red > (0.1 if covered else 0.5), (frame, k, red, covered)
        # at the end every depot's track leads back to where it started
        for k in range(4):
            start = page.evaluate(f"llmforageViewer.nestPixel({k}, 0)")
            assert _near(page, start, 2, track_red) > 0, k
