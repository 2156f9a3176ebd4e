"""The Python API: `FMax` trains, evaluates, runs, saves and loads an f-MAX run in the manner of stable-baselines3;
`FMaxReward` gives any gymnasium env a trained run's reward.

Every FMax is a run folder (the same as `smm-studio train` makes and the studio shows), created through
`smm_studio.launch.create_training_run`, the path the CLI and the studio use too.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import sys
import tempfile
import threading
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

from smm_studio.common import UserError
from smm_studio.envs import task_metrics
from smm_studio.fmax.config import TrainConfig
from smm_studio.fmax.trainer import Learner, Trainer, load_agent, rollout_features
from smm_studio.launch import create_training_run
from smm_studio.metrics import match_metrics
from smm_studio.runs import Run
from smm_studio.runs.checkpoint import checkpoint_paths
from smm_studio.runs.store import check_policy
from smm_studio.targets import Target


@contextlib.contextmanager
def torch_state_kept():
    """Restore torch's global RNG state and intra-op thread count on exit (training and loading set both)."""
    threads = torch.get_num_threads()
    with torch.random.fork_rng(devices=[]):
        try:
            yield
        finally:
            torch.set_num_threads(threads)


def evaluate_agent(agent: Learner, target: Target, episodes: int, deterministic: bool = False, seed: int = 12345,
                   radius: float | None = None, draws: int = 1) -> tuple[dict, np.ndarray]:
    """Roll out `episodes` full episodes and measure their match to `target`: precision and recall at `radius`
    (default: the run's), kNN KL both ways, Chamfer, the mass TV with its floor, each stroke's share for a target
    drawn as strokes (`smm_studio.metrics`) beside the drawing's own ("stroke_weights"), and the env's task
    metrics. `seed` seeds the episode starts
    and the policy's action noise (torch's global RNG is left as it was). With `draws` > 1, that many independent
    draws of `episodes` each (seeds seed, seed + 1, ...): each metric is the mean over the draws, and "per_draw"
    lists every draw's own, since one draw of a few dozen episodes is a noisy estimate. Returns (metrics,
    rollouts [draws * E, T, d])."""
    per_draw, rollouts = [], []
    for draw_seed in range(seed, seed + draws):
        metrics, draw_rollouts = _evaluate_draw(agent, target, episodes, deterministic, draw_seed, radius)
        per_draw.append(metrics)
        rollouts.append(draw_rollouts)
    drawn = {} if target.stroke_names is None else \
        {"stroke_weights": dict(zip(target.stroke_names, map(float, target.stroke_weights())))}
    if draws == 1:
        return per_draw[0] | drawn, rollouts[0]
    # Every measured float; the radius, env_steps and the episode count are the same in every draw.
    means = {key: float(np.mean([m[key] for m in per_draw])) for key, value in per_draw[0].items()
             if isinstance(value, float) and key != "radius"}
    listed = [{"seed": seed + k} | m for k, m in enumerate(per_draw)]
    if "stroke_shares" in per_draw[0]:
        means["stroke_shares"] = {name: float(np.mean([m["stroke_shares"][name] for m in per_draw]))
                                  for name in per_draw[0]["stroke_shares"]}
    metrics = per_draw[0] | means | drawn | {"draws": draws, "per_draw": listed}
    return metrics, np.concatenate(rollouts)


def _evaluate_draw(agent: Learner, target: Target, episodes: int, deterministic: bool, seed: int,
                   radius: float | None) -> tuple[dict, np.ndarray]:
    rollouts = rollout_features(agent, episodes, deterministic, seed=seed)
    features = rollouts.reshape(-1, rollouts.shape[-1])
    metrics = {"env_steps": agent.counters["env_steps"], "episodes": episodes, "deterministic": deterministic}
    metrics |= match_metrics(target.samples, features, radius or agent.config.metric_radius, agent.config.knn_k,
                             target.stroke_labels, target.stroke_names)
    metrics |= task_metrics(agent.config.env, rollouts)
    return metrics, rollouts


def progress_bar(config: TrainConfig):
    """A tqdm bar on stderr over the run's budget (env steps, else seconds), for Trainer.on_progress."""
    from tqdm import tqdm

    by_steps = config.env_steps is not None
    bar = tqdm(total=config.env_steps if by_steps else round(config.minutes * 60), unit="step" if by_steps else "s",
               dynamic_ncols=True, file=sys.stderr)

    def update(counters: dict, row: dict | None) -> None:
        bar.n = min(bar.total, counters["env_steps"] if by_steps else round(counters["wall_s"]))
        if row:
            bar.set_postfix(precision=f"{row['precision']:.2f}", recall=f"{row['recall']:.2f}", refresh=False)
        bar.refresh()

    update.close = bar.close
    return update


