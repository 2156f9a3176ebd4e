"""The f-MAX training loop, top to bottom: collect with the policy, fit the discriminator, update SAC on rewards
recomputed from the current discriminator, evaluate, snapshot, checkpoint.

Only the run store connects this module to the outside: it reads config.json and target.npz from a run folder and
writes status, metrics, marginal snapshots and checkpoints there.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import copy
import gc
import math
import os
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Callable

import numpy as np
import torch

from smm_studio.common import UserError
from smm_studio.envs import evaluation_rank, get_spec, make_vector_env, renders_frames, task_metrics, task_of
from smm_studio.fmax.buffer import ReplayBuffer
from smm_studio.fmax.config import TrainConfig, with_budget
from smm_studio.fmax.discriminator import Discriminator, DiscriminatorTrainer
from smm_studio.fmax.divergences import bound_logits, get_divergence
from smm_studio.fmax.mixture import PolicyMixture
from smm_studio.fmax.sac_fast import FastSAC, wide_dtype
from smm_studio.fmax.support import support_excess, support_trees
from smm_studio.metrics import TargetIndex
from smm_studio.runs.checkpoint import load_best_policy, load_latest_checkpoint, save_best_policy, save_checkpoint
from smm_studio.runs.store import Run, check_policy
from smm_studio.targets import Target


class Learner:
    """Everything a run learns: SAC, the discriminator, the replay buffer and the counters; save/load as one."""

    def __init__(self, config: TrainConfig, target: Target):
        spec = get_spec(config.env)
        self.config = config
        self.spec = spec
        self.divergence = get_divergence(config.divergence)
        self.obs_scale = torch.tensor(spec.obs_scale or (1.0,) * spec.obs_dim, dtype=torch.float32)
        self.target_samples = torch.as_tensor(target.samples, dtype=torch.float32)
        self.sac = FastSAC(spec.obs_dim, spec.act_dim, tuple(config.hidden), config.lr, config.gamma, config.tau,
                           config.temperature, config.auto_temperature, config.target_entropy_per_dim * spec.act_dim,
                           wide_dtype(config.matmul_precision))
        std = self.target_samples.std(0).clamp_min(1e-3)
        self.disc = Discriminator(self.target_samples.mean(0), std, config.disc_hidden, config.disc_blocks,
                                  config.logit_clamp)
        self.disc_trainer = DiscriminatorTrainer(self.disc, config.disc_lr, config.grad_pen_weight,
                                                 config.grad_pen_batch,
                                                 config.metric_radius if config.grad_pen_per_radius else 1.0,
                                                 seed=config.seed, grad_pen_every=config.grad_pen_every)
        # The discriminator SAC's rewards come from: a copy taken between phases while the live one is fitted on a
        # thread of its own (config.parallel_discriminator), else the live one.
        self.reward_disc = copy.deepcopy(self.disc) if config.parallel_discriminator else self.disc
        self.support_trees = None  # [(columns, KD-tree of the target's samples there, radius)], built on first use
        self.buffer = ReplayBuffer(config.buffer_size, spec.obs_dim, spec.act_dim, spec.feature_dim)
        self.counters = {"env_steps": 0, "sac_updates": 0, "disc_updates": 0, "wall_s": 0.0, "evals": 0}
        # The run's policy: the learning one, or a moving average of it (config.policy_average_steps).
        self.policy_average = None
        if config.policy_average_steps is not None:
            self.policy_average = copy.deepcopy(self.sac.policy).requires_grad_(False)
        self.policy_average_count = 0  # averaging steps so far
        # What evaluations and users act with, when config.policy_mixture: the policy at each of the last evaluations.
        self.mixture = None if config.policy_mixture is None else PolicyMixture(self.sac.policy, config.policy_mixture)

    @property
    def policy(self):
        """The run's policy: what evaluations, `eval`, `render` and `predict` act with (not collection)."""
        return self.sac.policy if self.policy_average is None else self.policy_average

    def scale_obs(self, obs: np.ndarray) -> torch.Tensor:
        """The networks' input for raw env observations [..., obs_dim] (config.observe_time: time entry or 0)."""
        scaled = torch.from_numpy(obs) / self.obs_scale
        if not self.config.observe_time:
            scaled[..., -1] = 0.0
        return scaled

    def act(self, obs: np.ndarray, deterministic: bool = False, mixture: bool = True) -> np.ndarray:
        """The run's batched actions [n, act_dim] for raw env observations [n, obs_dim]: its policy's, or with
        config.policy_mixture (unless not `mixture`) its mixture's once it has a member (a row whose time entry is 0
        starts an episode and draws that episode's member)."""
        if mixture and self.mixture is not None and self.mixture.members:
            episode_start = torch.from_numpy(obs[:, -1] == 0)
            return self.mixture.act(self.scale_obs(obs), episode_start, deterministic).numpy()
        return self.policy.act(self.scale_obs(obs), deterministic).numpy()

    def explore(self, obs: np.ndarray) -> np.ndarray:
        """The learning policy's stochastic actions, for collection."""
        return self.sac.policy.act(self.scale_obs(obs)).numpy()

    def anneal(self, budget_spent: float) -> None:
        """Set the learning rates and a fixed temperature for this fraction of the budget spent
        (config.anneal_start; nothing when it is None)."""
        config = self.config
        if config.anneal_start is None:
            return
        ramp = max(0.0, (min(budget_spent, 1.0) - config.anneal_start) / (1.0 - config.anneal_start))
        lr_factor = 1.0 + (config.lr_final_fraction - 1.0) * ramp
        self.sac.set_learning_rate(config.lr * lr_factor)
        self.disc_trainer.set_learning_rate(config.disc_lr * lr_factor)
        if not config.auto_temperature:
            temperature = config.temperature * (1.0 + (config.temperature_final_fraction - 1.0) * ramp)
            self.sac.log_alpha.data.fill_(math.log(temperature))

    @torch.no_grad()
    def update_policy_average(self, env_steps: int) -> None:
        """Move the averaged policy towards the learning one after `env_steps` more env steps of training:
        weight 1 - e^(-env_steps / policy_average_steps), or 1/n at the n-th step while that is more (a uniform
        average of the steps so far, so the random initial policy weighs nothing after the first)."""
        if self.policy_average is None:
            return
        self.policy_average_count += 1
        weight = max(-math.expm1(-env_steps / self.config.policy_average_steps), 1.0 / self.policy_average_count)
        torch._foreach_lerp_(list(self.policy_average.parameters()), list(self.sac.policy.parameters()), weight)

    def rewards(self, next_features: torch.Tensor) -> torch.Tensor:
        """SAC's rewards for transitions into `next_features`: the divergence's reward of the discriminator logit."""
        logits = self.reward_disc.logits_eval(next_features)
        rewards = self.divergence.reward(bound_logits(logits, self.config.reward_logit_min,
                                                      self.config.reward_logit_max))
        if self.config.support_radius is not None or self.config.group_support_radius is not None:
            excess = self.support_excess(next_features)
            off = excess > 0
            rewards[off] = self.config.off_support_reward - self.config.off_support_slope * excess[off]
        return self.config.reward_scale * rewards

    def n_step_returns(self, batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        """The discounted reward sums of a `ReplayBuffer.sample_n_step` batch, and the mean reward of the rows they
        sum. Each buffer row's reward is computed once however many returns share it."""
        rows, inverse = torch.unique(batch["rows"], return_inverse=True)
        row_rewards = self.rewards(self.buffer.data["next_features"][rows])[inverse]
        weights = batch["weights"]
        return (row_rewards * weights).sum(1), row_rewards[weights > 0].mean()

    def fit_discriminator(self, batches: list[tuple[torch.Tensor, torch.Tensor]],
                          accuracy_cap: float | None = None) -> dict[str, torch.Tensor]:
        """One discriminator update per (target, policy) minibatch pair, skipped on a pair it classifies above
        `accuracy_cap`; the last update's statistics, and with the config's cap the share of the pairs skipped."""
        stats: dict[str, torch.Tensor] = {}
        skipped = 0.0
        for target, policy in batches:
            stats = self.disc_trainer.update(target, policy, accuracy_cap)
            skipped += float(stats.pop("skipped"))
        if stats and self.config.disc_accuracy_cap is not None:
            stats["disc_skipped_share"] = torch.tensor(skipped / len(batches))
        return stats

    def refresh_reward_disc(self) -> None:
        """Copy the live discriminator into the rewards' one (when they differ: config.parallel_discriminator)."""
        if self.reward_disc is not self.disc:
            self.reward_disc.load_state_dict(self.disc.state_dict())

    def support_excess(self, features: torch.Tensor) -> torch.Tensor:
        """How far each state lies outside the target's support: the sum over the support tests (the joint's within
        support_radius of a target sample, each feature group's within group_support_radius of that group's
        samples) of the distance past the test's radius; 0 on the support (elsewhere p_target = 0)."""
        if self.support_trees is None:
            self.support_trees = support_trees(self.config, self.target_samples.numpy(), self.spec.feature_names)
        return torch.from_numpy(support_excess(self.support_trees, features.numpy())).float()

    # -- checkpoint state ------------------------------------------------------------------------------------
    def state_dict(self) -> dict:
        state = {
            "sac": self.sac.state_dict(),
            "disc": self.disc.state_dict(),
            "optimizers": {k: o.state_dict() for k, o in self.sac.optimizers().items()}
            | {"disc": self.disc_trainer.optim.state_dict()},
            "buffer": self.buffer.state_dict(),
            "counters": dict(self.counters),
            "torch_rng": torch.get_rng_state(),
            "disc_rng": self.disc_trainer.generator.get_state(),
        }
        if self.policy_average is not None:
            state["policy_average"] = self.policy_average.state_dict()
            state["policy_average_count"] = self.policy_average_count
        if self.mixture is not None:
            state["mixture"] = self.mixture.state_dict()
        return state

    def load_state_dict(self, state: dict) -> None:
        self.sac.load_state_dict(state["sac"])
        self.disc.load_state_dict(state["disc"])
        for name, optim in self.sac.optimizers().items():
            optim.load_state_dict(state["optimizers"][name])
        self.disc_trainer.optim.load_state_dict(state["optimizers"]["disc"])
        self.buffer.load_state_dict(state["buffer"])
        self.counters = dict(state["counters"])
        torch.set_rng_state(state["torch_rng"])
        if "disc_rng" in state:  # checkpoints from before the discriminator had its own stream keep its seed's
            self.disc_trainer.generator.set_state(state["disc_rng"])
        self.refresh_reward_disc()
        if self.policy_average is not None:  # a checkpoint from before averaging starts it from the policy
            self.policy_average.load_state_dict(state.get("policy_average", self.sac.policy.state_dict()))
            self.policy_average_count = state.get("policy_average_count", 1)
        if self.mixture is not None and "mixture" in state:  # from a checkpoint without one it starts empty
            self.mixture.load_state_dict(state["mixture"])


BEST_KEYS = ("env_steps", "precision", "recall", "kl_target_policy", "kl_policy_target")
"""What a run keeps of its best evaluation (best_policy.pt, status) on every env: when it was, its match and what
the match score reads (best_keys adds the task's headline)."""


def best_keys(env: str) -> tuple[str, ...]:
    """BEST_KEYS and, where env `env` has a task, its headline figure: all that envs.evaluation_rank reads."""
    task = task_of(env)
    return BEST_KEYS if task is None else BEST_KEYS + (task.headline,)


def load_agent(run_dir: str | Path, policy: str = "latest") -> Learner:
    """The agent of a run at its newest good checkpoint, or (policy="best") with the policy of its best
    evaluation (envs.evaluation_rank) (`counters["env_steps"]` then says when that was)."""
    check_policy(policy)
    run = Run(run_dir)
    agent = Learner(TrainConfig.from_json(run.config()), run.target())
    if policy == "best":
        best = load_best_policy(run.checkpoints_dir)
        if best is None:
            raise UserError(f"run {str(run.path)!r} has no evaluated policy yet")
        agent.policy.load_state_dict(best["policy"])
        if agent.mixture is not None and "mixture" in best:
            agent.mixture.load_state_dict(best["mixture"])
        agent.counters["env_steps"] = best["env_steps"]
        return agent
    found = load_latest_checkpoint(run.checkpoints_dir)
    if found is None:
        raise UserError(f"run {str(run.path)!r} has no usable checkpoint yet")
    agent.load_state_dict(found[1])
    return agent


def rollout_features(agent: Learner, episodes: int, deterministic: bool, seed: int,
                     frame_path: Path | None = None, mixture: bool = True) -> np.ndarray:
    """Matched features of full episodes, [episodes, horizon, d], all episodes stepped as one batch. `seed` seeds
    the episodes' starts and the action noise, on a forked torch RNG: the caller's random streams are untouched.
    With frame_path (MuJoCo envs), the first episode's final state is rendered there as a JPEG. `mixture` False:
    the run's policy alone, not its mixture (config.policy_mixture)."""
    env = make_vector_env(agent.config.env, episodes, agent.config.horizon, agent.config.env_threads)
    obs = env.reset(seed=seed)
    states = []
    done = False
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        while not done:
            obs, done = env.step(agent.act(obs, deterministic, mixture))
            states.append(env.features())
    if frame_path is not None:
        save_frame(env, frame_path)
    env.close()
    return np.stack(states, axis=1)


def save_frame(env, path: Path) -> None:
    import imageio.v3 as iio

    from smm_studio.envs.frames import FrameRenderer
    from smm_studio.files import atomic_write_bytes

    with FrameRenderer(env.spec.name, width=320, height=240) as renderer:
        frame = renderer.render(env, 0)
    atomic_write_bytes(path, iio.imwrite("<bytes>", frame, extension=".jpg", quality=85))


@contextlib.contextmanager
def frozen_gc():
    """Keep Python's cyclic garbage collector off every object that exists now (torch's modules, the networks, the
    envs: all live as long as the loop). The loop's short-lived tensors still trigger collections, and without this
    each one re-traverses those objects: ~10% of a small-network SAC update (benchmarks/sac_throughput.py)."""
    gc.collect()
    gc.freeze()
    try:
        yield
    finally:
        gc.unfreeze()


class BudgetSpentError(UserError):
    """A run resumed with no budget left and none given: training it would do nothing."""


def open_tensorboard(tb_dir: Path, purge_step: int):
    """A SummaryWriter whose event file TensorBoard reads after every file already in tb_dir.

    TensorBoard reads a directory's files in name order, and a name is (whole seconds, host, pid, a per-process
    counter): a writer opened in the same second as the last one can sort before it (counter "10" < "9"), and then
    the older file's purge hides the newer events. Waiting for the next second (at most one) keeps the order.
    """
    from torch.utils.tensorboard import SummaryWriter

    stamps = [int(p.name.split(".")[3]) for p in Path(tb_dir).glob("events.out.tfevents.*")
              if p.name.split(".")[3].isdigit()]
    wait = max(stamps, default=0) + 1 - time.time()
    if 0 < wait <= 2:  # a longer wait means a clock set back, which waiting cannot mend
        time.sleep(wait)
    return SummaryWriter(str(tb_dir), purge_step=purge_step)


class Trainer:
    """Runs one run folder's training until its budget is spent or it is asked to stop: `request_stop()` from any
    thread, or SIGTERM/SIGINT when `train()` runs in the main thread (signal handlers can only be set there).

    torch's global state: construction sets the intra-op thread count (config.threads) and seeds torch's global RNG
    (config.seed, or the checkpoint's RNG state when resuming); `train()` freezes Python's garbage collector over
    the loop's long-lived objects and unfreezes it on return. `smm_studio.FMax` restores the first two afterwards.

    `minutes` / `env_steps`: train this much more from the checkpoint it resumes from (from the start without
    one), whatever the run's budget was (fmax.config.with_budget); config.json then records the new budget. Without
    them it trains to the run's own budget, and a resumed run that has spent it raises BudgetSpentError before
    anything in the run is changed.
    """

    def __init__(self, run: Run, resume: bool = False, on_progress: Callable[[dict, dict | None], None] | None = None,
                 minutes: float | None = None, env_steps: int | None = None):
        self.run = run
        self.config = TrainConfig.from_json(run.config())
        self.config.validate()
        self.target = run.target()
        self.target_index = TargetIndex(self.target.samples, self.config.knn_k, self.target.stroke_labels,
                                        self.target.stroke_names)  # reused by every evaluation
        torch.set_num_threads(self.config.threads)
        torch.manual_seed(self.config.seed)
        self.agent = Learner(self.config, self.target)
        self.env = make_vector_env(self.config.env, self.config.num_envs, self.config.horizon,
                                   self.config.env_threads)
        self.rng = np.random.default_rng(self.config.seed)
        self.on_progress = on_progress
        self.disc_thread: concurrent.futures.ThreadPoolExecutor | None = None  # config.parallel_discriminator's
        self.disc_pending: concurrent.futures.Future | None = None  # the phase's updates running there
        self.disc_stats: dict[str, torch.Tensor] = {}  # of the newest finished discriminator updates
        self.stop_requested = False
        self.resumed_from = None
        self.best: dict | None = None  # best_keys of the best evaluation so far (envs.evaluation_rank)
        self._tensorboard = None  # SummaryWriter, opened at the first evaluation
        if resume:
            found = load_latest_checkpoint(run.checkpoints_dir)
            if found is not None:
                self.resumed_from, state = found
                self.agent.load_state_dict(state)
                self.rng.bit_generator.state = state["np_rng"]
        if minutes is not None or env_steps is not None:  # a budget given now: that much more from here
            self.config = self.agent.config = with_budget(self.config, minutes, env_steps, self.agent.counters)
            self.config.validate()
            run.write_config(self.config.to_json())
        elif resume and not self._budget_left():
            counters, config = self.agent.counters, self.config
            budget = f"{config.env_steps} env steps" if config.env_steps is not None else f"{config.minutes:g} minutes"
            raise BudgetSpentError(f"run {str(run.path)!r} has already spent its budget ({budget}): it has trained "
                                   f"{counters['env_steps']} env steps in {counters['wall_s'] / 60:.2f} minutes; "
                                   f"give minutes or env steps to train it on")
        if resume:
            run.truncate_metrics(self.agent.counters["env_steps"])  # 0 when no checkpoint: starting over
            try:
                best = load_best_policy(run.checkpoints_dir)
            except UserError as exc:  # the next evaluation writes a new one
                print(f"warning: {exc}", file=sys.stderr)
                best = None
            if best is not None:
                self.best = self._best_record(best)
        self._start_env_steps = self.agent.counters["env_steps"]

    def _best_record(self, best: dict) -> dict | None:
        """The ranked record of a stored best policy. Runs from before a key was kept (the KLs; a task's headline)
        stored less: what is missing comes from the metrics row of that evaluation, when it is still there."""
        keys = best_keys(self.config.env)
        if all(k in best for k in keys):
            return {k: best[k] for k in keys}
        row = next((r for r in self.run.metrics() if r["env_steps"] == best["env_steps"]), None)
        return None if row is None else {k: row[k] for k in keys}

    def request_stop(self, *_) -> None:
        """Ask `train()` to checkpoint and return after its current iteration (safe from any thread; also the
        SIGTERM/SIGINT handler)."""
        self.stop_requested = True

    def _budget_left(self) -> bool:
        return self.budget_spent() < 1.0

    def budget_spent(self) -> float:
        """The fraction of the budget spent: of its env steps or its minutes, whichever is nearer its end."""
        counters, config = self.agent.counters, self.config
        spent = [0.0]
        if config.env_steps is not None:
            spent.append(counters["env_steps"] / config.env_steps)
        if config.minutes is not None:
            spent.append(counters["wall_s"] / (config.minutes * 60))
        return max(spent)

    def _status(self, state: str, **extra) -> None:
        counters = self.agent.counters
        self.run.write_status(state, pid=os.getpid(), env_steps=counters["env_steps"], wall_s=counters["wall_s"],
                              best=self.best,
                              sac_wide_matmuls="bfloat16" if self.agent.sac.bfloat16_layers else "float32",
                              total_env_steps=self.config.env_steps,
                              deadline_s=self.config.minutes * 60 if self.config.minutes else None, **extra)

    def checkpoint(self) -> None:
        self.wait_for_discriminator()
        state = self.agent.state_dict() | {"np_rng": self.rng.bit_generator.state}
        save_checkpoint(self.run.checkpoints_dir, self.agent.counters["env_steps"], state)

    def collect(self, obs: np.ndarray, steps: int, random: bool) -> np.ndarray:
        """Step the vector env for `steps` transitions (rounded up to whole batches) into the buffer."""
        agent, env = self.agent, self.env
        for _ in range(-(-steps // env.num_envs)):
            if random:
                action = self.rng.uniform(-1, 1, (env.num_envs, agent.spec.act_dim)).astype(np.float32)
            else:
                action = agent.explore(obs)
            next_obs, truncated = env.step(action)
            agent.buffer.add(obs=agent.scale_obs(obs), action=torch.from_numpy(action),
                             next_obs=agent.scale_obs(next_obs),
                             next_features=torch.from_numpy(env.features()).float(),
                             last=torch.full((env.num_envs,), truncated))
            agent.counters["env_steps"] += env.num_envs
            obs = env.reset(object_starts=self.object_starts()) if truncated else next_obs
        return obs

    def object_starts(self) -> np.ndarray | None:
        """The next training episodes' object starts for env.reset (config.object_start_fraction): in a random
        object_start_fraction of the envs a random target sample's object x, y plus Gaussian jitter, NaN (the
        env's own start) in the others; None when the fraction is 0."""
        config, columns = self.config, self.agent.spec.object_columns
        if config.object_start_fraction == 0:
            return None
        n = config.num_envs
        samples = self.agent.target_samples.numpy()[:, list(columns)]
        starts = samples[self.rng.integers(len(samples), size=n)] + self.rng.normal(0.0, config.object_start_noise,
                                                                                   (n, 2))
        starts[self.rng.random(n) >= config.object_start_fraction] = np.nan
        return starts

    def disc_batches(self, updates: int) -> list[tuple[torch.Tensor, torch.Tensor]]:
        """`updates` (target, policy) minibatch pairs for the discriminator, drawn now: on its own thread it runs
        while collection writes the buffer."""
        agent, config = self.agent, self.config
        targets = agent.target_samples
        recent = (None if config.disc_recent_episodes is None
                  else config.disc_recent_episodes * config.num_envs * config.horizon)
        batches = []
        for _ in range(updates):
            policy = (agent.buffer.sample_features(config.disc_batch) if recent is None else
                      agent.buffer.sample_recent_features(config.disc_batch, recent))
            batches.append((targets[torch.randint(0, len(targets), (config.disc_batch,))], policy))
        return batches

    def wait_for_discriminator(self) -> None:
        """Return once the discriminator updates running on its thread are done (now if none are)."""
        if self.disc_pending is not None:
            self.disc_stats, self.disc_pending = self.disc_pending.result(), None

    def train_phase(self, disc_updates: int) -> dict[str, torch.Tensor]:
        """The discriminator's `disc_updates`, then SAC's. With config.parallel_discriminator the discriminator's run
        on their thread while SAC's run here on rewards of the discriminator as the previous phase's updates left
        it: both cores busy, a lag of one phase. A trainer's first phase (a run's start, or a resume) has no
        previous one and runs them first."""
        agent, config = self.agent, self.config
        self.wait_for_discriminator()
        agent.anneal(self.budget_spent())
        batches = self.disc_batches(disc_updates)
        cap = config.disc_accuracy_cap if agent.counters["env_steps"] >= config.disc_accuracy_cap_from else None
        threaded = config.parallel_discriminator and bool(self.disc_stats)
        if not threaded:
            self.disc_stats = agent.fit_discriminator(batches, cap)
        agent.refresh_reward_disc()
        if threaded:
            if self.disc_thread is None:
                self.disc_thread = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="discriminator")
            self.disc_pending = self.disc_thread.submit(agent.fit_discriminator, batches, cap)
        agent.counters["disc_updates"] += disc_updates
        if config.sac_updates_per_iter == 0:
            return dict(self.disc_stats)
        # All of this phase's minibatches at once: one discriminator pass for every reward (it is fixed here).
        rows = config.sac_updates_per_iter * config.sac_batch
        if config.n_step == 1:
            batch = agent.buffer.sample(rows)
            rewards = agent.rewards(batch["next_features"])
            mean_reward = rewards.mean()
        else:
            batch = agent.buffer.sample_n_step(rows, config.n_step, config.gamma)
            rewards, mean_reward = agent.n_step_returns(batch)
        stats = self.disc_stats | self.sac_updates(batch, rewards)
        agent.update_policy_average(config.steps_per_iter)
        stats["mean_reward"] = mean_reward
        return stats

    def sac_updates(self, batch: dict[str, torch.Tensor], rewards: torch.Tensor) -> dict[str, torch.Tensor]:
        """One SAC update per `sac_batch` rows of a phase's replay sample; the last update's statistics."""
        config, stats = self.config, {}
        discount = batch.get("discount")  # n-step returns: gamma^k per row
        for i in range(len(rewards) // config.sac_batch):
            part = slice(i * config.sac_batch, (i + 1) * config.sac_batch)
            stats = self.agent.sac.update(batch["obs"][part], batch["action"][part], rewards[part],
                                          batch["next_obs"][part], None if discount is None else discount[part])
            self.agent.counters["sac_updates"] += 1
        return stats

    def evaluate(self, stats: dict[str, torch.Tensor]) -> dict:
        agent, config = self.agent, self.config
        counters = agent.counters
        frame = self.run.frame_path() if config.render_frames and renders_frames(config.env) else None
        # Seeded by the run's seed and env steps, not from training's random streams: how often and how much a run
        # evaluates does not change what it learns.
        seed = int(np.random.SeedSequence([config.seed, counters["env_steps"]]).generate_state(1)[0] >> 1)
        rollouts, figures = self.evaluate_policy(seed, frame)
        features = rollouts.reshape(-1, rollouts.shape[-1])
        row = {"env_steps": counters["env_steps"], "sac_updates": counters["sac_updates"],
               "disc_updates": counters["disc_updates"], "wall_s": round(counters["wall_s"], 3)} | figures
        row |= {k: float(v) for k, v in stats.items()}
        row["temperature"] = float(agent.sac.log_alpha.detach().exp())
        row["lr"] = agent.sac.q_optim.param_groups[0]["lr"]
        counters["evals"] += 1
        self.run.append_metrics(row)
        self._write_tensorboard(row)
        if self.best is None or evaluation_rank(config.env, row) > evaluation_rank(config.env, self.best):
            self.best = {k: row[k] for k in best_keys(config.env)}
            mixture = {} if agent.mixture is None else {"mixture": agent.mixture.state_dict()}
            save_best_policy(self.run.checkpoints_dir, {"policy": agent.policy.state_dict(), **mixture, **self.best})
        self.run.save_marginal(counters["env_steps"], features, rollouts,
                               keep_snapshot=counters["evals"] % config.snapshot_every_evals == 0)
        return row

    def evaluate_policy(self, seed: int, frame: Path | None) -> tuple[np.ndarray, dict]:
        """The rollouts [episodes, horizon, d] of the run's policy and their figures (match, mass, task). With a
        mixture (from config.policy_mixture_from env steps on; before, the policy alone and 0 members) the policy
        joins it first and is also evaluated alone on the same episode starts and noise; where
        alone it ranks above the mixture, the mixture keeps only its newer half (the policy alone when that is
        one member; a smaller mixture is evaluated again), so early members leave while the run still improves."""
        agent, config = self.agent, self.config

        def evaluated(mixture: bool, frame_path: Path | None) -> tuple[np.ndarray, dict]:
            rollouts = rollout_features(agent, config.eval_episodes, config.eval_deterministic, seed=seed,
                                        frame_path=frame_path, mixture=mixture)
            figures = self.target_index.metrics(rollouts.reshape(-1, rollouts.shape[-1]), config.metric_radius)
            return rollouts, figures | task_metrics(config.env, rollouts)

        if agent.mixture is None:
            return evaluated(False, frame)
        if agent.counters["env_steps"] < config.policy_mixture_from:
            rollouts, figures = evaluated(False, frame)
            return rollouts, figures | {"mixture_members": 0}
        agent.mixture.add(agent.policy)
        rollouts, figures = evaluated(True, frame)
        if agent.mixture.members > 1:
            alone_frame = None if frame is None else frame.with_name("alone-" + frame.name)
            alone = evaluated(False, alone_frame)
            if evaluation_rank(config.env, alone[1]) > evaluation_rank(config.env, figures):
                agent.mixture.keep_newest(agent.mixture.members // 2)
                if agent.mixture.members == 1:
                    rollouts, figures = alone
                    if alone_frame is not None:
                        os.replace(alone_frame, frame)
                else:
                    rollouts, figures = evaluated(True, frame)
            if alone_frame is not None:
                alone_frame.unlink(missing_ok=True)
        return rollouts, figures | {"mixture_members": agent.mixture.members}

    def _write_tensorboard(self, row: dict) -> None:
        """The row's numbers as TensorBoard scalars at step env_steps, in RUN/tb/ (flushed: a viewer sees them now)."""
        if self._tensorboard is None:
            # purge_step: a run resumed from an older checkpoint hides the events it is about to write again, as
            # truncate_metrics drops those rows.
            self._tensorboard = open_tensorboard(self.run.tb_dir, purge_step=self._start_env_steps + 1)
        for key, value in row.items():
            if key != "env_steps" and isinstance(value, (int, float)) and not isinstance(value, bool):
                self._tensorboard.add_scalar(key, value, global_step=row["env_steps"])
        self._tensorboard.flush()

    def train(self) -> dict | None:
        """The loop. Returns the last metrics row."""
        config, counters = self.config, self.agent.counters
        # Signals reach only the main thread; elsewhere (a notebook's worker, a server) request_stop() stops it.
        in_main_thread = threading.current_thread() is threading.main_thread()
        previous = ({s: signal.signal(s, self.request_stop) for s in (signal.SIGTERM, signal.SIGINT)}
                    if in_main_thread else {})
        self._status("running")
        obs = self.env.reset(seed=int(self.rng.integers(2**31)), object_starts=self.object_starts())
        self.agent.buffer.end_episodes()  # a resumed run's last episodes stop here: the new ones start afresh
        last_row, stats = None, {}
        last_eval_steps = counters["env_steps"]
        last_checkpoint = time.monotonic()
        clock = time.monotonic()
        try:
            with frozen_gc():
                while self._budget_left() and not self.stop_requested:
                    warming_up = counters["env_steps"] < config.warmup_steps
                    steps = config.warmup_steps - counters["env_steps"] if warming_up else config.steps_per_iter
                    obs = self.collect(obs, steps, random=warming_up)
                    if counters["env_steps"] >= config.warmup_steps:
                        first = counters["sac_updates"] == 0 and counters["disc_updates"] == 0
                        stats = self.train_phase(config.initial_disc_updates if first
                                                 else config.disc_updates(counters["env_steps"]))
                    now = time.monotonic()
                    counters["wall_s"] += now - clock
                    clock = now
                    if stats and counters["env_steps"] - last_eval_steps >= config.eval_every_steps:
                        last_row = self.evaluate(stats)
                        last_eval_steps = counters["env_steps"]
                        self._status("running")
                    if self.on_progress:
                        self.on_progress(counters, last_row)
                    if time.monotonic() - last_checkpoint >= config.checkpoint_every_s:
                        self.checkpoint()
                        last_checkpoint = time.monotonic()
            if stats and last_eval_steps != counters["env_steps"]:
                last_row = self.evaluate(stats)
            self.checkpoint()
            self._status("stopped" if self.stop_requested and self._budget_left() else "finished")
            return last_row
        except BaseException as exc:
            self._status("failed", message=f"{exc.__class__.__name__}: {exc}")
            raise
        finally:
            if self.disc_thread is not None:  # an exception may have left updates running: not past train()
                self.disc_thread.shutdown(wait=True)
                self.disc_thread, self.disc_pending = None, None
            for s, handler in previous.items():
                signal.signal(s, handler)
            self.env.close()
            if self._tensorboard is not None:
                self._tensorboard.close()
                self._tensorboard = None
