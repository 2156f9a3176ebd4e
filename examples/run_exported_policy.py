"""Run an exported smm-studio policy with onnxruntime and numpy: torch is never imported in this process.

    smm-studio export runs/my-run          # writes runs/my-run/export/policy-latest.onnx (+ .json)
    python examples/run_exported_policy.py runs/my-run/export/policy-latest.onnx

The model carries its own description (the metadata `smm-studio export` puts inside it): the env, the horizon, the
observation and action layouts. This rolls the policy out in the registered gymnasium env, one episode after
another, feeding it the env's observations as they come, and prints the task figures: the match of the visited
states to the run's target (precision and recall at the run's radius, kNN KL both ways) and the env's own task
measures (Pusher Push, Fetch Push). Only the .onnx file is needed (and smm-studio's envs, which import no torch).
"""

from __future__ import annotations

import argparse
import json
import sys

import gymnasium as gym
import numpy as np
import onnxruntime as ort

from smm_studio.common import UserError
from smm_studio.envs import task_metrics  # the registry's import also registers the smm_studio/... gym ids
from smm_studio.metrics import match_metrics
from smm_studio.targets import load_target


def rollout(session: ort.InferenceSession, meta: dict, episodes: int, seed: int) -> np.ndarray:
    """Matched features of `episodes` episodes, [episodes, horizon, d]; episode e starts from reset(seed + e). A
    stochastic model (`smm-studio export --stochastic`) gets fresh standard normal noise every step; a policy
    mixture's (a run with `policy_mixture`) gets a member drawn at each episode's start."""
    env = gym.make(meta["gym_id"], horizon=meta["horizon"])
    rng = np.random.default_rng(seed)
    act_dim = meta["output"]["shape"][1]
    features = np.empty((episodes, meta["horizon"], len(meta["features"]["names"])))
    for e in range(episodes):
        obs, _ = env.reset(seed=seed + e)
        member = rng.integers(meta["member"]["members"], size=1) if "member" in meta else None
        for t in range(meta["horizon"]):
            inputs = {"obs": obs[None]}  # a batch of one: [1, obs_dim] -> [1, act_dim]
            if member is not None:
                inputs["member"] = member
            if "noise" in meta:
                inputs["noise"] = rng.standard_normal((1, act_dim), dtype=np.float32)
            (action,) = session.run(["action"], inputs)
            obs, _, _, _, info = env.step(action[0])
            features[e, t] = info["features"]
    env.close()
    return features


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("model", help="an exported .onnx policy")
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0,
                        help="episode e starts from reset(seed + e); also seeds a stochastic model's noise")
    parser.add_argument("--target", default=None,
                        help="the target to measure the match against: a .npz (a run's target.npz) or a scripted "
                             "target's name (default: the run's target, when it is a scripted one)")
    args = parser.parse_args()

    session = ort.InferenceSession(args.model, providers=["CPUExecutionProvider"])
    meta = json.loads(session.get_modelmeta().custom_metadata_map["smm_studio"])
    print(f"{meta['env']} policy of run {meta['run_id']} ({meta['policy']}, {meta['env_steps']:,} env steps, "
          f"{meta['divergence']} on {meta['target']}, {meta['output']['head']}); {args.episodes} episodes of "
          f"{meta['horizon']} steps")
    features = rollout(session, meta, args.episodes, args.seed)

    figures = task_metrics(meta["env"], features)
    try:
        target = load_target(args.target or meta["target"], env=meta["env"], seed=meta["seed"])
    except UserError as exc:
        print(f"no match figures ({exc}); pass --target RUN/target.npz")
    else:
        figures = match_metrics(target.samples, features.reshape(-1, features.shape[-1]),
                                meta["evaluation"]["radius"]) | figures
    for key, value in figures.items():
        print(f"{key:>26}: {value:.4f}")
    print(f"torch imported: {'torch' in sys.modules}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
