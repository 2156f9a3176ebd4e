"""A uniform mixture of a run's past policies (config.policy_mixture): each episode acts with one member, drawn at
its start. The mixture's state marginal is the members' average, which settles where each member's swings
(SMM's historical averaging, Lee et al. 2019); a weights' average cannot do that, as the average of two policies
that cover two stretches of a curve covers neither.

The members are the run's policy at up to K of its last evaluations: where an evaluation's policy alone ranks
above the mixture, the mixture keeps only its newer half, so a run that is still improving acts with its newest
policies. They are stacked per layer ([K, out, in]), so a batch of rows with different members is one gather (once
per episode) and one batched matmul per layer; the exported model gathers with its `member` input.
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
        """x [n, in], member [n] int64 -> [n, out]: the exported model's graph (`act` gathers once per episode)."""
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
        self._row_layers: list[tuple[torch.Tensor, torch.Tensor]] | None = None  # their weights, gathered once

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
        self.row_members = self._row_layers = None

    @torch.no_grad()
    def keep_newest(self, n: int) -> None:
        """Drop all but the newest `n` members (they move to slots 0..n-1, oldest first)."""
        newest = [(int(self.added) - n + i) % self.size for i in range(n)]
        for layer in [*self.trunk, self.head]:
            layer.weight[:n], layer.bias[:n] = layer.weight[newest].clone(), layer.bias[newest].clone()
        self.added.fill_(n)
        self.row_members = self._row_layers = None

    def state_dict(self, *, destination=None, prefix: str = "", keep_vars: bool = False):
        """The filled slots only (an empty mixture of 32 [64]*4 policies is 1.7 MB of zeros); `load_state_dict`
        pads them back."""
        state = super().state_dict(destination=destination, prefix=prefix, keep_vars=keep_vars)
        for key in [k for k in state if k.startswith(prefix) and k[len(prefix):].startswith(("trunk.", "head."))]:
            state[key] = state[key][:self.members].clone()  # a view would save its whole storage
        return state

    def load_state_dict(self, state_dict, strict: bool = True, assign: bool = False):
        self.row_members = self._row_layers = None  # drawn and gathered from the members being replaced
        own = super().state_dict()
        padded = {}
        for key, value in state_dict.items():
            if key.endswith(("weight", "bias")) and key in own and len(value) < self.size:
                padded[key] = torch.cat([value, own[key].new_zeros((self.size - len(value), *value.shape[1:]))])
            else:
                padded[key] = value
        return super().load_state_dict(padded, strict, assign)

    @torch.inference_mode()
    def act(self, obs: torch.Tensor, episode_start: torch.Tensor, deterministic: bool = False) -> torch.Tensor:
        """Actions for a batch of rows (scaled observations [n, obs_dim]); a row where `episode_start` [n] is true,
        and every row of a batch of another size than the last, draws its member uniformly (torch's global RNG)."""
        n = obs.shape[0]
        if self.row_members is None or self.row_members.shape[0] != n:
            self.row_members, self._row_layers = torch.randint(self.members, (n,)), None
        elif episode_start.any():
            self.row_members[episode_start] = torch.randint(self.members, (int(episode_start.sum()),))
            self._row_layers = None
        if self._row_layers is None:  # gathered once per episode start, transposed: a row vector times [in, out]
            # runs ~7x faster in bmm than [out, in] times a column
            self._row_layers = [(layer.weight[self.row_members].transpose(1, 2).contiguous(),
                                 layer.bias[self.row_members].unsqueeze(1)) for layer in [*self.trunk, self.head]]
        x = obs.unsqueeze(1)
        for i, (weight_t, bias) in enumerate(self._row_layers):
            x = torch.baddbmm(bias, x, weight_t)
            if i < len(self._row_layers) - 1:
                x.relu_()
        mean, log_std = x.squeeze(1).split(self.act_dim, dim=-1)
        log_std = log_std.clamp(LOG_STD_MIN, LOG_STD_MAX)
        if deterministic:
            return torch.tanh(mean)
        return torch.tanh(mean + log_std.exp() * torch.randn_like(mean))
