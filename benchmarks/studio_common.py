"""Shared set-up of the studio benchmarks: a studio on a local port, a real training run, a Chromium page."""

from __future__ import annotations

import contextlib
import tempfile
import time
from pathlib import Path
from typing import TYPE_CHECKING, Iterator

if TYPE_CHECKING:
    from smm_studio.studio import StudioApp

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--no-sandbox",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync", "--no-first-run"]


@contextlib.contextmanager
def studio_with_training(minutes: float) -> Iterator[StudioApp]:
    """A studio in a temp folder with one real point-mass run training in its own process (stopped at the end).
    viser and the studio (torch) are imported here, not at the top, so a script refuses bad arguments at once."""
    import viser

    from smm_studio.studio import build_app

    with tempfile.TemporaryDirectory() as tmp:
        server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
        app = build_app(server, Path(tmp) / "runs", Path(tmp) / "targets")
        app.runs.minutes.value = minutes
        run = app.runs.start(None)
        assert run is not None, app.notifications
        deadline = time.monotonic() + 60
        while run.status().get("state") != "running" and time.monotonic() < deadline:
            time.sleep(0.2)
        try:
            yield app
        finally:
            app.runs.terminate_all()
            app.close()
            server.stop()


@contextlib.contextmanager
def browser_page(url: str, before_goto=None) -> Iterator:
    """A Chromium page (software WebGL) on `url`, its canvas drawn; `before_goto(page)` can hook events first."""
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:
            page = browser.new_page(viewport={"width": 1280, "height": 800})
            if before_goto is not None:
                before_goto(page)
            page.goto(url)
            page.wait_for_selector("canvas", timeout=60_000)
            page.get_by_text("Use as target").wait_for(timeout=60_000)
            time.sleep(3)
            yield page
        finally:
            browser.close()


def percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(round(q / 100 * (len(ordered) - 1))))]