class FMax:
    """An f-MAX agent bound to a run folder: learn, evaluate, predict, save, load.

    ```python
    agent = FMax(target="infinity", divergence="rkl", seed=0, run_dir="runs/demo")  # a point-mass target
    agent.learn(minutes=2)                  # or env_steps=...; each call trains that much more
    metrics = agent.evaluate(episodes=20)   # precision, recall, kNN KLs, chamfer, task metrics
    actions = agent.predict(obs, deterministic=True)
    agent = FMax.load("runs/demo", policy="best")
    ```

    Args:
        env: an env name (`smm_studio.envs.ENV_NAMES`); None: the target's env.
        target: a scripted target's name, a `.npz` path or a `smm_studio.targets.Target`; None: the env's default.
        divergence: rkl, fkl, js, js-neglog, chi2, hellinger, neyman (`smm_studio.fmax.divergences`).
        preset: "fast" or "paper".
        seed: seeds the scripted target, torch and the envs.
        run_dir: the new run's folder (must not exist or be empty); None: a new folder under `runs_dir`.
        runs_dir: where new runs go when `run_dir` is None.
        targets_dir: a folder of your own target generators (like `--targets-dir`).
        **config: any other `TrainConfig` field, e.g. `hidden=(128, 128)`, `eval_every_steps=5000`.

    The horizon comes from the target. The run folder is made at once, with its budget (`minutes` / `env_steps` of
    **config, else DEFAULT_MINUTES: what `learn()` without one trains), so `smm-studio eval/render RUN`,
    TensorBoard and the studio see it like any other run.

    Threads: `learn` runs in any thread (in the main thread SIGINT/SIGTERM checkpoint and stop it; from any thread
    `stop()` does). It sets torch's intra-op thread count (config `threads`, default 1) and seeds torch's global RNG
    while it trains, and restores both when it returns; so do `evaluate` and `load`. Two agents learning in
    separate threads at once share those globals, so their runs are not reproducible. `predict` draws action
    noise from torch's global RNG, as any torch policy does.
    """

    def __init__(self, env: str | None = None, target: str | os.PathLike | Target | None = None, divergence: str = "rkl",
                 *, preset: str = "fast", seed: int = 0, run_dir: str | os.PathLike | None = None,
                 runs_dir: str | os.PathLike = "runs", targets_dir: str | os.PathLike | None = None, **config):
        if isinstance(target, os.PathLike):
            target = os.fspath(target)
        if run_dir is not None:
            run_dir = Path(run_dir)
            run = create_training_run(run_dir.parent, target, env=env, divergence=divergence, preset=preset,
                                      seed=seed, overrides=config, run_id=run_dir.name, targets_dir=targets_dir)
        else:
            run = create_training_run(runs_dir, target, env=env, divergence=divergence, preset=preset, seed=seed,
                                      overrides=config, targets_dir=targets_dir)
        self._attach(run, None)

    def _attach(self, run: Run, agent: Learner | None, policy: str = "latest") -> None:
        self.run = run
        self._policy = policy  # which of the run's policies the agent holds ("best" after load(policy="best"))
        self.config = TrainConfig.from_json(run.config())
        self.target = run.target()
        if agent is None:
            with torch_state_kept():
                torch.manual_seed(self.config.seed)
                agent = Learner(self.config, self.target)
        self.agent = agent
        self._trainer: Trainer | str | None = None  # the learn() in progress ("starting" before its Trainer exists)
        self._stop_early = False
        self._lock = threading.Lock()

    # -- what it is --------------------------------------------------------------------------------------------
    @property
    def run_dir(self) -> Path:
        """The run folder."""
        return self.run.path

    @property
    def env_steps(self) -> int:
        """Env steps the current policy has trained for."""
        return int(self.agent.counters["env_steps"])

    def metrics(self) -> list[dict]:
        """The run's training evaluations (metrics.jsonl), oldest first."""
        return self.run.metrics()

    def __repr__(self) -> str:
        return (f"FMax(env={self.config.env!r}, target={self.config.target_name!r}, "
                f"divergence={self.config.divergence!r}, run_dir={str(self.run_dir)!r}, env_steps={self.env_steps})")

    # -- training ----------------------------------------------------------------------------------------------
    def learn(self, minutes: float | None = None, env_steps: int | None = None, progress: bool = True) -> FMax:
        """Continue the run from its newest checkpoint for `minutes` more minutes or `env_steps` more env steps
        (both: whichever comes first), as `train --resume --minutes M` does; each call trains that much again.
        Neither: train to the run's own budget (a new FMax's: its `minutes` / `env_steps`, else DEFAULT_MINUTES),
        and a run that has spent it raises UserError. `progress=False` drops the progress bar (for logs). Returns
        self.

        The rule is every way in's (fmax.config.with_budget); the run's config then records its budget counted from
        its start, so a later `learn()` or `smm-studio train --run-dir RUN --resume` without one finishes it.
        """
        with self._lock:
            if self._trainer is not None:
                raise UserError(f"run {str(self.run_dir)!r} is already learning (in another thread)")
            self._trainer = "starting"  # claims the run until the trainer exists
        bar = None
        try:
            with torch_state_kept():  # one block: the trainer's thread count must hold while it trains
                trainer = Trainer(self.run, resume=True, minutes=minutes, env_steps=env_steps)
                if progress:
                    trainer.on_progress = bar = progress_bar(trainer.config)
                with self._lock:
                    stop_early = self._stop_early
                    self._trainer = trainer
                if stop_early:
                    trainer.request_stop()
                trainer.train()
        finally:
            if bar is not None:
                bar.close()
            with self._lock:
                self._trainer, self._stop_early = None, False
        self.config, self.agent, self._policy = trainer.config, trainer.agent, "latest"
        return self

    def stop(self) -> bool:
        """Ask a `learn` running in another thread to checkpoint and return soon. False when none is running."""
        with self._lock:
            if self._trainer is None:
                return False
            if isinstance(self._trainer, Trainer):
                self._trainer.request_stop()
            else:  # still loading its checkpoint: stop as soon as it starts
                self._stop_early = True
            return True

    # -- using the policy --------------------------------------------------------------------------------------
    def evaluate(self, episodes: int = 20, deterministic: bool = False, seed: int = 12345,
                 radius: float | None = None, draws: int = 1) -> dict:
        """Roll out `episodes` episodes of the current policy (all at once) and measure their match to the target:
        precision and recall at `radius` (default: the run's), kNN KL both ways, Chamfer, and the env's task
        metrics (Pusher Push, Fetch Push). `draws` > 1 averages that many independent draws of `episodes` (each
        draw's own metrics under "per_draw"). Seeded: the same call gives the same numbers."""
        for name, value in (("episodes", episodes), ("draws", draws)):
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise UserError(f"{name} must be an integer >= 1, got {value!r}")
        metrics, _ = evaluate_agent(self.agent, self.target, episodes, deterministic, seed, radius, draws)
        return metrics

    def predict(self, obs: np.ndarray, deterministic: bool = False) -> np.ndarray:
        """Actions in [-1, 1]^act_dim for env observations: one observation [obs_dim] gives [act_dim], a batch
        [n, obs_dim] gives [n, act_dim]. Stochastic (the policy the state marginal was matched with) unless
        `deterministic`. A policy mixture (config policy_mixture) keeps one member per batch row: a row whose
        time entry t/T is 0 starts an episode and draws its member, which acts until that row's next start."""
        obs = np.asarray(obs, np.float32)
        obs_dim = self.agent.spec.obs_dim
        if obs.shape[-1:] != (obs_dim,) or obs.ndim not in (1, 2):
            raise UserError(f"observations for {self.config.env} must have shape [{obs_dim}] or [n, {obs_dim}], "
                            f"got {list(obs.shape)}")
        actions = self.agent.act(np.ascontiguousarray(obs.reshape(-1, obs_dim)), deterministic)
        return actions[0] if obs.ndim == 1 else actions

    def make_env(self, **kwargs) -> gym.Env:
        """A gymnasium env of this run's env with the target's horizon, e.g. `make_env(render_mode="rgb_array")`;
        `predict` acts on its observations."""
        from smm_studio.envs import gym_id

        return gym.make(gym_id(self.config.env), horizon=self.config.horizon, **kwargs)

    # -- files -------------------------------------------------------------------------------------------------
    def save(self, path: str | os.PathLike) -> Path:
        """Copy the run folder (config, target, checkpoints, metrics, TensorBoard logs) to `path`, a new folder;
        `FMax.load(path)` continues from it. The run itself is always saved: `learn` checkpoints it as it goes and
        when it returns."""
        path = Path(path)
        if path.resolve() == self.run_dir.resolve():
            return path
        if path.exists():
            raise UserError(f"cannot save to {str(path)!r}: it already exists")
        with self._lock:
            if self._trainer is not None:
                raise UserError(f"run {str(self.run_dir)!r} is learning; save it when learn() has returned")
            path.parent.mkdir(parents=True, exist_ok=True)
            staging = Path(tempfile.mkdtemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp"))
            try:
                shutil.copytree(self.run_dir, staging, dirs_exist_ok=True)
                os.rename(staging, path)  # all or nothing: a crash leaves only the hidden staging folder
            except BaseException:
                shutil.rmtree(staging, ignore_errors=True)
                raise
        return path

    @classmethod
    def load(cls, run_dir: str | os.PathLike, policy: str = "latest") -> FMax:
        """The agent of a run folder (made by FMax, `smm-studio train` or the studio): `policy="latest"` is its
        newest good checkpoint, `"best"` the policy of its best evaluation (its task's own figure first where the env
        has a task, then the match: `smm_studio.envs.evaluation_rank`). `learn` on a loaded agent
        continues the run from its newest checkpoint (with either policy)."""
        check_policy(policy)
        run = Run(run_dir)
        run.config()  # a clear error when this is not a run folder
        self = cls.__new__(cls)
        if policy == "latest" and not checkpoint_paths(run.checkpoints_dir):
            self._attach(run, None)  # made but never trained: a fresh agent, as FMax(...) gives
            return self
        with torch_state_kept():
            agent = load_agent(run.path, policy)
        self._attach(run, agent, policy)
        return self

    def export(self, path: str | os.PathLike | None = None, format: str = "onnx", *, stochastic: bool = False,
               episodes: int | None = None, seed: int = 12345) -> Path:
        """Write the policy as a model that runs without smm-studio and return its path: `format` "onnx"
        (onnxruntime, needs the `export` extra) or "torchscript" (libtorch). `path` must end in .onnx or .pt
        (default: RUN/export/policy-latest.onnx, or policy-best after `load(policy="best")`); path.json beside it
        says what the model takes and gives (the same JSON is inside the model).

        The model maps the env's raw observations [n, obs_dim] float32 to the actions the env takes [n, act_dim]
        (observation scaling inside): deterministically, tanh of the policy's mean, as `predict(obs,
        deterministic=True)`; or, with `stochastic`, the policy's own sample tanh(mean + std * noise) from a second
        input `noise` [n, act_dim] of standard normal draws (default path: policy-...-stochastic.onnx). Before
        writing, `episodes` episodes (default: the run's eval_episodes) of that policy are evaluated at `seed` (as
        `evaluate(deterministic=not stochastic)`); the metadata's "evaluation" holds the figures. Both files are
        written to temp files and renamed."""
        from smm_studio.export import (check_exportable, check_format, export_metadata, exported_module, model_bytes,
                                       output_path, write_export)

        check_format(format)
        if episodes is not None and (isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1):
            raise UserError(f"episodes must be an integer >= 1, got {episodes!r}")
        check_exportable(self.run)
        path = output_path(self.run, self._policy, format, path, stochastic)
        module = exported_module(self.agent, stochastic)
        metrics, _ = evaluate_agent(self.agent, self.target, episodes or self.config.eval_episodes,
                                    deterministic=not stochastic, seed=seed)
        metadata = export_metadata(self.agent, self.run, self._policy, format, {"seed": seed} | metrics, stochastic)
        return write_export(path, model_bytes(module, format, metadata), metadata)


class FMaxReward(gym.Wrapper):
    """Give any gymnasium env the reward of a trained run's discriminator, so another library's algorithm
    (stable-baselines3, CleanRL, ...) can match the run's target with it.

    ```python
    env = FMaxReward(gym.make("smm_studio/PointMass-v0", horizon=120), "runs/demo")
    stable_baselines3.SAC("MlpPolicy", env).learn(5000)
    ```

    The reward of a step is the run's f-MAX reward of the state it reaches, reward_scale * r(logit) with the
    run's divergence, from the discriminator of its newest checkpoint (a fixed reward, the discriminator is not
    trained further); the env's own reward is kept in info["env_reward"]. The matched features come from
    info["features"] (every smm-studio env sets them) or from `features(env, obs, info) -> [d]` for other envs;
    they must be the run's feature columns (`FMax.load(run_dir).target.feature_names`).
    """

    def __init__(self, env: gym.Env, run_dir: str | os.PathLike, features=None):
        super().__init__(env)
        with torch_state_kept():
            self.agent = load_agent(run_dir, "latest")
        self.feature_names = self.agent.spec.feature_names
        self._features = features

    def step(self, action):
        obs, env_reward, terminated, truncated, info = self.env.step(action)
        if self._features is not None:
            features = self._features(self.env, obs, info)
        elif "features" in info:
            features = info["features"]
        else:
            raise UserError("FMaxReward needs the state's matched features: this env sets no info['features'], so "
                            "pass features=callable(env, obs, info)")
        features = np.asarray(features, np.float32).reshape(-1)
        if features.shape != (len(self.feature_names),):
            raise UserError(f"FMaxReward: the run matches {len(self.feature_names)} features "
                            f"({', '.join(self.feature_names)}), got {features.shape[0]}")
        with torch.no_grad():
            reward = float(self.agent.rewards(torch.from_numpy(features)[None])[0])
        return obs, reward, terminated, truncated, {**info, "env_reward": env_reward}
