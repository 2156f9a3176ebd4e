"""Env steps per second of the MuJoCo vector envs against the raw `mujoco.mj_step` rate of the same model.

Raw: one MjData from a reset env, advanced with `mj_step(model, data, nstep=substeps)` (one env step's worth
of physics) under fixed controls, nothing else. Vector: `VectorEnv.step` with random actions for `--num-envs`
envs, including action clipping, control or mocap writes, observations and features. Their ratio is the price
of the env wrapper. Threaded: the same vector env stepping its MjData on `--threads` threads (one per core is what
a run that has the machine to itself can use). Last, Fetch's raw rate with every robot geom colliding, as the scene
ships (the env leaves 14 arm links out of collisions, `smm_studio/envs/fetch.py`). Run it on an otherwise idle machine.

    python benchmarks/mujoco_env_steps.py            # about 20 s
    python benchmarks/mujoco_env_steps.py --smoke    # a second, checks that it runs
"""

from __future__ import annotations

import argparse
import time

import mujoco
import numpy as np

from smm_studio.envs import make_vector_env
from smm_studio.envs.fetch import N_SUBSTEPS, fetch_model
from smm_studio.envs.pusher import FRAME_SKIP

SUBSTEPS = {"pusher-draw": FRAME_SKIP, "pusher-push": FRAME_SKIP, "fetch-push": N_SUBSTEPS}
DEFAULT_STEPS = {"pusher-draw": 10000, "pusher-push": 10000, "fetch-push": 1000}  # env steps per measurement


def raw_rate(env_name: str, steps: int, model: mujoco.MjModel | None = None) -> float:
    """Env-step equivalents per second of bare mj_step (substeps physics steps each), of the env's model or of
    `model`, a variant of it with the same sizes."""
    env = make_vector_env(env_name, 1)
    env.reset(seed=0)
    model, data = env.model if model is None else model, env.datas[0]
    substeps = SUBSTEPS[env_name]
    start = time.perf_counter()
    for _ in range(steps):
        mujoco.mj_step(model, data, nstep=substeps)
    return steps / (time.perf_counter() - start)


def vector_rate(env_name: str, num_envs: int, steps: int, threads: int = 1) -> float:
    """Env steps per second (summed over envs) of the vector env's step, observations and features."""
    env = make_vector_env(env_name, num_envs, horizon=steps + 1, threads=threads)
    env.reset(seed=0)
    actions = np.random.default_rng(0).uniform(-1.0, 1.0, (steps // num_envs + 1, num_envs, env.spec.act_dim))
    start = time.perf_counter()
    for action in actions:
        env.step(action)
        env.features()
    rate = len(actions) * num_envs / (time.perf_counter() - start)
    env.close()
    return rate


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--num-envs", type=int, default=16, help="envs in the vector env")
    parser.add_argument("--threads", type=int, default=2, help="threads of the threaded vector env")
    parser.add_argument("--repeats", type=int, default=3, help="measurements of each, alternating; the best is shown")
    parser.add_argument("--smoke", action="store_true", help="a tiny run that only checks the script works")
    args = parser.parse_args()
    if args.threads < 1 or args.num_envs < 1:
        parser.error("--threads and --num-envs must be >= 1")
    repeats = 1 if args.smoke else args.repeats
    threaded_label = f"{args.threads} threads steps/s"
    print(f"{'env':<12} {'substeps':>8} {'raw mj_step env-steps/s':>24} {'vector env steps/s':>19} {'vector/raw':>10}"
          f" {threaded_label:>20} {'threaded/vector':>15}")
    raws: dict[str, float] = {}
    for env_name, steps in DEFAULT_STEPS.items():
        if args.smoke:
            steps = 20
        # Best of alternating runs: on a shared machine the slow outliers are other processes, not the code.
        raw, vec, threaded = 0.0, 0.0, 0.0
        for _ in range(repeats):
            raw = max(raw, raw_rate(env_name, steps))
            vec = max(vec, vector_rate(env_name, args.num_envs, steps))
            threaded = max(threaded, vector_rate(env_name, args.num_envs, steps, args.threads))
        print(f"{env_name:<12} {SUBSTEPS[env_name]:>8} {raw:>24.0f} {vec:>19.0f} {vec / raw:>10.2f}"
              f" {threaded:>20.0f} {threaded / vec:>15.2f}")
        raws[env_name] = raw
    shipped_model, shipped = fetch_model(arm_collisions=True), 0.0
    for _ in range(repeats):
        shipped = max(shipped, raw_rate("fetch-push", 20 if args.smoke else DEFAULT_STEPS["fetch-push"], shipped_model))
    print(f"fetch-push raw mj_step with every robot geom colliding (as shipped): {shipped:.0f} env-steps/s; "
          f"the env's model: {raws['fetch-push'] / shipped:.2f}x")


if __name__ == "__main__":
    main()
