"""SAC gradient updates per second: this project's trainer against stable-baselines3, side by side, one thread.

Two settings, identical for both: [64]*4 networks with point-mass dims (obs 3, act 2) and [256, 256] with Pusher
Draw dims (obs 18, act 7); batch 256, Adam, twin critics, target update every step, fixed temperature.

- ours: what `sb3.train` does per gradient step, in the trainer's own code: one replay sample for a training phase's
  `sac_updates_per_iter` minibatches (from the `fast` preset), then `SAC.update` on each (`Trainer.sac_updates`).
  Rewards are a fixed tensor from the run's discriminator here, as sb3's are stored ones. ratio_* is ours / sb3.
- ours_trainer: the whole SAC phase of `Trainer.train_phase` (no discriminator updates): ours plus f-MAX's reward
  pass, which recomputes every sampled reward with the current discriminator (work sb3 never does).
  ratio_trainer_* is ours_trainer / sb3.
- ours_update: `SAC.update` alone on ready tensors (what the FLOP bound is about).
- ours_torch: as ours with the C++ kernels off (`SAC.use_kernels = False`: the same update in torch calls), shown
  when the kernels are built, so their gain is visible in the same run.
- ours_float32: as ours with `matmul_precision=float32`, shown where the default ("auto") runs wide layers in
  bfloat16 (CPUs that multiply bfloat16 natively).
- sb3: `stable_baselines3.SAC.train(gradient_steps, batch_size=256)` on a filled replay buffer (its sampling
  included); needs the `bench` extra. Skipped, with a note, when stable-baselines3 is not installed.

Measurements alternate between all of these in one process, with the garbage collector frozen as in the training
loop (`frozen_gc`); the best of `--repeats` is reported (on a shared machine the slow outliers are other processes).
Rates are per second of this thread's CPU time (`time.thread_time`), the cost of the work when it has a core: on a
machine shared with other jobs wall-clock only says how much of a core we were given. `flop_fraction_*`: ours_update
against the FLOP bound, i.e. the multiply-adds of one update's necessary matmuls at the float32 matmul rate measured
here, at the setting's widths, in the same run (bfloat16 layers can take ours_update past it;
`matmul_bf16_gflops_*` is their rate). `phase_flop_fraction_*`: ours_trainer against the bound of the phase's
matmuls, the update's and the reward pass's (each sampled row through the discriminator, `disc_update.forward_macs`,
at the rate of a matmul of the discriminator's width); the pass's support-term queries and sampling are not matmuls
and count against it. `mixed_*` (where wide layers run in bfloat16): the same two bounds with those layers' matmuls
at the bfloat16 rate measured here, the machine's limit for the update as it runs.

    python benchmarks/sac_throughput.py [--json]    # about two minutes
    python benchmarks/sac_throughput.py --smoke     # seconds, checks that it runs
"""

from __future__ import annotations

import argparse
import json
import tempfile
import warnings

import numpy as np
import torch

from cpu_rate import cpu_rate, matmul_rate  # benchmarks/ is on sys.path when run as a script
from disc_update import forward_macs
from smm_studio.fmax.discriminator import EVAL_CHUNK

SETTINGS = {  # name: (env, target, hidden); observation and action sizes come from the env
    "64x4": ("point-mass", "infinity", (64, 64, 64, 64)),
    "256x2": ("pusher-draw", "pusher-sin-trace", (256, 256)),
}
BATCH = 256


def make_trainer(env: str, target: str, hidden: tuple[int, ...] | None, tmp: str, smoke: bool, fill: bool = True,
                 **extra):
    """A real Trainer on a scripted target (fast preset; hidden None keeps the preset's; `extra` config overrides),
    its buffer filled by its own random-action collection."""
    from smm_studio.fmax.presets import preset_config
    from smm_studio.fmax.trainer import Trainer
    from smm_studio.runs import RunStore
    from smm_studio.runs.store import create_run
    from smm_studio.targets import make_scripted

    overrides = dict(sac_batch=BATCH, auto_temperature=False, target_name=target, env_steps=1, **extra)
    if hidden is not None:
        overrides["hidden"] = hidden
    if smoke:
        overrides |= dict(sac_updates_per_iter=2, buffer_size=512, warmup_steps=512, num_envs=8, steps_per_iter=64)
    config = preset_config("fast", env, **overrides)
    run = create_run(RunStore(tmp), config.to_json(), make_scripted(target, n=2000))
    trainer = Trainer(run)
    if fill:
        trainer.collect(trainer.env.reset(seed=0), config.buffer_size, random=True)
    return trainer


