"""Click-to-feedback latency in the browser while a run trains. Goal: < 100 ms at the 95th percentile.

Chromium (software WebGL) clicks the drawing plane; each click adds a curve control point on the server, which
sends the new point, the redrawn curve, the re-sampled preview cloud and the stroke's description in one batch.
Measured in the page: from the pointerdown to the DOM showing the new point count (the same message batch that
carries the 3-D feedback). A real point-mass run trains in its own process meanwhile.

Also reported: the page's animation frames over the clicks and the CPU time of Chromium's GPU process per frame
(SwiftShader rasterises the WebGL scene and composites the page there). Viser applies a batch that touches the scene
at the next frame, so a click's feedback waits for the frame in flight. Viser's adaptive resolution steps the canvas
down under load; each step reallocates the canvas (main-thread stalls of 150-350 ms were traced): steps are counted.

    python benchmarks/studio_click_latency.py              # about 60 s
    python benchmarks/studio_click_latency.py --clicks 10  # shorter
    python benchmarks/studio_click_latency.py --smoke --json  # 3 clicks: checks that it runs
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from pathlib import Path

from studio_common import browser_page, percentile, studio_with_training

WATCH = """() => {
  window.__t0 = 0; window.__expect = null; window.__latency = []; window.__shown = [];
  window.__down = [];
  document.addEventListener('pointerdown', () => {
    window.__t0 = performance.now(); window.__down.push(Date.now());
  }, true);
  new MutationObserver(() => {
    if (window.__expect !== null && document.body.textContent.includes(window.__expect)) {
      window.__latency.push(performance.now() - window.__t0);
      window.__shown.push(Date.now());
      window.__expect = null;
    }
  }).observe(document.body, {subtree: true, childList: true, characterData: true});
}"""


# Counts the page's animation frames (three.js renders in them) and viser's adaptive-resolution steps.
FRAMES = """(() => {
  window.__frames = []; window.__dpr_steps = 0;
  const raf = window.requestAnimationFrame.bind(window);
  window.requestAnimationFrame = (cb) => raf((ts) => { window.__frames.push(performance.now()); cb(ts); });
  const log = console.log.bind(console);
  console.log = (...a) => { if (String(a[0]).startsWith('[Performance] Setting DPR')) window.__dpr_steps++; log(...a); };
})();"""


def _gpu_process_cpu_ms() -> float | None:
    """CPU time so far of this process's Chromium GPU process (a descendant of ours), or None when not found."""
    children: dict[int, list[int]] = {}
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            parent = int((proc / "stat").read_text().rsplit(")", 1)[1].split()[1])
        except (OSError, ValueError, IndexError):
            continue
        children.setdefault(parent, []).append(int(proc.name))
    todo, total, found = [os.getpid()], 0.0, False
    while todo:
        pid = todo.pop()
        todo += children.get(pid, [])
        try:
            if b"--type=gpu-process" in Path(f"/proc/{pid}/cmdline").read_bytes():
                fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
                total += 1000 * (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
                found = True
        except OSError:
            continue
    return total if found else None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--clicks", type=int, default=30)
    parser.add_argument("--smoke", action="store_true", help="3 clicks: only checks that it runs")
    parser.add_argument("--json", action="store_true", help="print the figures as one JSON object (last line)")
    args = parser.parse_args()
    if args.smoke:
        args.clicks = 3
    # A grid over the drawing plane as the default camera frames it, spaced wider than the handle pick radius.
    grid = [(300 + 100 * i, 300 + 80 * j) for j in range(5) for i in range(6)]
    if not 1 <= args.clicks <= len(grid):
        parser.error(f"--clicks must be 1-{len(grid)}, got {args.clicks}")
    with studio_with_training(minutes=3.0) as app:
        # Wall-clock stamps on both sides (one machine, one clock) split the latency into its legs.
        arrived: list[float] = []
        handled: list[float] = []
        handle_ray = app.scene.handle_ray

        def timed_handle_ray(*args) -> None:
            arrived.append(time.time())
            handle_ray(*args)
            handled.append(time.time())

        app.scene.handle_ray = timed_handle_ray
        with browser_page(f"http://127.0.0.1:{app.server.get_port()}",
                          before_goto=lambda p: p.add_init_script(FRAMES)) as page:
            page.evaluate(WATCH)
            page.evaluate("() => { window.__frames = []; window.__dpr_steps = 0; }")
            gpu_start, t_start = _gpu_process_cpu_ms(), time.monotonic()
            for k, (x, y) in enumerate(grid[: args.clicks]):
                page.evaluate(f"() => {{ window.__expect = '{k + 1} points, open'; }}")
                page.mouse.click(x, y)
                page.wait_for_function("() => window.__expect === null", timeout=20_000)
                page.wait_for_timeout(150)  # let the scene settle between clicks, as a person would
            seconds = time.monotonic() - t_start
            gpu_end = _gpu_process_cpu_ms()
            frames, dpr_steps = page.evaluate("() => window.__frames"), page.evaluate("() => window.__dpr_steps")
            latency = page.evaluate("() => window.__latency")
            down, shown = page.evaluate("() => window.__down"), page.evaluate("() => window.__shown")
        state = app.store.runs()[0].status().get("state")
    legs = {
        "browser -> server": [1000 * a - d for d, a in zip(down, arrived)],
        "server handling": [1000 * (h - a) for a, h in zip(arrived, handled)],
        "server -> page shows it": [s - 1000 * h for h, s in zip(handled, shown)],
    }
    p95 = percentile(latency, 95)
    print(f"click-to-feedback latency over {len(latency)} clicks while a run trains ({state}):")
    print(f"  median {statistics.median(latency):.0f} ms, p95 {p95:.0f} ms, max {max(latency):.0f} ms")
    for name, values in legs.items():
        print(f"    {name}: median {statistics.median(values):.0f} ms, p95 {percentile(values, 95):.0f} ms")
    gaps = [b - a for a, b in zip(frames, frames[1:])]
    line = f"  page frames: {len(frames) / seconds:.1f}/s"
    if gaps:
        line += f", interval median {statistics.median(gaps):.0f} ms, p95 {percentile(gaps, 95):.0f} ms"
    if gpu_start is not None and gpu_end is not None and frames:
        line += f"; GPU-process CPU {(gpu_end - gpu_start) / len(frames):.0f} ms per frame"
    print(line + f"; adaptive-resolution steps: {dpr_steps}")
    print(f"  goal p95 < 100 ms: {'met' if p95 < 100 else 'NOT met'}")
    if args.json:
        print(json.dumps({"clicks": len(latency), "trainer_state": state,
                          "median_ms": round(statistics.median(latency), 1), "p95_ms": round(p95, 1),
                          "frames_per_s": round(len(frames) / seconds, 2), "dpr_steps": dpr_steps}))


if __name__ == "__main__":
    main()
