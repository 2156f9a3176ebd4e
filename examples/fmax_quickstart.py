# %% [markdown]
# # smm-studio from Python
#
# Train a policy whose state marginal matches the paper's infinity target, evaluate it, load it back, and use its
# reward from stable-baselines3. Run it as a script (`python examples/fmax_quickstart.py`) or cell by cell
# (`# %%` cells: VS Code, Jupytext). `--quick` shrinks every budget to seconds (the test suite runs it so).

# %%
import argparse
import tempfile
from pathlib import Path

import numpy as np

from smm_studio import FMax, FMaxReward

parser = argparse.ArgumentParser(description=__doc__)
parser.add_argument("--quick", action="store_true", help="tiny budgets and networks (a smoke run, not a result)")
parser.add_argument("--runs-dir", type=Path, default=None, help="where the run goes (default: a temporary folder)")
args, _ = parser.parse_known_args()  # parse_known_args: a notebook kernel passes its own arguments
runs_dir = args.runs_dir or Path(tempfile.mkdtemp(prefix="smm-quickstart-"))

# Small schedules for --quick; without it the `fast` preset as `smm-studio train` uses it.
quick = dict(warmup_steps=960, eval_every_steps=960, initial_disc_updates=5, num_envs=8, steps_per_iter=480,
             sac_updates_per_iter=10, eval_episodes=8) if args.quick else {}

# %% [markdown]
# ## Train
# The target is named as in `smm-studio targets list`; the horizon (120 for infinity) comes from it. The run is an
# ordinary run folder: `smm-studio eval`, `runs list`, the studio and `tensorboard --logdir` all see it.

# %%
agent = FMax(env="point-mass", target="infinity", divergence="rkl", seed=0, run_dir=runs_dir / "demo", **quick)
agent.learn(env_steps=1920 if args.quick else 150_000, progress=not args.quick)
print(agent)

# %% [markdown]
# ## Evaluate
# Precision and recall (at the run's radius), kNN KL both ways and Chamfer distance over fresh episodes.

# %%
metrics = agent.evaluate(episodes=20)
print({k: round(v, 3) for k, v in metrics.items() if isinstance(v, float)})

# %% [markdown]
# ## Act
# `predict` maps an observation to an action, as a stable-baselines3 model's does (here without the state tuple).

# %%
env = agent.make_env()
obs, info = env.reset(seed=0)
for _ in range(agent.config.horizon):
    obs, _, terminated, truncated, info = env.step(agent.predict(obs))
print("final position", info["features"])

# %% [markdown]
# ## Load, train on
# `FMax.load` restores a run (`policy="best"`: its best-matching evaluation's policy); `learn` continues it.

# %%
best = FMax.load(runs_dir / "demo", policy="best")
print("best policy from", best.env_steps, "env steps:", round(best.evaluate(episodes=20)["precision"], 3))
more = 960 if args.quick else 20_000
again = FMax.load(runs_dir / "demo").learn(env_steps=more, progress=not args.quick)
assert again.env_steps >= agent.env_steps + more

# %% [markdown]
# ## The run's reward for another library
# `FMaxReward` replaces an env's reward with the run's discriminator reward; any algorithm can train on it.

# %%
rewarded = FMaxReward(agent.make_env(), agent.run_dir)
obs, _ = rewarded.reset(seed=0)
rewards = []
for _ in range(10):
    obs, reward, *_ = rewarded.step(agent.predict(obs))
    rewards.append(reward)
print("f-MAX reward of the first steps", np.round(rewards, 2))
print("run folder:", agent.run_dir)
