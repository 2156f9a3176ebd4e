"""Regenerate docs/screenshots/: the default page, a drawn target, a run converging on it (about 3 minutes).

    python tests/browser/make_screenshots.py [--minutes 2]

Drives the real studio in Debian Chromium like a person: clicks a closed curve onto the drawing plane (points
placed by projecting scene positions through the browser's camera), uses it as the target, trains, and watches.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import viser
import viser.transforms as tf
from playwright.sync_api import sync_playwright

from smm_studio import REPO_ROOT
from smm_studio.studio import build_app

ARGS = ["--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--no-sandbox", "--disable-background-networking",
        "--disable-component-update", "--disable-sync", "--no-first-run"]
OUT = REPO_ROOT / "docs" / "screenshots"
WIDTH, HEIGHT = 1280, 800
# A closed loop through the start state at the origin: a rounded pentagon the point-mass can trace.
LOOP = [(0.0, 0.0), (14.0, 8.0), (10.0, 20.0), (-10.0, 20.0), (-14.0, 8.0)]


def to_pixel(camera: viser.CameraHandle, point: np.ndarray) -> tuple[float, float]:
    """Project a scene point through the client's camera (OpenCV convention: +z forward, vertical fov)."""
    p = tf.SO3(np.asarray(camera.wxyz)).inverse() @ (np.asarray(point) - np.asarray(camera.position))
    f = (HEIGHT / 2) / np.tan(camera.fov / 2)
    return WIDTH / 2 + f * p[0] / p[2], HEIGHT / 2 + f * p[1] / p[2]


def close_toasts(page) -> None:
    for button in page.locator(".mantine-Notification-closeButton").all():
        try:
            button.click(timeout=2000)
        except Exception:  # a toast that closed by itself
            pass


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=2.0)
    args = parser.parse_args()
    OUT.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
        app = build_app(server, Path(tmp) / "runs", Path(tmp) / "targets")
        try:
            with sync_playwright() as p:
                browser = p.chromium.launch(executable_path="/usr/bin/chromium", args=ARGS)
                page = browser.new_page(viewport={"width": WIDTH, "height": HEIGHT})
                page.goto(f"http://127.0.0.1:{server.get_port()}")
                page.get_by_text("Use as target").wait_for(timeout=60_000)
                page.wait_for_timeout(6000)
                close_toasts(page)
                page.wait_for_timeout(1000)
                page.screenshot(path=OUT / "default-page.png")

                camera = next(iter(server.get_clients().values())).camera
                for k, (x, y) in enumerate(LOOP):
                    page.mouse.click(*to_pixel(camera, np.array([x, y, 0.0])))
                    deadline = time.monotonic() + 30
                    while not (app.sketch.spec.strokes and len(app.sketch.spec.strokes[0].points) > k):
                        assert time.monotonic() < deadline, f"click {k} was not recorded"
                        page.wait_for_timeout(100)
                app.sketch.closed.value = True  # the selected curve closes its loop
                page.get_by_role("button", name="Use as target").click()
                page.wait_for_timeout(3000)
                close_toasts(page)
                page.screenshot(path=OUT / "drawn-target.png")

                app.runs.minutes.value = args.minutes
                page.get_by_role("tab", name="Runs").click()
                page.get_by_role("button", name="Start run").click()
                page.wait_for_timeout(2000)
                page.get_by_role("tab", name="Monitor").click()
                run = app.store.runs()[0]
                deadline = time.monotonic() + args.minutes * 60 + 120
                while run.status().get("state") not in ("finished", "failed") and time.monotonic() < deadline:
                    page.wait_for_timeout(2000)
                page.wait_for_timeout(3000)
                close_toasts(page)
                page.screenshot(path=OUT / "run-converging.png")
                print("last metrics:", run.metrics()[-1] if run.metrics() else None)
                browser.close()
        finally:
            app.runs.terminate_all()
            app.close()
            server.stop()
    print(f"wrote {', '.join(p.name for p in sorted(OUT.glob('*.png')))} to {OUT}")


if __name__ == "__main__":
    main()
