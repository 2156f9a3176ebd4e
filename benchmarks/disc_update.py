"""Discriminator updates per second (BCE + gradient penalty) at the paper's and the fast preset's batch sizes, and
the reward pass (eval-mode logits for a training phase's SAC minibatches) against a plain eval-mode forward.

- update: `DiscriminatorTrainer.update` on `disc_batch` target and `disc_batch` policy samples: one forward of the
  2 * disc_batch batch, one of the interpolates (the preset's grad_pen_batch of them) with `create_graph` for the
  penalty, one backward, Adam.
- reward pass: `Discriminator.logits_eval` (input standardisation and eval-mode BatchNorm folded into the linear
  layers, cache-sized chunks) on `sac_updates_per_iter * sac_batch` rows, against `eval()` + `forward` of the same
  rows, alternating; rows per second.

Architecture and batch sizes come from the presets (smm_studio.fmax.config); feature dims from the envs. One thread;
rates per second of this thread's CPU time (`time.thread_time`), best of `--repeats` alternating measurements.

    python benchmarks/disc_update.py            # about 40 s
    python benchmarks/disc_update.py --smoke    # seconds, checks that it runs
"""

from __future__ import annotations

import argparse
import json

import torch

from smm_studio.envs import get_spec
from smm_studio.fmax.presets import preset_config
from smm_studio.fmax.discriminator import Discriminator, DiscriminatorTrainer

from cpu_rate import cpu_rate  # benchmarks/ is on sys.path when run as a script

ENVS = ("point-mass", "pusher-draw")


def make(env: str, preset: str, smoke: bool):
    config = preset_config(preset, env)
    dim = get_spec(env).feature_dim
    gen = torch.Generator().manual_seed(0)
    mean, std = torch.randn(dim, generator=gen), torch.rand(dim, generator=gen) + 0.5
    hidden, blocks = (16, 1) if smoke else (config.disc_hidden, config.disc_blocks)
    disc = Discriminator(mean, std, hidden, blocks, config.logit_clamp)
    trainer = DiscriminatorTrainer(disc, config.disc_lr, config.grad_pen_weight, config.grad_pen_batch)
    batch = 16 if smoke else config.disc_batch
    target, policy = torch.randn(batch, dim, generator=gen) * std + mean, torch.randn(batch, dim, generator=gen)
    return config, disc, trainer, target, policy


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--seconds", type=float, default=2.0)
    parser.add_argument("--json", action="store_true", help="end with one JSON line of every figure")
    parser.add_argument("--smoke", action="store_true", help="tiny sizes: only checks that it runs")
    args = parser.parse_args()
    if args.smoke:
        args.repeats, args.seconds = 1, 0.05
    torch.set_num_threads(1)
    out = {}
    for env in ENVS:
        for preset in ("paper", "fast"):
            config, disc, trainer, target, policy = make(env, preset, args.smoke)
            best = 0.0
            for _ in range(args.repeats):
                best = max(best, cpu_rate(lambda: trainer.update(target, policy), 1, args.seconds))
            key = f"{env}_{preset}"
            out[f"updates_per_s_{key}"] = round(best, 1)
            print(f"{env:<12} {preset:<5} batch {len(target)}+{len(policy)}, grad_pen_weight {config.grad_pen_weight:g}"
                  f" on {min(config.grad_pen_batch or len(target), len(target))} interpolates,"
                  f" {disc.embed.out_features}x{len(disc.blocks)} blocks: {best:6.1f} updates/s", flush=True)
        # The reward pass of one fast-preset training phase.
        config, disc, trainer, target, policy = make(env, "fast", args.smoke)
        for _ in range(3):
            trainer.update(target, policy)
        rows = 256 if args.smoke else config.sac_updates_per_iter * config.sac_batch
        features = torch.randn(rows, len(disc.feature_mean))

        def plain():
            disc.eval()
            with torch.no_grad():
                disc(features)
            disc.train()

        folded, unfolded = 0.0, 0.0
        for _ in range(args.repeats):
            folded = max(folded, cpu_rate(lambda: disc.logits_eval(features), rows, args.seconds))
            unfolded = max(unfolded, cpu_rate(plain, rows, args.seconds))
        out[f"reward_rows_per_s_{env}"] = round(folded)
        out[f"reward_rows_per_s_plain_{env}"] = round(unfolded)
        print(f"{env:<12} reward pass, {rows} rows: logits_eval {folded:,.0f} rows/s, eval-mode forward"
              f" {unfolded:,.0f} rows/s ({folded / unfolded:.2f}x)", flush=True)
    print(f"torch {torch.__version__}, 1 thread, best of {args.repeats} x {args.seconds:g} s of CPU time")
    if args.json:
        print(json.dumps(out))


if __name__ == "__main__":
    main()
