"""A uniform mixture of a run's past policies (config.policy_mixture): each episode acts with one member, drawn at
its start. The mixture's state marginal is the members' average, which settles where each member's swings
(SMM's historical averaging, Lee et al. 2019); a weights' average cannot do that, as the average of two policies
that cover two stretches of a curve covers neither.

The members are the run's policy at its evaluations since the last one where that evaluation's policy alone ranked
above the mixture (then the mixture restarts from it, so a run that is still improving acts with its newest policy,
as without a mixture), at most the last K. They are stacked per layer ([K, out, in]), so a batch of
rows with different members is one gather and one batched matmul per layer (the same graph exports to ONNX).
"""

from __future__ import annotations

import torch
import torch.nn as nn

from smm_studio.fmax.sac import LOG_STD_MAX, LOG_STD_MIN, Policy


class StackedLinear(nn.Module):
    """One linear layer's weights for each member: row i of a batch goes through member[i]'s."""

    def __init__(self, size: int, linear: nn.Linear):
        super().__init__()
        self.register_buffer("weight", torch.zeros(size, *linear.weight.shape))
        self.register_buffer("bias", torch.zeros(size, *linear.bias.shape))

    def forward(self, x: torch.Tensor, member: torch.Tensor) -> torch.Tensor:
        """x [n, in], member [n] int64 -> [n, out]."""
        return torch.baddbmm(self.bias[member].unsqueeze(-1), self.weight[member], x.unsqueeze(-1)).squeeze(-1)


def _linears(policy: Policy) -> list[nn.Linear]:
    return [m for m in policy.trunk if isinstance(m, nn.Linear)] + [policy.head]


class PolicyMixture(nn.Module):
    """Up to `size` copies of a `Policy`'s weights (the newest `size` added); `act` keeps one member per row."""

    def __init__(self, policy: Policy, size: int):
        super().__init__()
        *trunk, head = _linears(policy)
        self.trunk = nn.ModuleList(StackedLinear(size, linear) for linear in trunk)
        self.head = StackedLinear(size, head)
        self.register_buffer("added", torch.zeros((), dtype=torch.long))  # members added so far, older ones dropped
        self.size = size
        self.act_dim = policy.act_dim
        self.row_members: torch.Tensor | None = None  # each row's member in the episodes `act` is stepping

    @property
    def members(self) -> int:
        """How many members there are now (they fill slots 0..members-1)."""
        return min(int(self.added), self.size)

    @torch.no_grad()
    def add(self, policy: Policy) -> None:
        """Copy `policy`'s weights in as the newest member, replacing the oldest when the mixture is full."""
        slot = int(self.added) % self.size
        for stacked, linear in zip([*self.trunk, self.head], _linears(policy)):
            stacked.weight[slot].copy_(linear.weight)
            stacked.bias[slot].copy_(linear.bias)
        self.added += 1

    @torch.no_grad()
    def restart(self) -> None:
        """Keep only the newest member."""
        newest = (int(self.added) - 1) % self.size
        for layer in [*self.trunk, self.head]:
            layer.weight[0], layer.bias[0] = layer.weight[newest].clone(), layer.bias[newest].clone()
        self.added.fill_(1)
        self.row_members = None

    def forward(self, obs: torch.Tensor, member: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Gaussian mean and log-std of each row's member: obs [n, obs_dim] (scaled), member [n] (int64)."""
        x = obs
        for layer in self.trunk:
            x = layer(x, member).relu()
        mean, log_std = self.head(x, member).split(self.act_dim, dim=-1)
        return mean, log_std.clamp(LOG_STD_MIN, LOG_STD_MAX)

    @torch.inference_mode()
    def act(self, obs: torch.Tensor, episode_start: torch.Tensor, deterministic: bool = False) -> torch.Tensor:
        """Actions for a batch of rows (scaled observations [n, obs_dim]); a row where `episode_start` [n] is true,
        and every row of a batch of another size than the last, draws its member uniformly (torch's global RNG)."""
        n = obs.shape[0]
        if self.row_members is None or self.row_members.shape[0] != n:
            self.row_members = torch.randint(self.members, (n,))
        elif episode_start.any():
            self.row_members[episode_start] = torch.randint(self.members, (int(episode_start.sum()),))
        mean, log_std = self(obs, self.row_members)
        if deterministic:
            return torch.tanh(mean)
        return torch.tanh(mean + log_std.exp() * torch.randn_like(mean))
