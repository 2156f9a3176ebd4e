"""Discriminator updates per second (BCE + gradient penalty) at the paper's and the fast preset's batch sizes, and
the reward pass (eval-mode logits for a training phase's SAC minibatches) against a plain eval-mode forward.

- update: `DiscriminatorTrainer.update` on `disc_batch` target and `disc_batch` policy samples: one forward of the
  2 * disc_batch batch, one of the interpolates (the preset's grad_pen_batch of them) with `create_graph` for the
  penalty (on every grad_pen_every-th update: rates and bounds are averages over updates), one backward, Adam.
- reward pass: `Discriminator.logits_eval` (input standardisation and eval-mode BatchNorm folded into the linear
  layers, cache-sized chunks) on `sac_updates_per_iter * sac_batch` rows, against `eval()` + `forward` of the same
  rows, alternating; rows per second.

Architecture and batch sizes come from the presets (smm_studio.fmax.config); feature dims from the envs. One thread;
rates per second of this thread's CPU time (`time.thread_time`), best of `--repeats` alternating measurements.
`flop_fraction_*`: the rate against the FLOP bound, the multiply-adds of the necessary matmuls (`update_macs`,
`forward_macs`) at the float32 rate of a [2 * disc_batch, hidden] x [hidden, hidden] matmul measured in the same run.

    python benchmarks/disc_update.py            # about 80 s
    python benchmarks/disc_update.py --smoke    # seconds, checks that it runs
"""

from __future__ import annotations

import argparse
import json

import torch

from smm_studio.envs import get_spec
from smm_studio.fmax.presets import preset_config
from smm_studio.fmax.discriminator import EVAL_CHUNK, Discriminator, DiscriminatorTrainer

from cpu_rate import cpu_rate, matmul_rate  # benchmarks/ is on sys.path when run as a script

ENVS = ("point-mass", "pusher-draw")


def forward_macs(feature_dim: int, hidden: int, blocks: int) -> int:
    """Multiply-adds of one row's forward pass: the embedding, the blocks' linear layers, the head."""
    return feature_dim * hidden + blocks * hidden * hidden + hidden


def update_macs(feature_dim: int, hidden: int, blocks: int, batch: int, penalty_rows: int,
                penalty_every: int = 1) -> float:
    """Multiply-adds of one update's necessary matmuls, on average over `penalty_every` updates (the penalty on one
    of them). The BCE pass on 2 * batch rows: the forward, then each layer's weight gradient and input gradient (none
    for the embedding's input): 3x the forward. The penalty on its interpolates: the forward, the input gradient with
    its graph, and the backward of both (each layer's input and weight gradient, twice): 6x the forward."""
    forward = forward_macs(feature_dim, hidden, blocks)
    return 2 * batch * (3 * forward - feature_dim * hidden) + penalty_rows * 6 * forward / penalty_every


def make(env: str, preset: str, smoke: bool):
    config = preset_config(preset, env)
    dim = get_spec(env).feature_dim
    gen = torch.Generator().manual_seed(0)
    mean, std = torch.randn(dim, generator=gen), torch.rand(dim, generator=gen) + 0.5
    hidden, blocks = (16, 1) if smoke else (config.disc_hidden, config.disc_blocks)
    disc = Discriminator(mean, std, hidden, blocks, config.logit_clamp)
    trainer = DiscriminatorTrainer(disc, config.disc_lr, config.grad_pen_weight, config.grad_pen_batch,
                                   grad_pen_every=config.grad_pen_every)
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
            hidden, blocks, dim = disc.embed.out_features, len(disc.blocks), len(disc.feature_mean)
            penalty_rows = min(config.grad_pen_batch or len(target), len(target))
            best, rate = 0.0, 0.0
            for _ in range(args.repeats):
                best = max(best, cpu_rate(lambda: trainer.update(target, policy), 1, args.seconds))
                rate = max(rate, matmul_rate(2 * len(target), hidden, args.seconds))
            bound = rate / (2.0 * update_macs(dim, hidden, blocks, len(target), penalty_rows, config.grad_pen_every))
            key = f"{env}_{preset}"
            out[f"updates_per_s_{key}"] = round(best, 1)
            out[f"flop_bound_{key}"] = round(bound, 1)
            out[f"flop_fraction_{key}"] = round(best / bound, 3)
            out[f"matmul_gflops_{key}"] = round(rate / 1e9, 1)
            print(f"{env:<12} {preset:<5} batch {len(target)}+{len(policy)}, grad_pen_weight {config.grad_pen_weight:g}"
                  f" on {penalty_rows} interpolates every {config.grad_pen_every} updates, {hidden}x{blocks} blocks:"
                  f" {best:6.1f} updates/s, {best / bound:.0%} of the {bound:.0f}/s float32 FLOP bound at"
                  f" {rate / 1e9:.0f} GFLOP/s",
                  flush=True)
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

        folded, unfolded, rate = 0.0, 0.0, 0.0
        chunk = min(rows, EVAL_CHUNK)
        for _ in range(args.repeats):
            folded = max(folded, cpu_rate(lambda: disc.logits_eval(features), rows, args.seconds))
            unfolded = max(unfolded, cpu_rate(plain, rows, args.seconds))
            rate = max(rate, matmul_rate(chunk, disc.embed.out_features, args.seconds))
        bound = rate / (2.0 * forward_macs(len(disc.feature_mean), disc.embed.out_features, len(disc.blocks)))
        out[f"reward_rows_per_s_{env}"] = round(folded)
        out[f"reward_rows_per_s_plain_{env}"] = round(unfolded)
        out[f"reward_flop_fraction_{env}"] = round(folded / bound, 3)
        print(f"{env:<12} reward pass, {rows} rows: logits_eval {folded:,.0f} rows/s ({folded / bound:.0%} of the"
              f" {bound:,.0f} rows/s FLOP bound at {chunk}-row matmuls), eval-mode forward {unfolded:,.0f} rows/s"
              f" ({folded / unfolded:.2f}x)", flush=True)
    print(f"torch {torch.__version__}, 1 thread, best of {args.repeats} x {args.seconds:g} s of CPU time")
    if args.json:
        print(json.dumps(out))


if __name__ == "__main__":
    main()
