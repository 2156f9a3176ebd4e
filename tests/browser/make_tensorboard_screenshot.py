"""docs/screenshots/tensorboard.png: TensorBoard's scalars for a run store, as `tensorboard --logdir RUNS` shows them.

    python tests/browser/make_tensorboard_screenshot.py RUNS_DIR

Starts TensorBoard on a free loopback port, opens it in Debian's Chromium (the launch arguments of the browser
test), waits for the precision chart and saves the page.
"""

from __future__ import annotations

import argparse
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

from playwright.sync_api import sync_playwright
from test_e2e import ARGS, CHROMIUM

from smm_studio import REPO_ROOT

OUT = REPO_ROOT / "docs" / "screenshots" / "tensorboard.png"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs_dir", type=Path)
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args()
    port = free_port()
    board = subprocess.Popen([sys.executable, "-m", "tensorboard.main", "--logdir", str(args.runs_dir),
                              "--host", "127.0.0.1", "--port", str(port)],
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    url = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 120
        while True:
            try:
                urllib.request.urlopen(url, timeout=5)
                break
            except OSError:
                if time.monotonic() > deadline or board.poll() is not None:
                    raise SystemExit("TensorBoard did not start")
                time.sleep(0.5)
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=str(CHROMIUM), args=ARGS)
            try:
                page = browser.new_page(viewport={"width": 1400, "height": 900})
                page.goto(f"{url}/?tagFilter=precision%7Crecall%7Cchamfer#timeseries")
                page.get_by_text("precision", exact=True).first.wait_for(timeout=120_000)
                page.locator("canvas, svg.line-chart, .line-chart").first.wait_for(timeout=120_000)
                time.sleep(5)  # let the charts draw their lines
                args.out.parent.mkdir(parents=True, exist_ok=True)
                page.screenshot(path=str(args.out))
            finally:
                browser.close()
    finally:
        board.terminate()
        board.wait(timeout=30)
    print(args.out)


if __name__ == "__main__":
    main()
