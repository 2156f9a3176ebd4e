"""Wall-clock time until a point-mass run first matches its target: precision and recall >= 0.9 at radius 1.0.

For each target (infinity, spiral) and seed, one `Trainer` run with the default `fast` preset exactly as
`smm-studio train --env point-mass --target NAME --divergence rkl --seed S` builds it (hyperparameters are read from
the preset, never set here; only the radius the goal is defined at, 1.0, and the budget are given), stopped at the
first evaluation that meets the goal or at `--minutes`. Reports the trainer's own clock (`wall_s` of that metrics
row: collection, updates and evaluations, not process start-up) and the env steps it took; the median over seeds.
Runs one after another in this process, one thread each (the preset's). Needs an otherwise idle core to mean much.

    python benchmarks/time_to_match.py                       # 3 seeds x 2 targets, up to 4 minutes each
    python benchmarks/time_to_match.py --targets infinity --seeds 0 1 2 --minutes 3
    python benchmarks/time_to_match.py --smoke               # seconds: a tiny budget, checks that it runs
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time

GOAL = 0.9
RADIUS = 1.0


def time_to_match(target_name: str, seed: int, minutes: float, runs_dir: str, smoke: bool) -> dict:
    from smm_studio.fmax.config import preset_config
    from smm_studio.fmax.trainer import Trainer
    from smm_studio.runs import RunStore
    from smm_studio.runs.launch import create_run
    from smm_studio.targets import load_target

    target = load_target(target_name, env="point-mass", seed=seed)
    overrides = dict(divergence="rkl", seed=seed, target_name=target_name, metric_radius=RADIUS, minutes=minutes)
    if target.horizon is not None:
        overrides["horizon"] = target.horizon
    if smoke:  # a budget, not hyperparameters: a few iterations and one evaluation
        overrides |= dict(minutes=None, env_steps=1200, warmup_steps=480, steps_per_iter=240, num_envs=8,
                          eval_every_steps=480, initial_disc_updates=2, eval_episodes=4, checkpoint_every_s=1e9)
    config = preset_config("fast", "point-mass", **overrides)
    run = create_run(RunStore(runs_dir), config.to_json(), target)
    matched: dict = {}

    def on_progress(counters, row):
        if row is not None and not matched and row["precision"] >= GOAL and row["recall"] >= GOAL:
            matched.update(row)
            trainer.stop_requested = True

    start = time.monotonic()
    trainer = Trainer(run, on_progress=on_progress)
    last = trainer.train()
    outside = time.monotonic() - start
    row = matched or last or {}
    return {"target": target_name, "seed": seed, "matched": bool(matched), "wall_s": row.get("wall_s"),
            "env_steps": row.get("env_steps"), "precision": row.get("precision"), "recall": row.get("recall"),
            "process_s": round(outside, 1)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--targets", nargs="+", default=["infinity", "spiral"])
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    parser.add_argument("--minutes", type=float, default=4.0, help="give up on a run after this long")
    parser.add_argument("--json", action="store_true", help="end with one JSON line of every figure")
    parser.add_argument("--smoke", action="store_true", help="a tiny env-step budget: only checks that it runs")
    args = parser.parse_args()
    if args.smoke:
        args.seeds = args.seeds[:1]
    from smm_studio.fmax.config import preset_config

    preset = preset_config("fast", "point-mass")
    print(f"fast preset (point-mass): hidden {list(preset.hidden)}, num_envs {preset.num_envs}, steps_per_iter "
          f"{preset.steps_per_iter}, sac_updates_per_iter {preset.sac_updates_per_iter}, disc_updates_per_iter "
          f"{preset.disc_updates_per_iter}, disc_batch {preset.disc_batch}, grad_pen_batch {preset.grad_pen_batch}, "
          f"eval_every_steps {preset.eval_every_steps}, threads {preset.threads}", flush=True)
    out: dict = {"runs": []}
    with tempfile.TemporaryDirectory() as tmp:
        for target_name in args.targets:
            times = []
            for seed in args.seeds:
                result = time_to_match(target_name, seed, args.minutes, tmp, args.smoke)
                out["runs"].append(result)
                # An unmatched run counts as infinitely slow for the median.
                times.append(result["wall_s"] if result["matched"] else float("inf"))
                state = "matched" if result["matched"] else "not matched within its budget, last eval"
                print(f"{target_name:<9} seed {seed}: {state} at {result['wall_s']} s, {result['env_steps']} env steps"
                      f" (precision {result['precision']}, recall {result['recall']}; {result['process_s']} s with"
                      f" setup)", flush=True)
            median = statistics.median(times)
            out[f"median_s_{target_name}"] = median if median != float("inf") else None
            shown = f"{median:.1f} s" if median != float("inf") else f"> {args.minutes:g} min"
            print(f"{target_name:<9} median time to precision and recall >= {GOAL} at radius {RADIUS}: {shown}"
                  f" over seeds {args.seeds}", flush=True)
    if args.json:
        print(json.dumps(out))


if __name__ == "__main__":
    main()
