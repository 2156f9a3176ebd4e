"""benchmarks/disc_update.py's FLOP bound counts the multiply-adds a real discriminator update and reward pass issue:
every matmul torch dispatches, counted as it runs."""

import sys
from pathlib import Path

import pytest
import torch
from torch.utils._python_dispatch import TorchDispatchMode

from smm_studio.fmax.discriminator import Discriminator, DiscriminatorTrainer

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from disc_update import forward_macs, update_macs  # noqa: E402

aten = torch.ops.aten


class MatmulCount(TorchDispatchMode):
    """Multiply-adds of every mm, addmm and bmm dispatched inside the mode."""

    def __init__(self):
        super().__init__()
        self.macs = 0

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        if func is aten.mm.default:
            a, b = args[0], args[1]
            self.macs += a.shape[0] * a.shape[1] * b.shape[1]
        elif func is aten.addmm.default:
            a, b = args[1], args[2]
            self.macs += a.shape[0] * a.shape[1] * b.shape[1]
        elif func is aten.bmm.default:
            a, b = args
            self.macs += a.shape[0] * a.shape[1] * a.shape[2] * b.shape[2]
        return func(*args, **(kwargs or {}))


@pytest.mark.parametrize("dim, hidden, blocks, batch, penalty_rows", [(2, 32, 3, 64, 16), (3, 16, 5, 40, 40)])
def test_update_macs_are_the_matmuls_of_an_update(dim, hidden, blocks, batch, penalty_rows):
    disc = Discriminator(torch.zeros(dim), torch.ones(dim), hidden, blocks)
    trainer = DiscriminatorTrainer(disc, lr=1e-3, grad_pen_weight=0.1, grad_pen_batch=penalty_rows)
    target, policy = torch.randn(batch, dim), torch.randn(batch, dim)
    with MatmulCount() as count:
        trainer.update(target, policy)
    # the head's one-output layers are counted as a matmul by one and as hidden multiply-adds by the other: within 1%
    assert count.macs == pytest.approx(update_macs(dim, hidden, blocks, batch, penalty_rows), rel=0.01)


def test_lazy_penalty_macs_are_the_matmuls_of_its_updates_on_average():
    disc = Discriminator(torch.zeros(2), torch.ones(2), 32, 3)
    trainer = DiscriminatorTrainer(disc, lr=1e-3, grad_pen_weight=0.1, grad_pen_batch=16, grad_pen_every=4)
    target, policy = torch.randn(64, 2), torch.randn(64, 2)
    with MatmulCount() as count:
        for _ in range(8):
            trainer.update(target, policy)
    assert count.macs / 8 == pytest.approx(update_macs(2, 32, 3, 64, 16, penalty_every=4), rel=0.01)


def test_forward_macs_are_the_matmuls_of_the_reward_pass():
    disc = Discriminator(torch.zeros(3), torch.ones(3), 32, 4)
    features = torch.randn(100, 3)
    with MatmulCount() as count:
        disc.logits_eval(features)
    assert count.macs == 100 * forward_macs(3, 32, 4)
