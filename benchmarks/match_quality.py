"""Match quality of the paper's five tasks (and the guided push) after a training budget: the results pages' tables (docs/results/).

For each task and seed, one `Trainer` run with the default `fast` preset exactly as `smm-studio train --env ENV
--target TARGET --divergence rkl --seed S --minutes M` builds it, then the same evaluation as `smm-studio eval RUN`
(50 stochastic episodes of the last policy, the env's precision/recall radius, and the task metrics of envs with an
object). From the run's own training evaluations (metrics.jsonl) it also reports when the task's goal first held:

    point-mass, Pusher Draw: precision and recall >= 0.9;  Pusher Push: >= 50% of episodes end with the object
    within 0.1 m of the goal;  Fetch Push: >= 95% of block states in the box and >= 60% of its 2 cm cells visited.

Runs one after another in this process, one thread each (the preset's); the time is the trainer's clock.

    python benchmarks/match_quality.py                                   # every task, seed 0, its default budget
    python benchmarks/match_quality.py --tasks pusher-push pusher-push-guided --minutes 30 --seeds 0 1 2
    python benchmarks/match_quality.py --tasks fetch-push --seeds 0 1 2 --draws 3   # each eval the mean of 3 draws
    python benchmarks/match_quality.py --smoke --json                    # seconds: tiny budgets, checks that it runs
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

# task -> (env, target, default minutes: the results pages' budgets)
TASKS = {
    "infinity": ("point-mass", "infinity", 5.0),
    "spiral": ("point-mass", "spiral", 10.0),
    "pusher-draw": ("pusher-draw", "pusher-sin-trace", 30.0),
    "pusher-push": ("pusher-push", "pusher-push", 30.0),
    "pusher-push-guided": ("pusher-push", "pusher-push-guided", 30.0),
    "fetch-push": ("fetch-push", "fetch-box", 30.0),
}
EVAL_EPISODES = 50
EVAL_SEED = 12345  # `smm-studio eval`'s default


def goal_met(env: str, row: dict) -> bool:
    """Whether one evaluation (a metrics row or an `eval` result) meets the task's goal (module docstring)."""
    if env == "pusher-push":
        return row["push_success"] >= 0.5
    if env == "fetch-push":
        return row["block_in_box"] >= 0.95 and row["box_cells_visited"] >= 0.6
    return row["precision"] >= 0.9 and row["recall"] >= 0.9


def evaluate(run_dir: Path, episodes: int, draws: int) -> dict:
    """What `smm-studio eval RUN --draws D` reports for the run's last policy."""
    from smm_studio.api import evaluate_agent
    from smm_studio.fmax.trainer import load_agent
    from smm_studio.runs import Run

    metrics, _ = evaluate_agent(load_agent(run_dir), Run(run_dir).target(), episodes, seed=EVAL_SEED, draws=draws)
    return metrics


