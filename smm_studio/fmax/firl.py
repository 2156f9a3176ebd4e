"""f-IRL (Ni et al., CoRL 2020): SAC trains on a learned reward r_theta(s), moved by the analytic f-divergence gradient.

The second method beside f-MAX (`method="firl"`). The discriminator is the same and estimates the same log ratio
l(s) = log p_target(s) - log p_policy(s) on the newest rollouts; instead of handing SAC a function of l, its
f-MAX reward r_f(l) = u f'(u) - f(u) (u = e^l; the divergence's own form, e.g. AIRL's l) scores whole trajectories,
and the reward network is moved by

    grad_theta D_f(target || policy) = -(1 / (alpha T)) Cov_tau( sum_t r_f(l(s_t)), sum_t grad_theta r_theta(s_t) )

(f-IRL's theorem 4.1, with h_f = -r_f; alpha the SAC temperature, T the horizon): r_theta rises on the states of
trajectories that score above the batch mean and falls on the others. For forward KL r_f = u, so trajectories
through target mass the policy under-covers pull the reward up there, and trajectories that wander off the target
(u ~ 0) push it down: the learned reward keeps what every iteration found, where f-MAX's reward u is ~0 off the
target and gives no way back.
Each update standardises the trajectory scores (a positive rescaling of the gradient: same direction, a step size
that does not swing with e^l) and bounds r_theta to (-bound, bound) with a tanh, as f-IRL clamps it to +-10.
"""

from __future__ import annotations

import torch
import torch.nn as nn


class RewardNet(nn.Module):
    """r_theta(s) over the matched features, standardised by the target's mean and std, bounded by `bound`."""

    def __init__(self, feature_mean: torch.Tensor, feature_std: torch.Tensor, hidden: tuple[int, ...],
                 bound: float = 10.0):
        super().__init__()
        self.register_buffer("feature_mean", feature_mean.float())
        self.register_buffer("feature_std", feature_std.float())
        layers, width = [], len(feature_mean)
        for h in hidden:
            layers += [nn.Linear(width, h), nn.ReLU()]
            width = h
        self.mlp = nn.Sequential(*layers, nn.Linear(width, 1))
        nn.init.zeros_(self.mlp[-1].weight)  # start from r = 0 everywhere: the first policy is SAC's max-entropy one
        nn.init.zeros_(self.mlp[-1].bias)
        self.bound = bound

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        x = (features - self.feature_mean) / self.feature_std
        return self.bound * torch.tanh(self.mlp(x).squeeze(-1) / self.bound)


def covariance_loss(net: nn.Module, features: torch.Tensor, scores: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """f-IRL's loss on trajectories `features` [E, T, d] whose per-state f-MAX rewards are `scores` [E, T], and the
    per-step returns of r_theta [E]. Its gradient is -Cov(sum_t score, sum_t grad r_theta) /
    (T std(sum_t score)): grad D_f(target || policy) times alpha / std, so descent on it is descent on the divergence."""
    episodes, horizon = scores.shape
    score = scores.sum(1)
    weight = (score - score.mean()) / score.std().clamp_min(1e-8)
    returns = net(features.reshape(episodes * horizon, -1)).reshape(episodes, horizon).sum(1) / horizon
    return -(weight * returns).mean(), returns


class FIRLRewardTrainer:
    """Owns the reward network's optimiser (a little weight decay keeps r_theta from drifting where no trajectory
    goes any more)."""

    def __init__(self, net: RewardNet, lr: float, weight_decay: float = 1e-4):
        self.net = net
        self.optim = torch.optim.Adam(net.parameters(), lr=lr, weight_decay=weight_decay)

    def update(self, features: torch.Tensor, scores: torch.Tensor) -> dict[str, torch.Tensor]:
        """One step of `covariance_loss`; returns detached statistics."""
        loss, returns = covariance_loss(self.net, features, scores)
        # The covariance ignores r_theta's level (a constant changes no policy); left alone it drifts into the bound,
        # where tanh has no gradient. This term holds the policy's mean reward at 0 and is flat in every direction
        # that keeps that mean.
        loss = loss + returns.mean() ** 2
        self.optim.zero_grad(set_to_none=True)
        loss.backward()
        self.optim.step()
        return {"reward_loss": loss.detach(), "reward_spread": returns.detach().std()}
