"""Divergence rewards against analytic cases: the exact log density ratio of two Gaussians plugged in as the logit."""

import math

import pytest
import torch

from smm_studio import UserError
from smm_studio.fmax.divergence_labels import DIVERGENCE_LABELS
from smm_studio.fmax.divergences import DIVERGENCE_NAMES, DIVERGENCES, get_divergence

N = 1_000_000
TARGET = (0.0, 1.0)  # mean, std
POLICY = (0.5, 1.2)


def _log_pdf(x, mean, std):
    return -0.5 * ((x - mean) / std) ** 2 - math.log(std) - 0.5 * math.log(2 * math.pi)


def exact_logits(target, policy, seed=0):
    """Exact logits l = log p_target - log p_policy on target and on policy samples."""
    g = torch.Generator().manual_seed(seed)
    x_t = target[0] + target[1] * torch.randn(N, generator=g, dtype=torch.float64)
    x_p = policy[0] + policy[1] * torch.randn(N, generator=g, dtype=torch.float64)
    ratio = lambda x: _log_pdf(x, *target) - _log_pdf(x, *policy)  # noqa: E731
    return ratio(x_t), ratio(x_p)


@pytest.fixture(scope="module")
def logits():
    return exact_logits(TARGET, POLICY)


def kl_gauss(p, q):
    (mp, sp), (mq, sq) = p, q
    return math.log(sq / sp) + (sp**2 + (mp - mq) ** 2) / (2 * sq**2) - 0.5


def hellinger_gauss(p, q):
    (mp, sp), (mq, sq) = p, q
    bc = math.sqrt(2 * sp * sq / (sp**2 + sq**2)) * math.exp(-((mp - mq) ** 2) / (4 * (sp**2 + sq**2)))
    return 2 * (1 - bc)


def pearson_gauss(p, q):
    """chi2(p || q) = int p^2/q - 1, closed form for 1-D Gaussians (finite when 2 sq^2 > sp^2)."""
    (mp, sp), (mq, sq) = p, q
    v = 2 * sq**2 - sp**2
    return sq**2 / (sp * math.sqrt(v)) * math.exp((mp - mq) ** 2 / v) - 1


def js_numeric(p, q):
    """2 x Jensen-Shannon (the scale of the f used) by quadrature."""
    x = torch.linspace(-20, 20, 400_001, dtype=torch.float64)
    dp, dq = torch.exp(_log_pdf(x, *p)), torch.exp(_log_pdf(x, *q))
    m = (dp + dq) / 2
    return float(torch.trapezoid(dp * torch.log(dp / m) + dq * torch.log(dq / m), x))


CLOSED_FORM = {
    "js": lambda: js_numeric(TARGET, POLICY),
    "js-neglog": lambda: js_numeric(TARGET, POLICY),
    "rkl": lambda: kl_gauss(POLICY, TARGET),
    "fkl": lambda: kl_gauss(TARGET, POLICY),
    "fairl": lambda: kl_gauss(TARGET, POLICY),
    "chi2": lambda: pearson_gauss(TARGET, POLICY),
    "hellinger": lambda: hellinger_gauss(TARGET, POLICY),
}
# Neyman's Monte-Carlo variance is only finite when the policy is no wider than the target: equal widths.
NEYMAN_POLICY = (0.7, 1.0)


@pytest.mark.parametrize("name", DIVERGENCE_NAMES)
def test_variational_estimate_at_optimal_logit_equals_divergence(name, logits):
    div = DIVERGENCES[name]
    l_t, l_p = logits
    if name == "neyman":
        l_t, l_p = exact_logits(TARGET, NEYMAN_POLICY)
        expected = pearson_gauss(NEYMAN_POLICY, TARGET)
    else:
        expected = CLOSED_FORM[name]()
    estimate = float(div.variational_estimate(l_t, l_p))
    monte_carlo = float(div.f(torch.exp(l_p)).mean())  # D_f(target || policy) = E_policy[f(u)]
    assert estimate == pytest.approx(expected, rel=0.03, abs=2e-3)
    assert monte_carlo == pytest.approx(expected, rel=0.03, abs=2e-3)


def test_reverse_kl_fmax_reward_is_minus_kl_minus_one(logits):
    _, l_p = logits
    assert float(DIVERGENCES["rkl"].fmax_reward(l_p).mean()) == pytest.approx(-kl_gauss(POLICY, TARGET) - 1, abs=5e-3)
    # AIRL's reward is the same up to the constant.
    assert float(DIVERGENCES["rkl"].reward(l_p).mean()) == pytest.approx(-kl_gauss(POLICY, TARGET), abs=5e-3)


def test_fairl_reward_is_minus_forward_kl_in_value(logits):
    _, l_p = logits
    assert float(DIVERGENCES["fairl"].reward(l_p).mean()) == pytest.approx(-kl_gauss(TARGET, POLICY), abs=5e-3)


