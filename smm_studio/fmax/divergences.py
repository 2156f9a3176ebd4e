"""The f-divergence table: each entry's f, its conjugate f*, and the policy reward as a function of the logit.

Convention (the paper's): the discriminator logit l(s) estimates log p_target(s) - log p_policy(s), u = e^l is the
density ratio, and D_f(target || policy) = E_policy[f(u)]. At the optimal critic T = f'(u), the variational bound
E_target[T] - E_policy[f*(T)] is tight, and the f-MAX policy reward is f*(f'(u)) = u f'(u) - f(u).

Why that reward trains the policy: the functional derivative of D_f(target || policy) with respect to the policy's
state density q at a state s is f(u(s)) - u(s) f'(u(s)), i.e. minus the reward. So with the discriminator held fixed
(as SAC holds it within a phase), the policy gradient of E_policy[sum_t r(s_t)] is minus the gradient of the
divergence, for every f (tests/test_divergences.py checks this on Gaussians with score-function gradients).
For forward KL the reward is u itself. Its expectation under the current policy is always 1 (the paper's appendix
"The Problem with Forward KL" reads that as "no signal"), but its gradient is not zero: it is -grad KL(target ||
policy). The released code's FAIRL reward -l e^l is kept as `fairl`: it equals -KL in value at the optimal
discriminator but not in gradient; it rewards states where the policy has slightly more mass than the target and
punishes the ones it has not reached, which on state marginals makes the policy collapse or flee.
Three more entries replace the generic reward by the forms used in practice: AIRL (l, the reverse-KL reward up to
the constant -1), GAIL's -log(1 - D) (the JS reward up to a constant) and the released code's GAIL log D, the
non-saturating form, whose gradient is that of KL(policy || target) - 2 JSD.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import torch
import torch.nn.functional as F

from smm_studio.common import UserError
from smm_studio.fmax.divergence_labels import DIVERGENCE_LABELS, DIVERGENCE_NAMES

Fn = Callable[[torch.Tensor], torch.Tensor]


@dataclass(frozen=True)
class Divergence:
    name: str  # CLI id; its one-line description is DIVERGENCE_LABELS[name]
    f: Fn  # f(u) on density ratios u > 0
    f_prime_of_logit: Fn  # T(l) = f'(e^l): the optimal variational critic as a function of the logit
    conjugate: Fn  # f*(t)
    reward_of_logit: Fn | None = None  # None: the generic f-MAX reward

    @property
    def label(self) -> str:
        return DIVERGENCE_LABELS[self.name]

    def fmax_reward(self, logit: torch.Tensor) -> torch.Tensor:
        """f*(f'(u)) = u f'(u) - f(u), u = e^l."""
        u = torch.exp(logit)
        return u * self.f_prime_of_logit(logit) - self.f(u)

    def reward(self, logit: torch.Tensor) -> torch.Tensor:
        """The reward the policy is trained on."""
        return self.reward_of_logit(logit) if self.reward_of_logit is not None else self.fmax_reward(logit)

    def variational_estimate(self, logit_target: torch.Tensor, logit_policy: torch.Tensor) -> torch.Tensor:
        """E_target[T] - E_policy[f*(T)] with T = f'(e^l): equals D_f(target || policy) at the optimal logit."""
        return self.f_prime_of_logit(logit_target).mean() - self.conjugate(self.f_prime_of_logit(logit_policy)).mean()


def _xlogx(u: torch.Tensor) -> torch.Tensor:
    return torch.special.xlogy(u, u)


# Jensen-Shannon at the f-GAN scale (2 x JSD); shared by both GAIL reward forms.
def _js_f(u: torch.Tensor) -> torch.Tensor:
    return _xlogx(u) - (u + 1.0) * torch.log((u + 1.0) / 2.0)


def _js_f_prime_of_logit(logit: torch.Tensor) -> torch.Tensor:
    return math.log(2.0) - F.softplus(-logit)


def _js_conjugate(t: torch.Tensor) -> torch.Tensor:
    return -torch.log(2.0 - torch.exp(t))


DIVERGENCES: dict[str, Divergence] = {
    d.name: d
    for d in [
        Divergence(
            "rkl",
            f=lambda u: -torch.log(u),
            f_prime_of_logit=lambda l: -torch.exp(-l),
            conjugate=lambda t: -1.0 - torch.log(-t),
            reward_of_logit=lambda l: l,
        ),
        Divergence(
            "fkl",
            f=_xlogx,
            f_prime_of_logit=lambda l: l + 1.0,
            conjugate=lambda t: torch.exp(t - 1.0),
        ),
        Divergence(
            "fairl",
            f=_xlogx,
            f_prime_of_logit=lambda l: l + 1.0,
            conjugate=lambda t: torch.exp(t - 1.0),
            reward_of_logit=lambda l: -l * torch.exp(l),
        ),
        Divergence(
            "js",
            f=_js_f,
            f_prime_of_logit=_js_f_prime_of_logit,
            conjugate=_js_conjugate,
            reward_of_logit=lambda l: -F.softplus(-l),
        ),
        Divergence(
            "js-neglog",
            f=_js_f,
            f_prime_of_logit=_js_f_prime_of_logit,
            conjugate=_js_conjugate,
            reward_of_logit=F.softplus,
        ),
        Divergence(
            "chi2",
            f=lambda u: (u - 1.0) ** 2,
            f_prime_of_logit=lambda l: 2.0 * (torch.exp(l) - 1.0),
            conjugate=lambda t: t**2 / 4.0 + t,
        ),
        Divergence(
            "hellinger",
            f=lambda u: (torch.sqrt(u) - 1.0) ** 2,
            f_prime_of_logit=lambda l: 1.0 - torch.exp(-l / 2.0),
            conjugate=lambda t: t / (1.0 - t),
        ),
        Divergence(
            "neyman",
            f=lambda u: (1.0 - u) ** 2 / u,
            f_prime_of_logit=lambda l: 1.0 - torch.exp(-2.0 * l),
            conjugate=lambda t: 2.0 - 2.0 * torch.sqrt(1.0 - t),
        ),
    ]
}

def get_divergence(name: str) -> Divergence:
    if name not in DIVERGENCES:
        raise UserError(f"unknown divergence {name!r}; choose one of: {', '.join(DIVERGENCE_NAMES)}")
    return DIVERGENCES[name]


def bound_logits(logits: torch.Tensor, low: float | None, high: float | None) -> torch.Tensor:
    """The logit a reward sees: clamped to [low, high] where given (reward_logit_min / reward_logit_max)."""
    if low is None and high is None:
        return logits
    return logits.clamp(min=low, max=high)
