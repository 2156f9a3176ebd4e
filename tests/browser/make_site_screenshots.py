"""docs/screenshots/site-*.png: two pages of the documentation site (Getting started, a Results page) in Chromium.

    python tests/browser/make_site_screenshots.py

Builds the site with `mkdocs build --strict` into a temporary folder, serves it on a free loopback port, opens each
page in Debian's Chromium (the launch arguments of the browser test) and saves the first screen of it.
"""

from __future__ import annotations

import argparse
import functools
import http.server
import subprocess
import sys
import tempfile
import threading
from pathlib import Path

from playwright.sync_api import sync_playwright
from test_e2e import ARGS, CHROMIUM

from smm_studio import REPO_ROOT

OUT = REPO_ROOT / "docs" / "screenshots"
PAGES = {"site-getting-started.png": "getting-started/", "site-results-fetch-push.png": "results/fetch-push/"}
WIDTH, HEIGHT = 1280, 900


class QuietHandler(http.server.SimpleHTTPRequestHandler):
    def log_message(self, format, *args):  # one line per request is noise here
        pass


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        site = Path(tmp) / "site"
        subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--quiet", "--site-dir", str(site)],
                       cwd=REPO_ROOT, check=True)
        handler = functools.partial(QuietHandler, directory=str(site))
        server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
        threading.Thread(target=server.serve_forever, daemon=True).start()
        url = f"http://127.0.0.1:{server.server_address[1]}/"
        try:
            with sync_playwright() as p:
                browser = p.chromium.launch(executable_path=str(CHROMIUM), args=ARGS)
                page = browser.new_page(viewport={"width": WIDTH, "height": HEIGHT})
                for name, path in PAGES.items():
                    page.goto(url + path)
                    page.wait_for_load_state("networkidle")
                    page.screenshot(path=args.out / name)
                    print(f"wrote {args.out / name}")
                browser.close()
        finally:
            server.shutdown()


if __name__ == "__main__":
    main()
