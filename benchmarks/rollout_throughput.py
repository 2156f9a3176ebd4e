"""Collected env steps per second, policy inference included, against the raw env step rate, for each env.

- raw: one env's bare step, nothing else: for point-mass the env's own `step` with one env (a numpy update), for
  the MuJoCo envs `mj_step(model, data, nstep=substeps)` (one env step's physics, no wrapper).
- collect: `Trainer.collect(random=False)` with the `fast` preset's `num_envs` and networks: scaling observations,
  batched policy inference (inference mode) for all envs at once, the vector env's step, features, and the replay
  buffer writes. What a training run pays per collected step.

One thread; rates per second of this thread's CPU time (`time.thread_time`), best of `--repeats` alternating
measurements.

    python benchmarks/rollout_throughput.py [--json]    # about 40 s
    python benchmarks/rollout_throughput.py --smoke     # seconds, checks that it runs
"""

from __future__ import annotations

import argparse
import json
import tempfile

import numpy as np
import torch

from cpu_rate import cpu_rate  # benchmarks/ is on sys.path when run as a script
from sac_throughput import make_trainer

ENVS = {"point-mass": "infinity", "pusher-draw": "pusher-sin-trace", "pusher-push": "pusher-push",
        "fetch-push": "fetch-box"}


def raw_stepper(env_name: str, trainer, block: int):
    """A function doing `block` raw single-env steps."""
    if env_name == "point-mass":
        from smm_studio.envs import make_vector_env
        env = make_vector_env(env_name, 1, horizon=10**9)
        env.reset(seed=0)
        actions = np.random.default_rng(0).uniform(-1, 1, (block, 1, 2))

        def run():
            for a in actions:
                env.step(a)
        return run
    import mujoco

    from mujoco_env_steps import SUBSTEPS
    env = trainer.env
    model, data = env.model, env.datas[0]
    substeps = SUBSTEPS[env_name]

    def run():
        for _ in range(block):
            mujoco.mj_step(model, data, nstep=substeps)
    return run


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--seconds", type=float, default=1.5)
    parser.add_argument("--envs", nargs="+", default=list(ENVS), choices=list(ENVS))
    parser.add_argument("--json", action="store_true", help="end with one JSON line of every figure")
    parser.add_argument("--smoke", action="store_true", help="tiny sizes: only checks that it runs")
    args = parser.parse_args()
    if args.smoke:
        args.repeats, args.seconds = 1, 0.05
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        for env_name in args.envs:
            trainer = make_trainer(env_name, ENVS[env_name], None, tmp, args.smoke, fill=False)
            torch.set_num_threads(1)
            num_envs = trainer.env.num_envs
            obs = {"obs": trainer.env.reset(seed=0)}

            def collect():
                obs["obs"] = trainer.collect(obs["obs"], num_envs * 20, random=False)

            raw_block = 200 if env_name == "point-mass" else 20
            raw = raw_stepper(env_name, trainer, raw_block)
            best_raw, best_collect = 0.0, 0.0
            for _ in range(args.repeats):
                best_raw = max(best_raw, cpu_rate(raw, raw_block, args.seconds))
                best_collect = max(best_collect, cpu_rate(collect, num_envs * 20, args.seconds))
            out[f"raw_{env_name}"] = round(best_raw)
            out[f"collect_{env_name}"] = round(best_collect)
            out[f"fraction_{env_name}"] = round(best_collect / best_raw, 3)
            hidden = "x".join(map(str, trainer.config.hidden))
            print(f"{env_name:<12} raw {best_raw:>9,.0f} steps/s   collect ({num_envs} envs, policy {hidden})"
                  f" {best_collect:>9,.0f} steps/s   collect/raw {best_collect / best_raw:.2f}", flush=True)
            trainer.env.close()
    print(f"torch {torch.__version__}, 1 thread, best of {args.repeats} x {args.seconds:g} s of CPU time")
    if args.json:
        print(json.dumps(out))


if __name__ == "__main__":
    main()
