"""The discriminator D(s) = sigmoid(l(s)): target samples are labelled 1, policy states 0.

Architecture from the paper: a linear embedding to 128, residual blocks x + tanh(BN(Linear(x))), a linear head,
logits clamped to [-10, 10]. Inputs are standardised by the target's mean and std so one architecture fits every
feature scale. Trained with BCE plus a WGAN-GP gradient penalty on target/policy interpolates.
"""

from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F

from smm_studio.fmax.adam import adam_step, make_adam_state
from smm_studio.fmax.kernels import kernels_available


EVAL_CHUNK = 1024  # rows per pass in logits_eval: [1024, 128] float32 is 512 KB, an L2's worth


def tanh(x: torch.Tensor) -> torch.Tensor:
    """torch.tanh, by the C++ kernel where it is built (float32; with autograd, double backward included): at::tanh
    was a seventh of a discriminator update and a third of the reward pass."""
    return torch.ops.smm_sac.tanh(x) if x.dtype == torch.float32 and kernels_available() else torch.tanh(x)


class ResidualBlock(nn.Module):
    def __init__(self, width: int):
        super().__init__()
        self.linear = nn.Linear(width, width)
        self.norm = nn.BatchNorm1d(width)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + tanh(self.norm(self.linear(x)))


class Discriminator(nn.Module):
    def __init__(self, feature_mean: torch.Tensor, feature_std: torch.Tensor, hidden: int = 128, blocks: int = 5,
                 logit_clamp: float = 10.0):
        super().__init__()
        self.register_buffer("feature_mean", feature_mean.float())
        self.register_buffer("feature_std", feature_std.float())
        self.embed = nn.Linear(len(feature_mean), hidden)
        self.blocks = nn.Sequential(*[ResidualBlock(hidden) for _ in range(blocks)])
        self.head = nn.Linear(hidden, 1)
        self.logit_clamp = logit_clamp

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        """Logits [batch], an estimate of log p_target - log p_policy."""
        x = (features - self.feature_mean) / self.feature_std
        return self.head(self.blocks(self.embed(x))).squeeze(-1).clamp(-self.logit_clamp, self.logit_clamp)

    @torch.no_grad()
    def logits_eval(self, features: torch.Tensor, chunk: int = EVAL_CHUNK) -> torch.Tensor:
        """Logits with BatchNorm in eval mode (running statistics), as used for rewards.

        The same function as `eval()` + `forward` with the input standardisation and each eval-mode BatchNorm folded
        into the linear layer before it, evaluated `chunk` rows at a time so every intermediate stays in cache
        (rewards for a whole training phase are ~15k rows: unchunked, each [rows, 128] pass streams 8 MB).
        """
        embed_w = self.embed.weight / self.feature_std
        embed_b = torch.addmv(self.embed.bias, embed_w, self.feature_mean, alpha=-1)
        layers = []
        for block in self.blocks:
            norm = block.norm
            scale = torch.rsqrt(norm.running_var + norm.eps)
            if norm.weight is not None:
                scale = scale * norm.weight
            bias = (block.linear.bias - norm.running_mean) * scale
            if norm.bias is not None:
                bias = bias + norm.bias
            layers.append(((block.linear.weight * scale[:, None]).t(), bias))
        head_w, head_b = self.head.weight.t(), self.head.bias
        features = features.float()
        kernel = kernels_available()
        out = torch.empty(len(features))
        for start in range(0, len(features), chunk):
            x = torch.addmm(embed_b, features[start:start + chunk], embed_w.t())
            for w, b in layers:
                if kernel:
                    torch.ops.smm_sac.residual_tanh_(x, torch.addmm(b, x, w))
                else:
                    x.add_(torch.addmm(b, x, w).tanh_())
            torch.clamp(torch.addmm(head_b, x, head_w).squeeze(-1), -self.logit_clamp, self.logit_clamp,
                        out=out[start:start + chunk])
        return out


class DiscriminatorTrainer:
    """Owns the discriminator's optimiser and its loss (BCE + gradient penalty)."""

    def __init__(self, disc: Discriminator, lr: float, grad_pen_weight: float, grad_pen_batch: int | None = None,
                 grad_pen_length: float = 1.0, seed: int = 0, grad_pen_every: int = 1):
        self.disc = disc
        # Its own random stream: the updates may run on a thread beside SAC's, and draws from torch's shared
        # generator would then interleave in whatever order the threads run.
        self.generator = torch.Generator().manual_seed(seed)
        self.grad_pen_weight = grad_pen_weight
        self.grad_pen_batch = grad_pen_batch  # interpolates per penalty estimate (None: the whole batch)
        self.grad_pen_length = grad_pen_length  # the penalty holds the logit's slope near 1 per this many feature units
        self.grad_pen_every = grad_pen_every  # the penalty on every this-many-th update, weighted as many times
        self.last_grad_pen = torch.zeros(())
        self.optim = torch.optim.Adam(disc.parameters(), lr=lr, betas=(0.0, 0.999), fused=True)
        make_adam_state(self.optim)

    def set_learning_rate(self, lr: float) -> None:
        self.optim.param_groups[0]["lr"] = lr

    def update(self, target: torch.Tensor, policy: torch.Tensor,
               accuracy_cap: float | None = None) -> dict[str, torch.Tensor]:
        """One step on equal-sized target and policy batches, none where the pair is classified with more than
        `accuracy_cap`'s accuracy (`skipped` is 1 then: the forward pass still moves BatchNorm's running statistics,
        which the rewards use, with the policy's states); returns detached statistics."""
        n = len(target)
        logits = self.disc(torch.cat([target, policy]))
        labels = torch.cat([torch.ones(n), torch.zeros(len(policy))])
        bce = F.binary_cross_entropy_with_logits(logits, labels)
        with torch.no_grad():
            accuracy = ((logits > 0).float() == labels).float().mean()
        if accuracy_cap is not None and accuracy > accuracy_cap:
            return {"disc_loss": bce.detach(), "grad_pen": self.last_grad_pen, "disc_accuracy": accuracy,
                    "skipped": torch.ones(())}
        loss = bce
        # Lazy regularisation (StyleGAN2's): the updates so far, counted by Adam's step (checkpointed with it).
        updates_done = int(self.optim.state[self.optim.param_groups[0]["params"][0]]["step"])
        if self.grad_pen_weight > 0 and updates_done % self.grad_pen_every == 0:
            # The batches are random draws, so their first rows are a random subset: an unbiased, cheaper estimate
            # of the same penalty (its double backward is most of an update's cost).
            m = n if self.grad_pen_batch is None else min(n, self.grad_pen_batch)
            eps = torch.rand(m, 1, generator=self.generator)
            mixed = (eps * target[:m] + (1 - eps) * policy[:m]).requires_grad_(True)
            (grad,) = torch.autograd.grad(self.disc(mixed).sum(), mixed, create_graph=True)
            grad_pen = (grad.norm(dim=1) * self.grad_pen_length - 1).pow(2).mean()
            loss = loss + self.grad_pen_weight * self.grad_pen_every * grad_pen
            self.last_grad_pen = grad_pen.detach()
        self.optim.zero_grad(set_to_none=True)
        loss.backward()
        adam_step(self.optim, [p.grad for p in self.optim.param_groups[0]["params"]])
        return {"disc_loss": bce.detach(), "grad_pen": self.last_grad_pen, "disc_accuracy": accuracy,
                "skipped": torch.zeros(())}
