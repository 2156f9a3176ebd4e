"""Wall-clock time until a point-mass run first matches its target: precision and recall >= 0.9 at radius 1.0.

For each divergence (default rkl; `--divergences all` for every entry of the point-mass results table), target (infinity,
spiral) and seed, one `Trainer` run with the default `fast` preset exactly as `smm-studio train --env point-mass
--target NAME --divergence D --seed S` builds it (hyperparameters are read from the preset, never set here; only the
radius the goal is defined at, 1.0, and the budget are given; `--set KEY=VALUE` overrides one to compare). A run stops at the first evaluation that meets the goal,
or with `--full-budget` trains its whole budget (`--minutes`, or `--env-steps`, which means the same on a busy
machine) and also reports its last evaluation. Reports the trainer's own
clock (`wall_s` of that metrics row: collection, updates and evaluations, not process start-up) and the env steps it
took; the median over seeds. `--jobs N` trains N runs at once (one thread each, the preset's); the times need an
otherwise idle machine to mean much (a run keeps two cores busy under parallel_discriminator).

    python benchmarks/time_to_match.py                       # rkl, 3 seeds x 2 targets, up to 4 minutes each
    python benchmarks/time_to_match.py --targets infinity --seeds 0 1 2 --minutes 3
    python benchmarks/time_to_match.py --divergences all --minutes 2 --full-budget --jobs 2 --markdown
    python benchmarks/time_to_match.py --smoke               # seconds: a tiny budget, checks that it runs
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor

from bench_settings import checked_settings

GOAL = 0.9
RADIUS = 1.0


def time_to_match(divergence: str, target_name: str, seed: int, minutes: float | None, env_steps: int | None,
                  runs_dir: str, smoke: bool, full_budget: bool, settings: dict) -> dict:
    from smm_studio.fmax.presets import preset_config
    from smm_studio.fmax.trainer import Trainer
    from smm_studio.runs import RunStore
    from smm_studio.runs.store import create_run
    from smm_studio.targets import load_target

    target = load_target(target_name, env="point-mass", seed=seed)
    overrides = dict(divergence=divergence, seed=seed, target_name=target_name, metric_radius=RADIUS, minutes=minutes,
                     env_steps=env_steps, **settings)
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
            trainer.stop_requested = not full_budget

    start = time.monotonic()
    trainer = Trainer(run, on_progress=on_progress)
    last = trainer.train()
    outside = time.monotonic() - start
    row, last = matched or last or {}, last or {}
    return {"divergence": divergence, "target": target_name, "seed": seed, "matched": bool(matched),
            "wall_s": row.get("wall_s"), "env_steps": row.get("env_steps"), "precision": row.get("precision"),
            "recall": row.get("recall"), "final_precision": last.get("precision"), "final_recall": last.get("recall"),
            "final_env_steps": last.get("env_steps"), "process_s": round(outside, 1)}


def budget_text(args) -> str:
    return f"{args.minutes:g} min" if args.minutes is not None else f"{args.env_steps / 1000:g}k env steps"


def print_markdown(runs: list[dict], budget: str) -> None:
    """The point-mass results table: one row per divergence and target, seeds side by side."""
    print(f"| divergence | target | first match (s; env steps), per seed | precision / recall after {budget} |")
    print("|---|---|---|---|")
    keys = dict.fromkeys((r["divergence"], r["target"]) for r in runs)
    for divergence, target_name in keys:
        group = [r for r in runs if (r["divergence"], r["target"]) == (divergence, target_name)]
        first = ", ".join(f"{r['wall_s']:.0f} ({r['env_steps'] / 1000:.0f}k)" if r["matched"] else "never"
                          for r in group)
        final = ", ".join(f"{r['final_precision']:.2f} / {r['final_recall']:.2f}" for r in group)
        print(f"| {divergence} | {target_name} | {first} | {final} |")


def main() -> None:
    from smm_studio.fmax.divergences import DIVERGENCE_NAMES

    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--divergences", nargs="+", default=["rkl"], help="divergence ids, or all")
    parser.add_argument("--targets", nargs="+", default=["infinity", "spiral"])
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    budget = parser.add_mutually_exclusive_group()
    budget.add_argument("--minutes", type=float, help="give up on a run after this long (default 4)")
    budget.add_argument("--env-steps", type=int, help="give up on a run after this many env steps instead (a budget "
                        "that means the same on a busy machine)")
    parser.add_argument("--full-budget", action="store_true", help="train every run for its whole budget")
    parser.add_argument("--jobs", type=int, default=1, help="runs trained at once")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="a config override for every run (repeatable): compare a change to the preset")
    parser.add_argument("--markdown", action="store_true", help="end with the point-mass results table (markdown)")
    parser.add_argument("--json", action="store_true", help="end with one JSON line of every figure")
    parser.add_argument("--smoke", action="store_true", help="a tiny env-step budget: only checks that it runs")
    args = parser.parse_args()
    settings = checked_settings(parser, "--set", args.set, [("infinity", "point-mass")])
    if args.minutes is None and args.env_steps is None:
        args.minutes = 4.0
    if args.divergences == ["all"]:
        args.divergences = [d for d in DIVERGENCE_NAMES if d != "fairl"]
    if args.smoke:
        args.seeds = args.seeds[:1]
    from smm_studio.fmax.presets import preset_config

    preset = preset_config("fast", "point-mass", **settings)
    print(f"fast preset (point-mass{', ' + ', '.join(args.set) if args.set else ''}): hidden {list(preset.hidden)}, num_envs {preset.num_envs}, steps_per_iter "
          f"{preset.steps_per_iter}, sac_updates_per_iter {preset.sac_updates_per_iter}, disc_updates_per_iter "
          f"{preset.disc_updates_per_iter}, disc_batch {preset.disc_batch}, grad_pen_batch {preset.grad_pen_batch}, "
          f"eval_every_steps {preset.eval_every_steps}, threads {preset.threads}, parallel_discriminator "
          f"{preset.parallel_discriminator}", flush=True)
    out: dict = {"runs": []}
    with tempfile.TemporaryDirectory() as tmp, ProcessPoolExecutor(max_workers=args.jobs) as pool:
        jobs = [(d, t, s, args.minutes, args.env_steps, tmp, args.smoke, args.full_budget, settings)
                for d in args.divergences for t in args.targets for s in args.seeds]
        for result in pool.map(time_to_match, *zip(*jobs)):
            out["runs"].append(result)
            state = "matched" if result["matched"] else "not matched within its budget, last eval"
            print(f"{result['divergence']:<9} {result['target']:<9} seed {result['seed']}: {state} at "
                  f"{result['wall_s']} s, {result['env_steps']} env steps (precision {result['precision']}, recall "
                  f"{result['recall']}; {result['process_s']} s with setup; last eval {result['final_precision']} / "
                  f"{result['final_recall']})", flush=True)
    for divergence in args.divergences:
        for target_name in args.targets:
            # An unmatched run counts as infinitely slow for the median.
            times = [r["wall_s"] if r["matched"] else float("inf") for r in out["runs"]
                     if (r["divergence"], r["target"]) == (divergence, target_name)]
            median = statistics.median(times)
            key = f"median_s_{target_name}" if divergence == "rkl" else f"median_s_{divergence}_{target_name}"
            out[key] = median if median != float("inf") else None
            shown = f"{median:.1f} s" if median != float("inf") else f"> the budget ({budget_text(args)})"
            print(f"{divergence:<9} {target_name:<9} median time to precision and recall >= {GOAL} at radius "
                  f"{RADIUS}: {shown} over seeds {args.seeds}", flush=True)
    if args.markdown:
        print_markdown(out["runs"], budget_text(args))
    if args.json:
        print(json.dumps(out))


if __name__ == "__main__":
    main()
