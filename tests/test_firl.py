"""f-IRL's reward gradient against an analytic case, and the method's plumbing (reward net, episodes, checkpoints)."""

import math

import pytest
import torch
import torch.nn as nn

from smm_studio.fmax.divergences import DIVERGENCES
from smm_studio.fmax.firl import RewardNet, covariance_loss

TARGET = (0.0, 1.0)
N = 400_000


def _log_pdf(x, mean, std):
    return -0.5 * ((x - mean) / std) ** 2 - math.log(std) - 0.5 * math.log(2 * math.pi)


def kl_gauss(p, q):
    (mp, sp), (mq, sq) = p, q
    return math.log(sq / sp) + (sp**2 + (mp - mq) ** 2) / (2 * sq**2) - 0.5


class QuadraticReward(nn.Module):
    """r(s) = a s + b s^2: with temperature 1 the max-entropy state density exp(r) is N(-a / 2b, -1 / 2b)."""

    def __init__(self, a, b):
        super().__init__()
        self.a = nn.Parameter(torch.tensor(a, dtype=torch.float64))
        self.b = nn.Parameter(torch.tensor(b, dtype=torch.float64))

    def forward(self, x):
        x = x.squeeze(-1)
        return self.a * x + self.b * x**2

    def density(self):
        var = -1 / (2 * float(self.b))
        return float(self.a) * var, math.sqrt(var)


@pytest.mark.parametrize("name, expected", [("fkl", lambda p: kl_gauss(TARGET, p)), ("rkl", lambda p: kl_gauss(p, TARGET))])
def test_covariance_loss_descends_the_divergence(name, expected):
    """One-step trajectories whose states are drawn from exp(r_theta): f-IRL's theorem says the loss gradient times
    std(score) is grad_theta D_f(target || rho_theta). Checked against finite differences of the closed form."""
    net = QuadraticReward(0.8, -1 / (2 * 1.5**2))  # rho_theta = N(0.8 * 2.25, 1.5)
    mean, std = net.density()
    x = mean + std * torch.randn(N, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    scores = DIVERGENCES[name].reward(_log_pdf(x, *TARGET) - _log_pdf(x, mean, std))
    loss, _ = covariance_loss(net, x.reshape(N, 1, 1), scores.reshape(N, 1))
    loss.backward()
    got = torch.stack([net.a.grad, net.b.grad]) * scores.std()

    def divergence(a, b):
        var = -1 / (2 * b)
        return expected((a * var, math.sqrt(var)))

    a, b, h = float(net.a), float(net.b), 1e-5
    want = torch.tensor([(divergence(a + h, b) - divergence(a - h, b)) / (2 * h),
                         (divergence(a, b + h) - divergence(a, b - h)) / (2 * h)], dtype=torch.float64)
    torch.testing.assert_close(got, want, rtol=0.05, atol=0.01)


def test_reward_net_starts_at_zero_and_stays_bounded():
    net = RewardNet(torch.zeros(2), torch.ones(2), hidden=(16,), bound=3.0)
    x = torch.randn(100, 2)
    assert torch.equal(net(x), torch.zeros(100))
    with torch.no_grad():
        net.mlp[-1].bias.fill_(5.0)
    torch.testing.assert_close(net(x), torch.full((100,), 3.0 * math.tanh(5.0 / 3.0)))
