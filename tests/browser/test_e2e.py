"""Real browser end to end: Debian Chromium (software WebGL) drives the studio through Playwright.

Open the page, wait for the 3-D canvas, click the drawing plane four times, use the curve as the target, start a
short run and see the policy's state-marginal overlay appear. Screenshots go to artifacts/ (git-ignored).
Assertions are about function (callbacks fired, points recorded, pixels drawn), never latency.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
import viser

from smm_studio import REPO_ROOT
from smm_studio.runs.store import pid_alive
from smm_studio.studio import build_app

CHROMIUM = Path("/usr/bin/chromium")
ARGS = ["--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--no-sandbox", "--disable-background-networking",
        "--disable-component-update", "--disable-sync", "--no-first-run"]
ARTIFACTS = REPO_ROOT / "artifacts"
CLICKS = [(-200, 0), (-60, -120), (100, 0), (-60, 120)]  # offsets from a point left of the canvas centre

pytestmark = [
    pytest.mark.browser,
    pytest.mark.skipif(not CHROMIUM.exists(), reason="needs Debian chromium at /usr/bin/chromium"),
]


def assert_not_blank(path: Path) -> None:
    from PIL import Image

    with Image.open(path) as image:
        pixels = np.asarray(image.convert("L"), float)
    assert pixels.std() > 5.0, f"{path} looks blank"


@pytest.fixture
def studio(tmp_path):
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    app = build_app(server, tmp_path / "runs", tmp_path / "targets")
    yield app
    app.runs.terminate_all()  # never leave a trainer behind
    app.close()
    server.stop()


@pytest.mark.slow
def test_draw_a_curve_train_on_it_and_see_the_overlay(studio, wait_for):
    from playwright.sync_api import sync_playwright

    ARTIFACTS.mkdir(exist_ok=True)
    studio.runs.minutes.value = 0.5  # short: the test stops the run once the overlay shows
    url = f"http://127.0.0.1:{studio.server.get_port()}"
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=str(CHROMIUM), args=ARGS)
        try:
            page = browser.new_page(viewport={"width": 1280, "height": 800})
            page.goto(url)
            page.wait_for_selector("canvas", timeout=60_000)
            wait_for(lambda: studio.server.get_clients(), 60, "the page to connect")
            page.get_by_text("Use as target").wait_for(timeout=60_000)
            time.sleep(3)  # software WebGL draws its first frames
            page.screenshot(path=ARTIFACTS / "e2e_default.png")
            assert_not_blank(ARTIFACTS / "e2e_default.png")

            box = page.locator("canvas").first.bounding_box()
            cx, cy = box["x"] + box["width"] * 0.4, box["y"] + box["height"] / 2
            for i, (dx, dy) in enumerate(CLICKS):
                page.mouse.click(cx + dx, cy + dy)
                wait_for(lambda: studio.sketch.spec.strokes and len(studio.sketch.spec.strokes[0].points) > i,
                         30, f"control point {i + 1} to be recorded")
            points = np.array(studio.sketch.spec.strokes[0].points)
            assert len(points) == 4 and np.allclose(points[:, 2], 0.0)  # on the horizontal plane
            assert len(np.unique(points[:, :2].round(3), axis=0)) == 4

            page.get_by_role("button", name="Use as target").click()
            wait_for(lambda: studio.target.name == "sketch", 30, "the sketch to become the target")
            page.screenshot(path=ARTIFACTS / "e2e_drawn_target.png")

            # A second tab sees the same state.
            other = browser.new_page(viewport={"width": 1280, "height": 800})
            other.goto(url)
            other.get_by_text("curve c1").first.wait_for(timeout=60_000)
            other.close()

            page.get_by_role("tab", name="Runs").click()
            page.get_by_role("button", name="Start run").click()
            wait_for(lambda: studio.store.runs(), 30, "the run folder")
            run_id = studio.store.runs()[0].run_id
            wait_for(lambda: studio.monitor.overlay_updates > 0, 180, "the policy overlay")
            assert run_id in studio.monitor.overlays
            time.sleep(1)
            page.screenshot(path=ARTIFACTS / "e2e_overlay.png")
            assert_not_blank(ARTIFACTS / "e2e_overlay.png")
            page.get_by_text(run_id).first.wait_for(timeout=30_000)  # listed in the Runs tab
        finally:
            browser.close()
    run = studio.store.run(run_id)
    studio.runs.stop(None, run_id)
    wait_for(lambda: not pid_alive(run.status().get("pid")), 60, "the trainer to stop")
