"""Overlay refresh rate: how often the studio puts a fresh 20k-point state-marginal cloud on the scene while a run
trains. Goal: >= 5 Hz.

A real point-mass run trains in its own process (the CPU load of the 2-core target machine). A second, fake run
rewrites its 20k-point snapshot every 50 ms, faster than the studio's 10 Hz poll, so the studio's own pipeline
(stat, load, project, send) is what limits the rate. Measured on the server (overlay updates sent) and, with a
Chromium page connected, in the browser (websocket frames big enough to carry the cloud).

    python benchmarks/studio_overlay_rate.py                 # about 40 s
    python benchmarks/studio_overlay_rate.py --no-browser    # server side only
    python benchmarks/studio_overlay_rate.py --smoke --json  # seconds of measuring: checks that it runs
"""

from __future__ import annotations

import argparse
import json
import os
import threading
import time

import numpy as np
from studio_common import browser_page, studio_with_training

from smm_studio.fmax.presets import preset_config
from smm_studio.runs.store import create_run
from smm_studio.targets import make_scripted

POINTS = 20_000
WRITE_EVERY_S = 0.05


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--no-browser", action="store_true")
    parser.add_argument("--smoke", action="store_true", help="2 s of measuring: only checks that it runs")
    parser.add_argument("--json", action="store_true", help="print the figures as one JSON object (last line)")
    args = parser.parse_args()
    if args.smoke:
        args.seconds = 2.0
    if args.seconds <= 0:
        parser.error(f"--seconds must be > 0, got {args.seconds}")

    with studio_with_training(minutes=2.0) as app:
        fake = create_run(app.store, preset_config("fast", "point-mass", minutes=1.0).to_json(),
                          make_scripted("infinity"), run_id="bench-overlay")
        fake.write_status("running", pid=os.getpid(), env_steps=0)
        stop = threading.Event()

        def write_snapshots() -> None:
            rng = np.random.default_rng(0)
            step = 0
            while not stop.is_set():
                step += 1
                fake.save_marginal(step, rng.normal(scale=10.0, size=(POINTS, 2)), rng.normal(size=(8, 120, 2)),
                                   keep_snapshot=False)
                stop.wait(WRITE_EVERY_S)

        writer = threading.Thread(target=write_snapshots, daemon=True)
        writer.start()
        app.monitor.set_shown(fake.run_id, True)
        big_frames: list[float] = []

        def measure(page=None) -> tuple[float, float | None]:
            # Playwright's sync API delivers events only inside its own calls: wait with it, not time.sleep.
            wait = page.wait_for_timeout if page is not None else (lambda ms: time.sleep(ms / 1000))
            wait(2000)  # settle
            n0, t0, b0 = app.monitor.overlay_updates, time.monotonic(), len(big_frames)
            wait(args.seconds * 1000)
            dt = time.monotonic() - t0
            server_hz = (app.monitor.overlay_updates - n0) / dt
            browser_hz = (len(big_frames) - b0) / dt if page is not None else None
            return server_hz, browser_hz

        try:
            if args.no_browser:
                server_hz, browser_hz = measure()
            else:
                url = f"http://127.0.0.1:{app.server.get_port()}"
                def count_cloud_frames(page) -> None:
                    # A 20k float32 cloud is 240 kB; nothing else the studio sends here is that big.
                    page.on("websocket", lambda ws: ws.on(
                        "framereceived",
                        lambda payload: big_frames.append(time.monotonic()) if len(payload) > 200_000 else None))

                with browser_page(url, count_cloud_frames) as page:
                    server_hz, browser_hz = measure(page)
        finally:
            stop.set()
            writer.join()
        trainer_state = app.store.run(app.store.runs()[0].run_id).status().get("state")

    print(f"overlay refresh with a {POINTS}-point cloud while a run trains ({trainer_state}):")
    print(f"  server: {server_hz:.1f} updates/s sent")
    if browser_hz is not None:
        print(f"  browser: {browser_hz:.1f} cloud frames/s received")
    print(f"  goal >= 5 Hz: {'met' if min(h for h in (server_hz, browser_hz) if h is not None) >= 5 else 'NOT met'}")
    if args.json:
        print(json.dumps({"points": POINTS, "seconds": args.seconds, "trainer_state": trainer_state,
                          "server_hz": round(server_hz, 2),
                          "browser_hz": None if browser_hz is None else round(browser_hz, 2)}))


if __name__ == "__main__":
    main()
