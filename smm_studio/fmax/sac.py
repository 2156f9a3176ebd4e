"""Soft actor-critic: a tanh-Gaussian policy and a twin-Q critic evaluated as one batched module.

The two critics share one set of stacked weights ([2, in, out]) so each layer is one batched matmul: at the small
widths of these tasks the update is bound by per-operation overhead, not arithmetic, so halving the op count is what
makes it fast. Temperature is fixed (the paper scales rewards instead) or tuned automatically.
"""

from __future__ import annotations

import math

import torch
import torch.nn as nn
import torch.nn.functional as F

LOG_STD_MIN, LOG_STD_MAX = -20.0, 2.0


def _adam(params, lr: float) -> torch.optim.Adam:
    # The fused CPU kernel does the whole step in one call per parameter group.
    return torch.optim.Adam(params, lr=lr, fused=True)


class Policy(nn.Module):
    """Tanh-squashed diagonal Gaussian; actions in [-1, 1]^act_dim."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: tuple[int, ...]):
        super().__init__()
        layers, width = [], obs_dim
        for h in hidden:
            layers += [nn.Linear(width, h), nn.ReLU()]
            width = h
        self.trunk = nn.Sequential(*layers)
        self.head = nn.Linear(width, 2 * act_dim)
        self.act_dim = act_dim

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        mean, log_std = self.head(self.trunk(obs)).split(self.act_dim, dim=-1)
        return mean, log_std.clamp(LOG_STD_MIN, LOG_STD_MAX)

    def sample(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """A reparameterised action and its log-probability."""
        mean, log_std = self(obs)
        std = log_std.exp()
        noise = torch.randn_like(mean)
        pre_tanh = mean + std * noise
        action = torch.tanh(pre_tanh)
        # log N(pre_tanh) - log|d tanh/dx|, with the stable form log(1 - tanh^2 x) = 2(log 2 - x - softplus(-2x)).
        log_prob = (-0.5 * noise.pow(2) - log_std - 0.5 * math.log(2 * math.pi)).sum(-1)
        log_prob = log_prob - (2 * (math.log(2) - pre_tanh - F.softplus(-2 * pre_tanh))).sum(-1)
        return action, log_prob

    @torch.inference_mode()
    def act(self, obs: torch.Tensor, deterministic: bool = False) -> torch.Tensor:
        mean, log_std = self(obs)
        if deterministic:
            return torch.tanh(mean)
        return torch.tanh(mean + log_std.exp() * torch.randn_like(mean))


class TwinQ(nn.Module):
    """Two Q-networks as one: every layer is a batched matmul over stacked weights [2, in, out]."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: tuple[int, ...], num_q: int = 2):
        super().__init__()
        sizes = [obs_dim + act_dim, *hidden, 1]
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for fan_in, fan_out in zip(sizes[:-1], sizes[1:]):
            bound = 1.0 / math.sqrt(fan_in)  # nn.Linear's default init, per critic
            self.weights.append(nn.Parameter(torch.empty(num_q, fan_in, fan_out).uniform_(-bound, bound)))
            self.biases.append(nn.Parameter(torch.empty(num_q, 1, fan_out).uniform_(-bound, bound)))
        self.num_q = num_q

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """Q-values [num_q, batch]."""
        x = torch.cat([obs, action], dim=-1).expand(self.num_q, -1, -1)
        last = len(self.weights) - 1
        for i, (w, b) in enumerate(zip(self.weights, self.biases)):
            x = torch.baddbmm(b, x, w)
            if i < last:
                x = torch.relu(x)
        return x.squeeze(-1)


class SAC(nn.Module):
    """Policy, twin critic, target critic and (optionally learned) temperature, with one `update` per minibatch."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: tuple[int, ...], lr: float, gamma: float, tau: float,
                 temperature: float, auto_temperature: bool, target_entropy: float):
        super().__init__()
        self.policy = Policy(obs_dim, act_dim, hidden)
        self.q = TwinQ(obs_dim, act_dim, hidden)
        self.q_target = TwinQ(obs_dim, act_dim, hidden)
        self.q_target.load_state_dict(self.q.state_dict())
        self.q_target.requires_grad_(False)
        self.log_alpha = nn.Parameter(torch.tensor(math.log(temperature)), requires_grad=auto_temperature)
        self.gamma, self.tau = gamma, tau
        self.auto_temperature = auto_temperature
        self.target_entropy = target_entropy
        self.policy_optim = _adam(self.policy.parameters(), lr)
        self.q_optim = _adam(self.q.parameters(), lr)
        self.alpha_optim = _adam([self.log_alpha], lr) if auto_temperature else None
        self._q_params = list(self.q.parameters())
        self._target_params = list(self.q_target.parameters())

    def update(self, obs: torch.Tensor, action: torch.Tensor, reward: torch.Tensor, next_obs: torch.Tensor,
               ) -> dict[str, torch.Tensor]:
        """One SAC step on a minibatch; returns detached losses (no host sync)."""
        alpha = self.log_alpha.detach().exp()

        # Critic: no terminal states (time limits only, time is in the observation), so always bootstrap.
        with torch.no_grad():
            next_action, next_log_prob = self.policy.sample(next_obs)
            next_q = self.q_target(next_obs, next_action).min(0).values - alpha * next_log_prob
            q_backup = reward + self.gamma * next_q
        q_loss = (self.q(obs, action) - q_backup).pow(2).mean(1).sum()
        self.q_optim.zero_grad(set_to_none=True)
        q_loss.backward()
        self.q_optim.step()

        # Actor: the critic is frozen so its weights get no gradient (saves a backward through it).
        self.q.requires_grad_(False)
        new_action, log_prob = self.policy.sample(obs)
        policy_loss = (alpha * log_prob - self.q(obs, new_action).min(0).values).mean()
        self.policy_optim.zero_grad(set_to_none=True)
        policy_loss.backward()
        self.policy_optim.step()
        self.q.requires_grad_(True)

        if self.alpha_optim is not None:
            alpha_loss = -(self.log_alpha * (log_prob.detach() + self.target_entropy)).mean()
            self.alpha_optim.zero_grad(set_to_none=True)
            alpha_loss.backward()
            self.alpha_optim.step()

        with torch.no_grad():
            torch._foreach_lerp_(self._target_params, self._q_params, self.tau)
        return {"q_loss": q_loss.detach(), "policy_loss": policy_loss.detach(), "entropy": -log_prob.detach().mean()}

    def optimizers(self) -> dict[str, torch.optim.Optimizer]:
        out = {"policy": self.policy_optim, "q": self.q_optim}
        if self.alpha_optim is not None:
            out["alpha"] = self.alpha_optim
        return out
