"""Mode seeking vs mode covering: reverse KL, forward KL and Jensen-Shannon on two-mode point-mass targets.

For each target (`two-modes`: 80% of the mass at (6, 0), 20% at (-6, 0); `two-modes-far`: the 20% mode at
(-24, 0), behind a fifth of an episode of off-target states), divergence and seed, one `Trainer` run with the
default `fast` preset exactly as `smm-studio train --env point-mass --target T --divergence D --seed S` builds it,
for `--minutes` (or `--env-steps`); then the final policy is evaluated on 50 stochastic episodes, as `smm-studio eval`
does. Per run it reports the recall of each mode separately (the fraction of that mode's target samples within 1.0 of
a policy state), the share of policy states near each mode (within 1.5 = 3 std of its centre), precision at 1.0 and
both kNN KLs; then the mean over seeds. The modes are found from the target samples (the two clusters along x).
`--json` ends with one line: {"rkl": {"minor_recall": .., "major_recall": .., "minor_share": .., "precision": ..,
"seeds": [...]}, "fkl": ..., "js": ...} for the first target, and the same under the name of every other target.

    python benchmarks/mode_contrast.py --minutes 3 --seeds 0 1 2 --jobs 2 --figure docs/mode-contrast.png
    python benchmarks/mode_contrast.py --smoke                # seconds: a tiny budget, checks that it runs
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

DIVERGENCES = ("rkl", "fkl", "js")
TARGETS = ("two-modes", "two-modes-far")
RADIUS = 1.0
NEAR_MODE = 1.5  # 3 std of a mode
EVAL_EPISODES = 50


def modes_of(samples: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Boolean masks (major, minor) of the target's two clusters, split at the widest gap along x."""
    xs = np.sort(samples[:, 0])
    cut = xs[np.argmax(np.diff(xs))]
    left = samples[:, 0] <= cut
    return (~left, left) if left.sum() < len(samples) / 2 else (left, ~left)


def mode_metrics(target: np.ndarray, policy: np.ndarray) -> dict[str, float]:
    from scipy.spatial import cKDTree

    from smm_studio.metrics import match_metrics

    out = match_metrics(target, policy, RADIUS)
    tree = cKDTree(policy)
    for label, mask in zip(("major", "minor"), modes_of(target)):
        distance, _ = tree.query(target[mask], k=1, distance_upper_bound=RADIUS, workers=1)
        out[f"{label}_recall"] = float(np.mean(distance <= RADIUS))
        centre = target[mask].mean(0)
        out[f"{label}_share"] = float(np.mean(np.linalg.norm(policy - centre, axis=1) <= NEAR_MODE))
    return out


def train_and_measure(target_name: str, divergence: str, seed: int, minutes: float | None, env_steps: int | None,
                      runs_dir: str, smoke: bool) -> dict:
    import torch

    from smm_studio.fmax.presets import preset_config
    from smm_studio.fmax.trainer import Trainer, load_agent, rollout_features
    from smm_studio.runs import RunStore
    from smm_studio.runs.store import create_run
    from smm_studio.targets import load_target

    torch.set_num_threads(1)
    target = load_target(target_name, env="point-mass", seed=seed)
    overrides = dict(divergence=divergence, seed=seed, target_name=target_name, horizon=target.horizon,
                     minutes=minutes, env_steps=env_steps)
    if smoke:  # a budget, not hyperparameters: a few iterations and one evaluation
        overrides |= dict(minutes=None, env_steps=1200, warmup_steps=480, steps_per_iter=240, num_envs=8,
                          eval_every_steps=480, initial_disc_updates=2, eval_episodes=4, checkpoint_every_s=1e9)
    config = preset_config("fast", "point-mass", **overrides)
    run = create_run(RunStore(runs_dir), config.to_json(), target)
    Trainer(run).train()
    agent = load_agent(run.path)
    episodes = 4 if smoke else EVAL_EPISODES
    policy = rollout_features(agent, episodes, deterministic=False, seed=seed + 1).reshape(-1, 2)
    np.savez_compressed(run.path / "mode_contrast_states.npz", features=policy)
    return {"target": target_name, "divergence": divergence, "seed": seed, "run_dir": str(run.path),
            "env_steps": agent.counters["env_steps"], **mode_metrics(target.samples, policy)}