def make_sb3(obs_dim: int, act_dim: int, hidden: tuple[int, ...], config, smoke: bool):
    import gymnasium as gym
    from stable_baselines3 import SAC as SB3SAC
    from stable_baselines3.common.logger import configure

    class Box(gym.Env):
        observation_space = gym.spaces.Box(-np.inf, np.inf, (obs_dim,), np.float32)
        action_space = gym.spaces.Box(-1.0, 1.0, (act_dim,), np.float32)

        def reset(self, *, seed=None, options=None):
            return np.zeros(obs_dim, np.float32), {}

        def step(self, action):
            return np.zeros(obs_dim, np.float32), 0.0, False, False, {}

    size = 512 if smoke else config.buffer_size
    model = SB3SAC("MlpPolicy", Box(), learning_rate=config.lr, buffer_size=size, learning_starts=0,
                   batch_size=BATCH, tau=config.tau, gamma=config.gamma, ent_coef=config.temperature,
                   policy_kwargs=dict(net_arch=list(hidden)), device="cpu", seed=0)
    model.set_logger(configure(None, []))
    rb, rng = model.replay_buffer, np.random.default_rng(0)
    rb.observations[:size] = rng.normal(size=(size, 1, obs_dim))
    rb.next_observations[:size] = rng.normal(size=(size, 1, obs_dim))
    rb.actions[:size] = rng.uniform(-1, 1, (size, 1, act_dim))
    rb.rewards[:size] = rng.normal(size=(size, 1))
    rb.full = True
    return model


def matmul_flops(hidden: tuple[int, ...], obs_dim: int, act_dim: int) -> float:
    """FLOPs of one SAC update's necessary matmuls (forward and backward, both critics, batch BATCH)."""
    def macs(sizes):
        return sum(a * b for a, b in zip(sizes[:-1], sizes[1:]))

    pol = [obs_dim, *hidden, 2 * act_dim]
    q = [obs_dim + act_dim, *hidden, 1]
    q_first = q[0] * q[1]
    critic = macs(pol) + 2 * macs(q) * 3 + 2 * (macs(q) - q_first)  # next action, target Q, Q fwd + 2 bwd
    actor = macs(pol) + 2 * macs(q) + 2 * (macs(q) - q_first + act_dim * q[1]) + 2 * macs(pol) - pol[0] * pol[1]
    return 2.0 * BATCH * (critic + actor)