def train_and_evaluate(task: str, seed: int, minutes: float, runs_dir: str, smoke: bool, draws: int) -> dict:
    from smm_studio.fmax.presets import preset_config
    from smm_studio.fmax.trainer import Trainer
    from smm_studio.runs import RunStore
    from smm_studio.runs.store import create_run
    from smm_studio.targets import load_target

    env, target_name, _ = TASKS[task]
    target = load_target(target_name, env=env, seed=seed)
    overrides = dict(divergence="rkl", seed=seed, target_name=target_name, horizon=target.horizon, minutes=minutes)
    if smoke:  # a budget, not hyperparameters: short episodes, a few iterations and two evaluations
        overrides |= dict(minutes=None, env_steps=800, horizon=20, warmup_steps=200, steps_per_iter=200, num_envs=4,
                          eval_every_steps=400, initial_disc_updates=2, sac_updates_per_iter=2, eval_episodes=4,
                          checkpoint_every_s=1e9)
    config = preset_config("fast", env, **overrides)
    run = create_run(RunStore(runs_dir), config.to_json(), target)
    Trainer(run).train()
    rows = [json.loads(line) for line in (run.path / "metrics.jsonl").read_text().splitlines()]
    first = next((r for r in rows if goal_met(env, r)), None)
    final = evaluate(run.path, 4 if smoke else EVAL_EPISODES, draws)
    budget = f"{config.env_steps} env steps" if smoke else f"{minutes:g} min"
    return {"task": task, "env": env, "target": target_name, "seed": seed, "budget": budget,
            "env_steps": rows[-1]["env_steps"] if rows else 0, "wall_s": rows[-1]["wall_s"] if rows else 0.0,
            "goal_first_met_s": first and first["wall_s"], "goal_first_met_env_steps": first and first["env_steps"],
            "goal_met_at_end": goal_met(env, final), "eval": final,
            "curve": [{k: r[k] for k in ("env_steps", "wall_s", "precision", "recall", "push_success",
                                         "push_success_8cm", "final_object_goal_distance", "block_in_box",
                                         "box_cells_visited") if k in r} for r in rows]}


def describe(result: dict) -> str:
    e = result["eval"]
    text = f"precision {e['precision']:.3f}, recall {e['recall']:.3f} at {e['radius']:g}"
    if "push_success" in e:
        text += (f"; {e['push_success']:.0%} of episodes within 0.1 m ({e['push_success_8cm']:.0%} within 0.08), "
                 f"median final distance {e['final_object_goal_distance']:.3f} m")
    if "block_in_box" in e:
        text += f"; block in the box {e['block_in_box']:.0%} of states, {e['box_cells_visited']:.0%} of cells"
    return text


def table(results: list[dict], draws: int) -> str:
    episodes = "50 stochastic episodes" + (f", the mean of {draws} draws" if draws > 1 else "")
    lines = [f"| task, seed, budget | env steps | goal first held | `eval` at the end ({episodes}) |",
             "|---|---|---|---|"]
    for r in results:
        held = ("never" if r["goal_first_met_s"] is None else
                f"{r['goal_first_met_s']:.0f} s ({r['goal_first_met_env_steps'] / 1000:.0f}k env steps)")
        lines.append(f"| {r['task']}, seed {r['seed']}, {r['budget']} | {r['env_steps'] / 1000:.0f}k | {held} "
                     f"| {describe(r)} |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--tasks", nargs="+", choices=list(TASKS), default=list(TASKS))
    parser.add_argument("--seeds", nargs="+", type=int, default=[0])
    parser.add_argument("--minutes", type=float, default=None, help="budget of every run (default: the task's)")
    parser.add_argument("--runs-dir", type=Path, default=None, help="keep the run folders here (default: a temp dir)")
    parser.add_argument("--json", action="store_true", help="end with one JSON line of every figure")
    parser.add_argument("--draws", type=int, default=1,
                        help="evaluate each run's last policy over this many independent draws of 50 episodes "
                             "and report the means, as `smm-studio eval --draws` (one draw is noisy)")
    parser.add_argument("--smoke", action="store_true", help="tiny env-step budgets: only checks that it runs")
    args = parser.parse_args()
    if args.draws < 1:
        parser.error(f"--draws must be >= 1, got {args.draws}")
    if args.minutes is not None and not args.minutes > 0:
        parser.error(f"--minutes must be > 0, got {args.minutes}")
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        runs_dir = str(args.runs_dir or tmp)
        for task in args.tasks:
            for seed in args.seeds:
                minutes = args.minutes if args.minutes is not None else TASKS[task][2]
                result = train_and_evaluate(task, seed, minutes, runs_dir, args.smoke, args.draws)
                results.append(result)
                print(f"{task} seed {seed}: {result['env_steps']} env steps; {describe(result)}", flush=True)
    print(table(results, args.draws), flush=True)
    if args.json:
        print(json.dumps({"runs": results}))


if __name__ == "__main__":
    main()