FIELDS = ("major_recall", "minor_recall", "major_share", "minor_share", "precision", "recall", "kl_policy_target",
          "kl_target_policy")


def summarise(results: list[dict]) -> dict:
    out: dict = {}
    for r in results:
        out.setdefault(r["target"], {}).setdefault(r["divergence"], {"seeds": []})["seeds"].append(r)
    for by_div in out.values():
        for entry in by_div.values():
            for field in FIELDS:
                entry[field] = statistics.fmean(s[field] for s in entry["seeds"])
    return out


def print_table(summary: dict) -> None:
    head = ("target", "div", "seed") + FIELDS
    print(" | ".join(head))
    for target_name, by_div in summary.items():
        for divergence, entry in by_div.items():
            for s in entry["seeds"] + [dict(entry, seed="mean")]:
                print(" | ".join([target_name, divergence, str(s["seed"])] + [f"{s[f]:.3f}" for f in FIELDS]))


def plot(summary: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from smm_studio.targets import load_target

    rows, cols = len(summary), max(len(v) for v in summary.values())
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 2.6 * rows), squeeze=False)
    for i, (target_name, by_div) in enumerate(summary.items()):
        target = load_target(target_name, env="point-mass").samples
        for j, (divergence, entry) in enumerate(by_div.items()):
            first = entry["seeds"][0]
            policy = np.load(Path(first["run_dir"]) / "mode_contrast_states.npz")["features"]
            ax = axes[i][j]
            ax.scatter(target[:, 0], target[:, 1], s=2, c="0.6", label="target")
            ax.scatter(policy[:, 0], policy[:, 1], s=1, alpha=0.3, c="tab:red", label="policy")
            ax.set_title(f"{target_name}, {divergence} (seed {first['seed']}): minor recall "
                         f"{first['minor_recall']:.2f}, share {first['minor_share']:.2f}", fontsize=8)
            ax.set_aspect("equal")
            ax.set_xlim(target[:, 0].min() - 6, target[:, 0].max() + 6)
            ax.set_ylim(-8, 8)
    axes[0][0].legend(loc="upper right", fontsize=7, markerscale=4)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    print(f"figure: {path}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--targets", nargs="+", default=list(TARGETS))
    parser.add_argument("--divergences", nargs="+", default=list(DIVERGENCES))
    parser.add_argument("--seeds", nargs="+", type=int, default=[0])
    budget = parser.add_mutually_exclusive_group()
    budget.add_argument("--minutes", type=float, help="training budget per run (default 3)")
    budget.add_argument("--env-steps", type=int, help="training budget per run in env steps")
    parser.add_argument("--jobs", type=int, default=1, help="runs trained at once (one core each)")
    parser.add_argument("--runs-dir", help="keep the run folders here (default: a temporary folder)")
    parser.add_argument("--figure", type=Path, help="write the marginals of the first seed's policies here")
    parser.add_argument("--json", action="store_true", help="end with one JSON line of every figure")
    parser.add_argument("--smoke", action="store_true", help="a tiny env-step budget: only checks that it runs")
    args = parser.parse_args()
    if args.minutes is None and args.env_steps is None:
        args.minutes = 3.0
    if args.smoke:
        args.seeds = args.seeds[:1]
    with tempfile.TemporaryDirectory() as tmp:
        runs_dir = args.runs_dir or tmp
        jobs = [(t, d, s, args.minutes, args.env_steps, runs_dir, args.smoke)
                for t in args.targets for d in args.divergences for s in args.seeds]
        with ProcessPoolExecutor(max_workers=args.jobs) as pool:
            results = list(pool.map(train_and_measure, *zip(*jobs)))
        summary = summarise(results)
        print_table(summary)
        if args.figure:
            plot(summary, args.figure)
    if args.json:
        first, *others = summary
        print(json.dumps(summary[first] | {name: summary[name] for name in others}))


if __name__ == "__main__":
    main()