def wide_matmul_flops(hidden: tuple[int, ...], layer_dtypes: list) -> float:
    """The part of `matmul_flops` in the layers that run in bfloat16: a hidden-to-hidden layer's matmul runs 4 times
    in the policy's passes (next action, actor forward, its input and weight gradients) and 6 in each critic's (target,
    forward, weight gradient, input gradient in the critic loss; forward and input gradient in the actor's)."""
    sizes = [None, *hidden]
    macs = sum(sizes[i] * sizes[i + 1] for i, dtype in enumerate(layer_dtypes) if dtype is torch.bfloat16)
    return 2.0 * BATCH * (4 + 2 * 6) * macs


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeats", type=int, default=5, help="alternating measurements of each; best shown")
    parser.add_argument("--seconds", type=float, default=2.0, help="length of one measurement")
    parser.add_argument("--json", action="store_true", help="end with one JSON line of every figure")
    parser.add_argument("--smoke", action="store_true", help="tiny sizes: only checks that it runs")
    args = parser.parse_args()
    if args.smoke:
        args.repeats, args.seconds = 1, 0.05
    from smm_studio.fmax.trainer import frozen_gc

    try:
        import stable_baselines3  # noqa: F401
        have_sb3 = True
    except ImportError:
        have_sb3 = False
        print("stable-baselines3 not installed (pip install -e .[bench]): sb3 figures skipped")

    out: dict[str, float] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, (env, target, hidden) in SETTINGS.items():
            trainer = make_trainer(env, target, hidden, tmp, args.smoke)
            mixed = torch.bfloat16 in trainer.agent.sac._layer_dtypes
            reference = (make_trainer(env, target, hidden, tmp, args.smoke, matmul_precision="float32") if mixed
                         else None)
            obs_dim, act_dim = trainer.agent.spec.obs_dim, trainer.agent.spec.act_dim
            torch.set_num_threads(1)  # after the trainer (which sets its own); same for every measurement
            cfg, sac = trainer.config, trainer.agent.sac
            steps = cfg.sac_updates_per_iter
            rewards = trainer.agent.rewards(trainer.agent.buffer.sample(steps * BATCH)["next_features"])
            batch = trainer.agent.buffer.sample(BATCH)

            def sac_work(t=trainer):
                t.sac_updates(t.agent.buffer.sample(steps * BATCH), rewards)

            def sac_work_torch():
                sac.use_kernels = False
                try:
                    sac_work()
                finally:
                    sac.use_kernels = kernels

            kernels = sac.use_kernels
            measures = {"ours": (sac_work, steps), "ours_trainer": (lambda: trainer.train_phase(0), steps),
                        "ours_update": (lambda: sac.update(batch["obs"], batch["action"], rewards[:BATCH],
                                                           batch["next_obs"]), 1)}
            if kernels:
                measures["ours_torch"] = (sac_work_torch, steps)
            if reference is not None:
                measures["ours_float32"] = (lambda: sac_work(reference), steps)
            if have_sb3:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    sb3 = make_sb3(obs_dim, act_dim, hidden, cfg, args.smoke)
                sb3_steps = 2 if args.smoke else 20
                measures["sb3"] = (lambda: sb3.train(gradient_steps=sb3_steps, batch_size=BATCH), sb3_steps)
            best = dict.fromkeys(measures, 0.0)
            with frozen_gc():
                for _ in range(args.repeats):
                    for key, (work, per_call) in measures.items():
                        best[key] = max(best[key], cpu_rate(work, per_call, args.seconds))
            flops = matmul_flops(hidden, obs_dim, act_dim)
            # best of repeats, as the rates above: one slow second on a shared VM would lower the bound
            mm_rate = max(matmul_rate(BATCH, max(hidden), min(args.seconds, 1.0)) for _ in range(args.repeats))
            disc = trainer.agent.disc
            width = disc.embed.out_features
            reward_flops = 2.0 * BATCH * forward_macs(len(disc.feature_mean), width, len(disc.blocks))
            disc_rate = max(matmul_rate(min(EVAL_CHUNK, steps * BATCH), width, min(args.seconds, 1.0))
                            for _ in range(args.repeats))
            phase_bound = 1.0 / (flops / mm_rate + reward_flops / disc_rate)
            for key, rate in best.items():
                out[f"{key}_{name}"] = round(rate, 1)
            out[f"flop_bound_{name}"] = round(mm_rate / flops, 1)
            out[f"flop_fraction_{name}"] = round(best["ours_update"] * flops / mm_rate, 3)
            out[f"matmul_gflops_{name}"] = round(mm_rate / 1e9, 1)
            out[f"phase_flop_bound_{name}"] = round(phase_bound, 1)
            out[f"phase_flop_fraction_{name}"] = round(best["ours_trainer"] / phase_bound, 3)
            if reference is not None:
                bf16_rate = max(matmul_rate(BATCH, max(hidden), min(args.seconds, 1.0), torch.bfloat16)
                                for _ in range(args.repeats))
                wide = wide_matmul_flops(hidden, sac._layer_dtypes)
                mixed_time = (flops - wide) / mm_rate + wide / bf16_rate
                out[f"matmul_bf16_gflops_{name}"] = round(bf16_rate / 1e9, 1)
                out[f"mixed_flop_bound_{name}"] = round(1.0 / mixed_time, 1)
                out[f"mixed_flop_fraction_{name}"] = round(best["ours_update"] * mixed_time, 3)
                out[f"mixed_phase_flop_fraction_{name}"] = round(
                    best["ours_trainer"] * (mixed_time + reward_flops / disc_rate), 3)
            if have_sb3:
                out[f"ratio_{name}"] = round(best["ours"] / best["sb3"], 2)
                out[f"ratio_trainer_{name}"] = round(best["ours_trainer"] / best["sb3"], 2)
            line = (f"{name:>6} ({env}, batch {BATCH}, {steps} updates per phase): ours {best['ours']:7.1f} updates/s"
                    f" (with the f-MAX reward pass {best['ours_trainer']:.1f},"
                    f" {out[f'phase_flop_fraction_{name}']:.0%} of the phase's {phase_bound:.0f}/s bound;"
                    f" SAC.update alone"
                    f" {best['ours_update']:.1f}, {out[f'flop_fraction_{name}']:.0%} of the"
                    f" {out[f'flop_bound_{name}']:.0f}/s float32 FLOP bound at"
                    f" {out[f'matmul_gflops_{name}']:.0f} GFLOP/s)")
            if kernels:
                line += f"; torch path {best['ours_torch']:.1f}"
            else:
                line += "; C++ kernels not built (torch path)"
            if reference is not None:
                line += (f"; all-float32 {best['ours_float32']:.1f}; wide layers in bfloat16 at"
                         f" {out[f'matmul_bf16_gflops_{name}']:.0f} GFLOP/s, against the mixed bound of"
                         f" {out[f'mixed_flop_bound_{name}']:.0f}/s: SAC.update"
                         f" {out[f'mixed_flop_fraction_{name}']:.0%}, the phase"
                         f" {out[f'mixed_phase_flop_fraction_{name}']:.0%}")
            if have_sb3:
                line += (f"; sb3 {best['sb3']:7.1f}; ours/sb3 {out[f'ratio_{name}']:.2f}x"
                         f" ({out[f'ratio_trainer_{name}']:.2f}x with the reward pass)")
            print(line, flush=True)
            trainer.env.close()
            if reference is not None:
                reference.env.close()
    print(f"torch {torch.__version__}, {torch.get_num_threads()} thread, best of {args.repeats} x {args.seconds:g} s")
    if args.json:
        print(json.dumps(out))


if __name__ == "__main__":
    main()
