"""What a uniform mixture of a run's last K policies would match, read from the run's kept evaluations.

SMM's answer to an adversarial game that does not settle is to deploy the average of its iterates: a mixture of past
policies, each episode acting with one of them. A run's evaluations keep their states (marginals/step_*.npz, every
evaluation with `--set snapshot_every_evals=1`), so the union of the last K evaluations' states is a draw of the
mixture of the learning policy at those K evaluations. This script measures it without building the mixture: for
each K, the union subsampled to one evaluation's size (so its mass TV floor is the run's own), then every metric of
`smm_studio.metrics.TargetIndex` against the run's target.

    python benchmarks/policy_mixture.py RUN_DIR [RUN_DIR ...] [--mixtures 1 4 8 16 32] [--json]

Runs with fewer kept evaluations than K skip that K. Results: docs/history/point-mass.md, the entry "a curve's mass
is a walk from where the point arrives; a mixture of past policies".
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from smm_studio.common import UserError
from smm_studio.fmax.config import TrainConfig
from smm_studio.metrics import TargetIndex
from smm_studio.runs.store import Run


def mixture_rows(run_dir: Path, mixtures: list[int], seed: int = 0) -> list[dict]:
    run = Run(run_dir)
    config, target = TrainConfig.from_json(run.config()), run.target()
    index = TargetIndex(target.samples, config.knn_k, target.stroke_labels, target.stroke_names)
    evaluations = run.kept_marginals()
    if not evaluations:
        raise UserError(f"{run_dir} has no kept evaluations (train with --set snapshot_every_evals=1)")
    size = len(evaluations[-1]["features"])
    rows = []
    for k in mixtures:
        if k > len(evaluations):
            continue
        states = np.concatenate([e["features"] for e in evaluations[-k:]])
        sample = states[np.random.default_rng(seed).choice(len(states), size, replace=False)]
        rows.append({"run": run_dir.name, "mixture": k, "states": size, "env_steps": evaluations[-1]["env_steps"],
                     "first_member_env_steps": evaluations[-k]["env_steps"],
                     **index.metrics(sample, config.metric_radius)})
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path, help="run folders trained with --set snapshot_every_evals=1")
    parser.add_argument("--mixtures", nargs="+", type=int, default=[1, 4, 8, 16, 32],
                        help="mixture sizes K: the last K kept evaluations (default: 1 4 8 16 32)")
    parser.add_argument("--json", action="store_true", help="end with one JSON line of every row")
    args = parser.parse_args(argv)
    if any(k < 1 for k in args.mixtures):
        parser.error("--mixtures must be integers >= 1")
    try:
        rows = [row for run in args.runs for row in mixture_rows(run, args.mixtures)]
    except UserError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    print("| run | K (members' env steps) | P / R | mass TV (floor) | stroke shares |")
    print("|---|---|---|---|---|")
    for r in rows:
        shares = r.get("stroke_shares", {})
        shares = " / ".join(f"{v:.2f}" for v in shares.values()) if len(shares) > 1 else "-"
        members = f"{r['first_member_env_steps'] / 1000:.0f}k-{r['env_steps'] / 1000:.0f}k"
        print(f"| {r['run']} | {r['mixture']} ({members}) | {r['precision']:.2f} / {r['recall']:.2f} "
              f"| {r['mass_tv']:.3f} ({r['mass_tv_floor']:.3f}) | {shares} |")
    if args.json:
        print(json.dumps({"rows": rows}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