@pytest.mark.parametrize("policy", [(0.5, 1.2), (2.0, 1.5), (-1.0, 3.0)])
def test_forward_kl_reward_has_the_same_expectation_for_every_policy(policy):
    """E_policy[u] = int p_target = 1 for every policy (the paper's "no signal"): the value cannot rank policies,
    yet its gradient with the discriminator fixed is not zero (next test)."""
    _, l_p = exact_logits(TARGET, policy, seed=1)
    assert float(DIVERGENCES["fkl"].reward(l_p).mean()) == pytest.approx(1.0, abs=0.02)


def score_gradient(name, policy, seed=2):
    """d/d(mean, std) of E_policy'[r(l)] at policy' = policy, with l the exact logit of `policy` held fixed:
    the policy gradient SAC follows within a phase, estimated with score functions."""
    mean, std = policy
    x = mean + std * torch.randn(N, generator=torch.Generator().manual_seed(seed), dtype=torch.float64)
    r = DIVERGENCES[name].reward(_log_pdf(x, *TARGET) - _log_pdf(x, mean, std))
    r = r - r.mean()  # a baseline: same expectation, less variance
    score_mean, score_std = (x - mean) / std**2, (x - mean) ** 2 / std**3 - 1 / std
    return float((r * score_mean).mean()), float((r * score_std).mean())


def divergence_gradient(name, policy, h=1e-4):
    """d/d(mean, std) of the closed-form D_f(target || policy), by central differences."""
    mean, std = policy
    if name == "js":  # GAIL's log D = l - softplus(l): the reverse-KL reward minus the exact JS reward
        return tuple(a - b for a, b in zip(divergence_gradient("rkl", policy), divergence_gradient("js-neglog", policy)))
    d = lambda m, s: (kl_gauss((m, s), TARGET) if name == "rkl" else  # noqa: E731
                      CLOSED_FORM_OF_POLICY[name](TARGET, (m, s)))
    return (d(mean + h, std) - d(mean - h, std)) / (2 * h), (d(mean, std + h) - d(mean, std - h)) / (2 * h)


CLOSED_FORM_OF_POLICY = {"fkl": kl_gauss, "js-neglog": js_numeric, "chi2": pearson_gauss,
                         "hellinger": hellinger_gauss}


@pytest.mark.parametrize("name", ["rkl", "fkl", "js", "js-neglog", "chi2", "hellinger"])
def test_reward_gradient_is_minus_the_divergence_gradient(name):
    """The estimator each reward implements: with the discriminator fixed, the policy gradient of E[r] is
    -grad D_f(target || policy) (the functional derivative of D_f in q is -(u f'(u) - f(u))). GAIL's log D is the
    non-saturating form: it follows -grad (KL(policy || target) - 2 JSD)."""
    got = score_gradient(name, POLICY)
    expected = divergence_gradient(name, POLICY)
    for g, e in zip(got, expected):
        assert g == pytest.approx(-e, rel=0.06, abs=4e-3)


def test_fairl_gradient_collapses_and_flees_where_forward_kl_widens_and_approaches():
    """A policy narrower than the target and off its centre (as a policy starting at a point is): the forward-KL
    reward widens it and moves it toward the target; FAIRL's reward narrows it and moves it away."""
    policy = (1.0, 0.6)
    fkl_mean, fkl_std = score_gradient("fkl", policy)
    fairl_mean, fairl_std = score_gradient("fairl", policy)
    expected_mean, expected_std = divergence_gradient("fkl", policy)
    assert fkl_mean == pytest.approx(-expected_mean, rel=0.1) and fkl_mean < 0
    assert fkl_std == pytest.approx(-expected_std, rel=0.1) and fkl_std > 0
    assert fairl_mean > 0 and fairl_std < 0


def test_gail_forms_differ_by_a_constant_from_fmax_js():
    l = torch.linspace(-8, 8, 101, dtype=torch.float64)
    fmax = DIVERGENCES["js"].fmax_reward(l)
    assert torch.allclose(DIVERGENCES["js-neglog"].reward(l), fmax + math.log(2), atol=1e-9)
    assert torch.allclose(DIVERGENCES["js"].reward(l), torch.log(torch.sigmoid(l)), atol=1e-9)


@pytest.mark.parametrize("name", DIVERGENCE_NAMES)
def test_rewards_increase_with_the_logit_and_stay_finite(name):
    """Every reward prefers states the discriminator finds more target-like (FAIRL only where l < -1)."""
    l = torch.linspace(-10, 10, 201, dtype=torch.float64)
    r = DIVERGENCES[name].reward(l)
    assert torch.isfinite(r).all()
    region = l < -1.0 if name == "fairl" else torch.ones_like(l, dtype=torch.bool)
    assert (r[region].diff() > 0).all()


def test_unknown_divergence_names_the_choices():
    with pytest.raises(UserError, match="unknown divergence 'kl'.*rkl"):
        get_divergence("kl")


def test_every_divergence_has_its_label_and_every_label_a_divergence():
    assert tuple(DIVERGENCES) == DIVERGENCE_NAMES == tuple(DIVERGENCE_LABELS)
    assert all(name == d.name and d.label == DIVERGENCE_LABELS[name] for name, d in DIVERGENCES.items())
