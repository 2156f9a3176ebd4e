"""The studio's 1 Hz run-list refresh with hundreds of runs in the store: server time per tick (goal < 50 ms at 500).

Builds a run store of N run folders (config, status and 20 metrics rows each; a few "running" under this process's
pid, two of them gaining a metrics row every tick as training runs would), builds the studio on it (no browser), then
times `MonitorPanel.poll(full=True)`: reading every run's summary, updating the run list's rows, the focused run's
curves and the comparison table. Also times reading every summary from scratch (what each tick did before the
store cached summaries by file stamps).

    python benchmarks/studio_run_list.py [--runs 500] [--ticks 30] [--json]
    python benchmarks/studio_run_list.py --smoke
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import time
from pathlib import Path


def make_store(root: Path, n: int) -> list[Path]:
    from smm_studio.fmax.presets import preset_config
    from smm_studio.runs import Run

    config = preset_config("fast", "point-mass", target_name="infinity", minutes=3.0).to_json()
    running = []
    for i in range(n):
        run = Run(root / f"run-{i:04d}")
        run.path.mkdir(parents=True)
        run.write_config(config | {"seed": i})
        rows = [{"env_steps": 9600 * (k + 1), "wall_s": 3.0 * (k + 1), "precision": 0.5, "recall": 0.6,
                 "chamfer": 1.0, "kl_policy_target": 1.0, "kl_target_policy": 1.0, "mean_reward": 0.1}
                for k in range(20)]
        run.metrics_path.write_text("".join(json.dumps(r) + "\n" for r in rows))
        live = i % 50 == 0
        run.write_status("running" if live else "finished", pid=os.getpid() if live else 1, env_steps=192000,
                         wall_s=60.0, best={"env_steps": 96000, "precision": 0.9, "recall": 0.8})
        if live:
            running.append(run.path)
    return running


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--runs", type=int, default=500)
    parser.add_argument("--ticks", type=int, default=30)
    parser.add_argument("--smoke", action="store_true", help="50 runs, 3 ticks: checks that it runs")
    parser.add_argument("--json", action="store_true", help="print the figures as one JSON object (last line)")
    args = parser.parse_args()
    n, ticks = (50, 3) if args.smoke else (args.runs, args.ticks)

    import viser

    from smm_studio.runs import Run, RunStore
    from smm_studio.studio import build_app

    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "runs"
        running = make_store(root, n)
        server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
        app = build_app(server, root, Path(tmp) / "targets")
        app.monitor.close()  # ticks are driven here
        try:
            start = time.perf_counter()
            app.monitor.poll(full=True)
            first_ms = 1000 * (time.perf_counter() - start)
            tick_ms, scratch_ms = [], []
            for t in range(ticks):
                for path in running[:2]:  # two runs training: a new evaluation each tick
                    Run(path).append_metrics({"env_steps": 192000 + 9600 * (t + 1), "wall_s": 61.0 + t,
                                              "precision": 0.7, "recall": 0.7})
                start = time.perf_counter()
                app.monitor.poll(full=True)
                tick_ms.append(1000 * (time.perf_counter() - start))
                start = time.perf_counter()
                RunStore(root).summaries()
                scratch_ms.append(1000 * (time.perf_counter() - start))
            assert len(app.runs.rows) == n
        finally:
            app.close()
            server.stop()
    figures = {"runs": n, "ticks": ticks, "first_tick_ms": round(first_ms, 1),
               "tick_median_ms": round(statistics.median(tick_ms), 2), "tick_max_ms": round(max(tick_ms), 2),
               "uncached_summaries_median_ms": round(statistics.median(scratch_ms), 2)}
    print(f"{n} runs: 1 Hz run-list tick {figures['tick_median_ms']:.1f} ms median, {figures['tick_max_ms']:.1f} ms "
          f"max over {ticks} ticks (goal < 50 ms); the first tick, building every row: {first_ms:.0f} ms; reading "
          f"every summary from scratch: {figures['uncached_summaries_median_ms']:.1f} ms")
    if args.json:
        print(json.dumps(figures))


if __name__ == "__main__":
    main()
