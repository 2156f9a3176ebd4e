"""Click-to-feedback latency in the browser while a run trains. Goal: < 100 ms at the 95th percentile.

Chromium (software WebGL) clicks the drawing plane; each click adds a curve control point on the server, which
sends the new point, the redrawn curve, the re-sampled preview cloud and the stroke's description in one batch.
Measured in the page: from the pointerdown to the DOM showing the new point count (the same message batch that
carries the 3-D feedback). A real point-mass run trains in its own process meanwhile.

    python benchmarks/studio_click_latency.py              # about 60 s
    python benchmarks/studio_click_latency.py --clicks 10  # shorter
"""

from __future__ import annotations

import argparse
import statistics

from studio_common import browser_page, percentile, studio_with_training

WATCH = """() => {
  window.__t0 = 0; window.__expect = null; window.__latency = [];
  document.addEventListener('pointerdown', () => { window.__t0 = performance.now(); }, true);
  new MutationObserver(() => {
    if (window.__expect !== null && document.body.textContent.includes(window.__expect)) {
      window.__latency.push(performance.now() - window.__t0);
      window.__expect = null;
    }
  }).observe(document.body, {subtree: true, childList: true, characterData: true});
}"""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--clicks", type=int, default=30)
    args = parser.parse_args()
    # A grid over the drawing plane as the default camera frames it, spaced wider than the handle pick radius.
    grid = [(300 + 100 * i, 300 + 80 * j) for j in range(5) for i in range(6)]
    with studio_with_training(minutes=3.0) as app:
        with browser_page(f"http://127.0.0.1:{app.server.get_port()}") as page:
            page.evaluate(WATCH)
            for k, (x, y) in enumerate(grid[: args.clicks]):
                page.evaluate(f"() => {{ window.__expect = '{k + 1} points, open'; }}")
                page.mouse.click(x, y)
                page.wait_for_function("() => window.__expect === null", timeout=20_000)
                page.wait_for_timeout(150)  # let the scene settle between clicks, as a person would
            latency = page.evaluate("() => window.__latency")
        state = app.store.runs()[0].status().get("state")
    p95 = percentile(latency, 95)
    print(f"click-to-feedback latency over {len(latency)} clicks while a run trains ({state}):")
    print(f"  median {statistics.median(latency):.0f} ms, p95 {p95:.0f} ms, max {max(latency):.0f} ms")
    print(f"  goal p95 < 100 ms: {'met' if p95 < 100 else 'NOT met'}")


if __name__ == "__main__":
    main()
