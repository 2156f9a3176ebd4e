"""Soft actor-critic (Haarnoja et al. 2018), the reference: a tanh-Gaussian policy, a twin-Q critic evaluated as one
batched module, and `SAC.update`, the textbook update with autograd, top to bottom.

Temperature is fixed (the paper scales rewards instead) or tuned automatically. There are no terminal states (time
limits only, and time is in the observation), so the critic always bootstraps. The trainer runs
`sac_fast.FastSAC`, which computes this same update with hand-written passes (one C++ call where it is built);
tests/test_sac.py and tests/test_sac_kernels.py check the three against each other.
"""

from __future__ import annotations

import math

import torch
import torch.nn as nn
import torch.nn.functional as F

LOG_STD_MIN, LOG_STD_MAX = -20.0, 2.0


def tanh_gaussian_log_prob(pre_tanh: torch.Tensor, noise: torch.Tensor, log_std: torch.Tensor) -> torch.Tensor:
    """log-density of the action tanh(pre_tanh), pre_tanh = mean + exp(log_std) * noise, summed over its last axis.

    log N(pre_tanh) - log|d tanh/dx|, with the stable form log(1 - tanh^2 x) = 2(log 2 - x - softplus(-2x)).
    (sac_kernels.cpp computes the same expression.)"""
    dim = pre_tanh.shape[-1]
    return ((pre_tanh + F.softplus(-2 * pre_tanh)).sum(-1).mul_(2)
            .sub_(noise.square().sum(-1), alpha=0.5).sub_(log_std.sum(-1))
            .sub_(dim * (0.5 * math.log(2 * math.pi) + 2 * math.log(2))))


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
        self._trunk_linears = [m for m in self.trunk if isinstance(m, nn.Linear)]  # a plain list: not submodules

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        mean, log_std = self.head(self.trunk(obs)).split(self.act_dim, dim=-1)
        return mean, log_std.clamp(LOG_STD_MIN, LOG_STD_MAX)

    def sample(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """A reparameterised action and its log-probability."""
        mean, log_std = self(obs)
        noise = torch.randn_like(mean)
        pre_tanh = mean + log_std.exp() * noise
        return torch.tanh(pre_tanh), tanh_gaussian_log_prob(pre_tanh, noise, log_std)

    @torch.inference_mode()
    def act(self, obs: torch.Tensor, deterministic: bool = False) -> torch.Tensor:
        """Actions for a batch of observations (all of a vector env's envs at once), without autograd."""
        if obs.dim() == 2:  # direct addmm calls: a 16-env step is ~40 us instead of ~100 us through the modules
            x = obs
            for lin in self._trunk_linears:
                x = torch.addmm(lin.bias, x, lin.weight.t()).relu_()
            out = torch.addmm(self.head.bias, x, self.head.weight.t())
            mean, log_std = out[:, :self.act_dim], out[:, self.act_dim:].clamp(LOG_STD_MIN, LOG_STD_MAX)
        else:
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
        self.obs_dim, self.act_dim = obs_dim, act_dim
        # Fused: one kernel per step, which FastSAC calls directly.
        self.policy_optim = torch.optim.Adam(self.policy.parameters(), lr=lr, fused=True)
        self.q_optim = torch.optim.Adam(self.q.parameters(), lr=lr, fused=True)
        self.alpha_optim = torch.optim.Adam([self.log_alpha], lr=lr, fused=True) if auto_temperature else None

    def update(self, obs: torch.Tensor, action: torch.Tensor, reward: torch.Tensor, next_obs: torch.Tensor,
               discount: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        """One SAC step on a minibatch; returns detached losses. `discount` [batch]: each row's factor on the
        bootstrap from next_obs (an n-step return's gamma^n), gamma where None."""
        alpha = self.log_alpha.detach().exp()

        # Critic: both Q-networks regress on the soft Bellman backup of the target critic.
        with torch.no_grad():
            next_action, next_log_prob = self.policy.sample(next_obs)
            next_q = self.q_target(next_obs, next_action).min(0).values - alpha * next_log_prob
            q_backup = reward + (self.gamma if discount is None else discount) * next_q
        q_loss = (self.q(obs, action) - q_backup).pow(2).mean(1).sum()  # the two critics' MSEs, summed
        self.q_optim.zero_grad(set_to_none=True)
        q_loss.backward()
        self.q_optim.step()

        # Actor: maximise the updated critic's min-Q plus entropy; the gradient reaches the policy through the
        # reparameterised action only (the critic is held fixed).
        self.q.requires_grad_(False)
        new_action, log_prob = self.policy.sample(obs)
        policy_loss = (alpha * log_prob - self.q(obs, new_action).min(0).values).mean()
        self.policy_optim.zero_grad(set_to_none=True)
        policy_loss.backward()
        self.policy_optim.step()
        self.q.requires_grad_(True)

        # Temperature: move the policy's entropy towards the target entropy.
        if self.alpha_optim is not None:
            alpha_loss = -(self.log_alpha * (log_prob.detach() + self.target_entropy)).mean()
            self.alpha_optim.zero_grad(set_to_none=True)
            alpha_loss.backward()
            self.alpha_optim.step()

        # Target critic: Polyak averaging towards the critic.
        with torch.no_grad():
            for target, param in zip(self.q_target.parameters(), self.q.parameters()):
                target.lerp_(param, self.tau)
        return {"q_loss": q_loss.detach(), "policy_loss": policy_loss.detach(), "entropy": -log_prob.detach().mean()}

    def set_learning_rate(self, lr: float) -> None:
        """Every optimiser's learning rate (a schedule's step)."""
        for optim in self.optimizers().values():
            optim.param_groups[0]["lr"] = lr

    def optimizers(self) -> dict[str, torch.optim.Optimizer]:
        out = {"policy": self.policy_optim, "q": self.q_optim}
        if self.alpha_optim is not None:
            out["alpha"] = self.alpha_optim
        return out
