"""SAC, discriminator and replay-buffer units: the hand-written SAC update (sac_fast) against the autograd reference
(sac), the tanh-Gaussian density, the twin critic, the target update, the direct Adam step, the folded reward pass,
the ring buffer."""

import copy
import math

import pytest
import torch
import torch.nn.functional as F

from smm_studio.fmax.buffer import ReplayBuffer
from smm_studio.fmax.discriminator import Discriminator, DiscriminatorTrainer
from smm_studio.fmax.sac import SAC, Policy, TwinQ
from smm_studio.fmax.adam import adam_step, make_adam_state
from smm_studio.fmax import sac_fast
from smm_studio.fmax.sac_fast import FastSAC

SETTINGS = [((64, 64, 64, 64), 3, 2), ((32, 32), 18, 7)]


@pytest.fixture
def float64():
    previous = torch.get_default_dtype()
    torch.set_default_dtype(torch.float64)
    yield
    torch.set_default_dtype(previous)


def assert_same_sac_state(a: SAC, b: SAC, rtol: float, atol: float, moment_atol: float) -> None:
    """Parameters, target critic, temperature and every optimiser's step count and moments agree."""
    for (name, x), (_, y) in zip(a.state_dict().items(), b.state_dict().items()):
        torch.testing.assert_close(x, y, rtol=rtol, atol=atol, msg=name)
    for name, optim in a.optimizers().items():
        other = b.optimizers()[name]
        for p, q in zip(optim.param_groups[0]["params"], other.param_groups[0]["params"]):
            for key in ("step", "exp_avg", "exp_avg_sq"):
                torch.testing.assert_close(optim.state[p][key], other.state[q][key], rtol=rtol, atol=moment_atol)


def make_sac(hidden, obs_dim, act_dim, auto_temperature=False, seed=0, kind=FastSAC) -> SAC:
    torch.manual_seed(seed)
    return kind(obs_dim, act_dim, hidden, lr=1e-3, gamma=0.99, tau=0.05, temperature=0.2,
                auto_temperature=auto_temperature, target_entropy=-float(act_dim))


@pytest.mark.parametrize("per_row_discount", [False, True])
@pytest.mark.parametrize("auto_temperature", [False, True])
@pytest.mark.parametrize("hidden,obs_dim,act_dim", SETTINGS)
def test_hand_written_update_equals_the_autograd_reference(float64, hidden, obs_dim, act_dim, auto_temperature,
                                                          per_row_discount):
    ours = make_sac(hidden, obs_dim, act_dim, auto_temperature)
    assert not ours.use_kernels  # float64: the hand-written torch passes
    reference = make_sac(hidden, obs_dim, act_dim, auto_temperature, kind=SAC)
    reference.load_state_dict(ours.state_dict())
    data = torch.Generator().manual_seed(1)
    for step in range(6):
        obs, next_obs = torch.randn(64, obs_dim, generator=data), torch.randn(64, obs_dim, generator=data)
        action = torch.rand(64, act_dim, generator=data) * 2 - 1
        reward = torch.randn(64, generator=data)
        # An n-step batch's gamma^k per row, k = 1..5.
        discount = 0.99 ** torch.randint(1, 6, (64,), generator=data).double() if per_row_discount else None
        torch.manual_seed(100 + step)  # the same noise for both (ours draws next_obs's rows first, as they do)
        got = ours.update(obs, action, reward, next_obs, discount)
        torch.manual_seed(100 + step)
        want = reference.update(obs, action, reward, next_obs, discount)
        for key in want:
            torch.testing.assert_close(got[key], want[key], rtol=1e-9, atol=1e-12)
    # Same optimiser state too, so checkpoints written by either load into the other.
    assert_same_sac_state(ours, reference, rtol=1e-9, atol=1e-12, moment_atol=1e-12)


def test_update_returns_finite_detached_stats_and_moves_every_parameter():
    sac = make_sac((16, 16), 3, 2, auto_temperature=True)
    before = {k: v.clone() for k, v in sac.state_dict().items()}
    stats = sac.update(torch.randn(32, 3), torch.rand(32, 2) * 2 - 1, torch.randn(32), torch.randn(32, 3))
    assert set(stats) == {"q_loss", "policy_loss", "entropy"}
    assert all(v.dim() == 0 and torch.isfinite(v) and not v.requires_grad for v in stats.values())
    for key, value in sac.state_dict().items():
        assert not torch.equal(value, before[key]), key


@pytest.mark.parametrize("betas", [(0.9, 0.999), (0.0, 0.999)])  # SAC's, the discriminator's
def test_adam_step_equals_optimizer_step_after_a_checkpoint_round_trip(betas):
    torch.manual_seed(0)
    params = [torch.nn.Parameter(torch.randn(5, 3)), torch.nn.Parameter(torch.randn(3))]
    twins = [torch.nn.Parameter(p.detach().clone()) for p in params]
    ours = torch.optim.Adam(params, lr=1e-2, betas=betas, fused=True)
    make_adam_state(ours)  # at once, as step() would at the first step
    reference = torch.optim.Adam(twins, lr=1e-2, betas=betas, fused=True)
    for step in range(5):
        grads = [torch.randn_like(p) for p in params]
        if step == 2:  # a reload replaces the state tensors: the direct step must pick the new ones up
            ours.load_state_dict(ours.state_dict())
        adam_step(ours, grads)
        for p, g in zip(twins, grads):
            p.grad = g.clone()
        reference.step()
    for p, q in zip(params, twins):
        torch.testing.assert_close(p, q, rtol=0, atol=1e-7)
        for key in ("step", "exp_avg", "exp_avg_sq"):
            torch.testing.assert_close(ours.state[p][key], reference.state[q][key], rtol=0, atol=1e-7)


def test_tanh_gaussian_log_prob_matches_change_of_variables(float64):
    torch.manual_seed(0)
    policy = Policy(3, 2, (16,))
    obs = torch.randn(4000, 3)
    torch.manual_seed(1)
    action, log_prob = policy.sample(obs)
    torch.manual_seed(1)
    mean, log_std = policy(obs)
    pre_tanh = mean + log_std.exp() * torch.randn_like(mean)
    expected = (torch.distributions.Normal(mean, log_std.exp()).log_prob(pre_tanh)
                - torch.log1p(-torch.tanh(pre_tanh) ** 2)).sum(-1)
    torch.testing.assert_close(action, torch.tanh(pre_tanh))
    torch.testing.assert_close(log_prob, expected, rtol=1e-8, atol=1e-8)


def test_tanh_gaussian_density_integrates_to_one_and_matches_sample_frequencies(float64, monkeypatch):
    """sample()'s log-probability, evaluated on a grid over (-1, 1) by choosing its noise, is a normalised density
    whose bin masses match the frequencies of sampled actions (Monte Carlo, 400k draws)."""
    torch.manual_seed(0)
    policy = Policy(1, 1, (8,))
    mean, std = 0.3, 0.8
    with torch.no_grad():
        policy.head.weight.zero_()
        policy.head.bias.copy_(torch.tensor([mean, math.log(std)]))
    grid = torch.linspace(-1, 1, 200_001)[1:-1]
    noise = ((torch.atanh(grid) - mean) / std)[:, None]
    with monkeypatch.context() as m:
        m.setattr(torch, "randn_like", lambda like: noise)
        with torch.no_grad():
            actions, log_prob = policy.sample(torch.zeros(len(grid), 1))
    torch.testing.assert_close(actions[:, 0], grid)
    density = log_prob.exp()
    assert torch.trapezoid(density, grid).item() == pytest.approx(1.0, abs=1e-3)
    with torch.no_grad():
        samples, _ = policy.sample(torch.zeros(400_000, 1))
    edges = torch.linspace(-1, 1, 11)
    counts = torch.histc(samples[:, 0], bins=10, min=-1, max=1) / len(samples)
    for k in range(10):
        inside = (grid >= edges[k]) & (grid <= edges[k + 1])
        mass = torch.trapezoid(density[inside], grid[inside]).item()
        assert counts[k].item() == pytest.approx(mass, abs=4 * math.sqrt(mass * (1 - mass) / len(samples)) + 2e-3)


def test_twin_q_equals_two_separate_mlps_with_the_same_weights(float64):
    torch.manual_seed(0)
    q = TwinQ(5, 3, (16, 16))
    obs, action = torch.randn(50, 5), torch.randn(50, 3)
    out = q(obs, action)
    assert out.shape == (2, 50)
    for k in range(2):
        x = torch.cat([obs, action], -1)
        for i, (w, b) in enumerate(zip(q.weights, q.biases)):
            x = F.linear(x, w[k].t(), b[k, 0])
            if i < len(q.weights) - 1:
                x = torch.relu(x)
        torch.testing.assert_close(out[k], x.squeeze(-1))


def test_target_critic_moves_by_tau_towards_the_updated_critic(float64):
    sac = make_sac((16, 16), 3, 2)
    with torch.no_grad():
        for p in sac.q_target.parameters():
            p.add_(torch.randn_like(p))
    old_target = [p.clone() for p in sac.q_target.parameters()]
    sac.update(torch.randn(32, 3), torch.rand(32, 2) * 2 - 1, torch.randn(32), torch.randn(32, 3))
    for old, new, q in zip(old_target, sac.q_target.parameters(), sac.q.parameters()):
        torch.testing.assert_close(new, (1 - sac.tau) * old + sac.tau * q)


def test_reward_logits_equal_eval_mode_forward():
    torch.manual_seed(0)
    disc = Discriminator(torch.tensor([1.0, -2.0]), torch.tensor([3.0, 0.5]), hidden=32, blocks=3)
    trainer = DiscriminatorTrainer(disc, lr=1e-3, grad_pen_weight=1.0)
    for _ in range(20):  # non-trivial running statistics and affine parameters
        trainer.update(torch.randn(128, 2) * 3 + 1, torch.randn(128, 2))
    features = torch.randn(2500, 2) * 4  # not a multiple of the chunk size; some logits clamped
    disc.eval()
    with torch.no_grad():
        expected = disc(features)
    disc.train()
    got = disc.logits_eval(features, chunk=1024)
    torch.testing.assert_close(got, expected, rtol=1e-5, atol=1e-5)
    assert disc.training
    torch.testing.assert_close(disc.logits_eval(features, chunk=7), got, rtol=1e-5, atol=1e-5)  # float32 sums, blocked otherwise


def test_gradient_penalty_on_a_subset_is_the_penalty_of_those_rows():
    """grad_pen_batch m: the penalty is WGAN-GP's on interpolates of the batches' first m rows, nothing else."""
    torch.manual_seed(0)
    disc = Discriminator(torch.zeros(2), torch.ones(2), hidden=16, blocks=2)
    target, policy = torch.randn(64, 2) + 2, torch.randn(64, 2)
    for m, rows in ((None, 64), (16, 16), (1000, 64)):
        trainer = DiscriminatorTrainer(disc, lr=1e-3, grad_pen_weight=1.0, grad_pen_batch=m)
        state = {k: v.clone() for k, v in disc.state_dict().items()}
        trainer.generator.manual_seed(3)
        got = trainer.update(target, policy)["grad_pen"]
        disc.load_state_dict(state)  # undo the step for the reference (train-mode BatchNorm: batch statistics)
        eps = torch.rand(rows, 1, generator=torch.Generator().manual_seed(3))
        mixed = (eps * target[:rows] + (1 - eps) * policy[:rows]).requires_grad_(True)
        (grad,) = torch.autograd.grad(disc(mixed).sum(), mixed)
        torch.testing.assert_close(got, (grad.norm(dim=1) - 1).pow(2).mean())


def test_a_lazy_penalty_steps_as_k_times_the_penalty_on_every_kth_update_and_as_none_between():
    torch.manual_seed(0)
    lazy = DiscriminatorTrainer(Discriminator(torch.zeros(2), torch.ones(2), hidden=16, blocks=2), lr=1e-2,
                                grad_pen_weight=0.5, grad_pen_every=3, seed=1)
    penalties = []
    for update in range(6):
        target, policy = torch.randn(64, 2) + 2, torch.randn(64, 2)
        # The same step by a trainer that penalises every update: 1.5 on the lazy one's penalised updates, else 0.
        reference = DiscriminatorTrainer(copy.deepcopy(lazy.disc), lr=1e-2,
                                         grad_pen_weight=1.5 if update % 3 == 0 else 0.0)
        reference.optim.load_state_dict(copy.deepcopy(lazy.optim.state_dict()))  # its tensors, not shared
        reference.generator.set_state(lazy.generator.get_state())
        penalties.append(float(lazy.update(target, policy)["grad_pen"]))
        reference.update(target, policy)
        for got, want in zip(lazy.disc.parameters(), reference.disc.parameters()):
            torch.testing.assert_close(got, want, rtol=1e-6, atol=1e-7)
    # Between its updates the last penalty computed is reported.
    assert penalties[0] > 1e-3 and penalties[1] == penalties[2] == penalties[0] != penalties[3]


def test_an_accuracy_cap_skips_the_step_on_pairs_classified_above_it_and_only_those():
    torch.manual_seed(0)
    capped = DiscriminatorTrainer(Discriminator(torch.zeros(2), torch.ones(2), hidden=16, blocks=2), lr=1e-2,
                                  grad_pen_weight=0.1)
    skipped = []
    for _ in range(60):  # separable: the accuracy climbs past the cap within a few steps
        target, policy = torch.randn(64, 2) + 3, torch.randn(64, 2)
        before = [p.detach().clone() for p in capped.disc.parameters()]
        steps = int(capped.optim.state[capped.optim.param_groups[0]["params"][0]]["step"])
        stats = capped.update(target, policy, accuracy_cap=0.8)
        moved = any(not torch.equal(a, b) for a, b in zip(before, capped.disc.parameters()))
        stepped = int(capped.optim.state[capped.optim.param_groups[0]["params"][0]]["step"]) - steps
        assert bool(stats["skipped"]) == (float(stats["disc_accuracy"]) > 0.8) == (not moved) == (stepped == 0)
        skipped.append(bool(stats["skipped"]))
    assert not skipped[0] and sum(skipped) > 30  # it trained first, then held


def test_an_uncapped_discriminator_steps_on_every_pair():
    torch.manual_seed(0)
    trainer = DiscriminatorTrainer(Discriminator(torch.zeros(2), torch.ones(2), hidden=16, blocks=2), lr=1e-2,
                                   grad_pen_weight=0.1)
    stats = [trainer.update(torch.randn(64, 2) + 3, torch.randn(64, 2)) for _ in range(30)]
    assert max(float(s["disc_accuracy"]) for s in stats) > 0.95 and not any(bool(s["skipped"]) for s in stats)


def test_gradient_penalty_per_length_is_the_penalty_of_features_in_that_unit():
    """grad_pen_length L: on features x = L u, the same net (its input standardised by L) gets the penalty and the
    step that the default (per-unit) penalty gives on u, so the discriminator's resolution follows the length."""
    length = 0.05
    results = []
    for scale, grad_pen_length in ((1.0, 1.0), (length, length)):
        torch.manual_seed(0)
        disc = Discriminator(torch.zeros(2), torch.full((2,), scale), hidden=16, blocks=2)
        trainer = DiscriminatorTrainer(disc, lr=1e-2, grad_pen_weight=1.0, grad_pen_length=grad_pen_length)
        torch.manual_seed(1)
        target, policy = torch.randn(64, 2) + 2, torch.randn(64, 2)
        stats = trainer.update(target * scale, policy * scale)
        results.append((stats["grad_pen"], disc.head.weight.detach().clone()))
    (pen_unit, head_unit), (pen_scaled, head_scaled) = results
    assert pen_unit > 1e-3  # the test would be vacuous at a zero penalty
    torch.testing.assert_close(pen_scaled, pen_unit, rtol=1e-4, atol=1e-6)
    torch.testing.assert_close(head_scaled, head_unit, rtol=1e-4, atol=1e-6)


def test_a_penalty_per_radius_lets_the_discriminator_tell_a_thin_circle_from_the_disc_inside_it():
    """Issue 39's arm failure in miniature: target a 1 cm-thin circle of radius 15 cm (metres, as the arm's tip),
    policy states filling the disc inside it. With the slope held near 1 per metre the logit stays flat (a
    policy on the disc is rewarded as on the curve); per 5 cm radius it falls from the curve to the disc's centre."""
    def ring_and_disc(g: torch.Generator, n: int = 4000):
        a, b = torch.rand(n, generator=g) * 2 * math.pi, torch.rand(n, generator=g) * 2 * math.pi
        ring = torch.stack([0.15 * a.cos(), 0.15 * a.sin(), torch.zeros(n)], 1) + 0.01 * torch.randn(n, 3, generator=g)
        r = 0.12 * torch.rand(n, generator=g).sqrt()
        disc = torch.stack([r * b.cos(), r * b.sin(), 0.01 * torch.randn(n, generator=g)], 1)
        return ring, disc

    contrasts = {}
    for length in (1.0, 0.05):
        torch.manual_seed(0)
        g = torch.Generator().manual_seed(0)
        ring, disc_states = ring_and_disc(g)
        disc = Discriminator(ring.mean(0), ring.std(0).clamp_min(1e-3), hidden=64, blocks=2)
        trainer = DiscriminatorTrainer(disc, lr=3e-4, grad_pen_weight=0.1, grad_pen_batch=128, grad_pen_length=length)
        for _ in range(300):
            trainer.update(ring[torch.randint(0, 4000, (256,), generator=g)],
                           disc_states[torch.randint(0, 4000, (256,), generator=g)])
        centre = disc_states[disc_states[:, :2].norm(dim=1) < 0.06]
        contrasts[length] = (disc.logits_eval(ring).mean() - disc.logits_eval(centre).mean()).item()
    assert contrasts[1.0] < 0.1
    assert contrasts[0.05] > 0.4


def test_buffer_ring_wraps_and_recent_samples_only_the_newest():
    buf = ReplayBuffer(capacity=10, obs_dim=1, act_dim=1, feature_dim=1)

    def add(values):
        col = torch.tensor(values, dtype=torch.float32)[:, None]
        buf.add(obs=col, action=col, next_obs=col, next_features=col)

    add(range(6))
    assert (buf.pos, buf.size) == (6, 6)
    add(range(6, 13))  # wraps: 10, 11, 12 overwrite 0, 1, 2
    assert (buf.pos, buf.size) == (3, 10)
    assert buf.data["obs"][:, 0].tolist() == [10, 11, 12, 3, 4, 5, 6, 7, 8, 9]
    sample = buf.sample(2000)
    assert set(sample["obs"][:, 0].tolist()) == set(range(3, 13))
    assert all(torch.equal(sample["obs"], sample[k]) for k in ReplayBuffer.FIELDS if k != "last")
    assert set(buf.sample_features(2000)[:, 0].tolist()) == set(range(3, 13))
    assert set(buf.sample_recent_features(2000, recent=4)[:, 0].tolist()) == {9, 10, 11, 12}
    assert set(buf.sample_recent_features(500, recent=100)[:, 0].tolist()) == set(range(3, 13))  # capped at size
    restored = ReplayBuffer(capacity=10, obs_dim=1, act_dim=1, feature_dim=1)
    restored.load_state_dict(buf.state_dict())
    assert (restored.pos, restored.size) == (3, 10) and torch.equal(restored.data["obs"], buf.data["obs"])


def test_n_step_samples_follow_each_env_to_its_episode_end_or_the_newest_step():
    # 2 envs, episodes of 3 steps, room for 8 steps: after 10 the first 2 steps are overwritten. Row value 10 t + env.
    buf = ReplayBuffer(capacity=16, obs_dim=1, act_dim=1, feature_dim=1)
    for t in range(10):
        col = torch.tensor([10.0 * t, 10.0 * t + 1])[:, None]
        buf.add(obs=col, action=col, next_obs=col, next_features=col, last=torch.full((2,), t % 3 == 2))
    batch = buf.sample_n_step(3000, steps=3, gamma=0.5)
    returns = (buf.data["next_features"][batch["rows"], 0] * batch["weights"]).sum(1)
    seen = set()
    for i in range(3000):
        t, env = divmod(int(batch["obs"][i, 0]), 10)
        k = min(3, 3 - t % 3, 10 - t)  # to the episode's end, or to the newest step (t = 9)
        seen.add((t, k))
        assert batch["discount"][i] == 0.5 ** k
        assert batch["next_obs"][i, 0] == 10 * (t + k - 1) + env
        assert returns[i] == sum(0.5 ** j * (10 * (t + j) + env) for j in range(k))
    assert {t for t, _ in seen} == set(range(2, 10)) and {k for _, k in seen} == {1, 2, 3}
    # Envs reset mid-episode (a resumed run): their newest rows end their episodes.
    buf.end_episodes()
    assert buf.data["last"][(buf.pos - 1 - torch.arange(2)) % 16].all()
    assert not buf.data["last"][(buf.pos - 5 - torch.arange(2)) % 16].any()  # t = 7 stays mid-episode
    # A checkpoint from before `last` existed: no row continues into the next.
    state = buf.state_dict()
    del state["data"]["last"]
    old = ReplayBuffer(capacity=16, obs_dim=1, act_dim=1, feature_dim=1)
    old.load_state_dict(state)
    assert (old.sample_n_step(100, steps=3, gamma=0.5)["discount"] == 0.5).all()
    # Adds of another size break the stride an env's next row is found by.
    zeros = torch.zeros(3, 1)
    buf.add(obs=zeros, action=zeros, next_obs=zeros, next_features=zeros)
    with pytest.raises(ValueError, match="fixed size"):
        buf.sample_n_step(10, steps=3, gamma=0.5)


@pytest.mark.parametrize("hidden,wide_layers", [((64, 64), []), ((256, 256), [1]), ((128, 256, 64), [1]),
                                                ((128, 128, 128), [1, 2])])
def test_bfloat16_runs_only_wide_hidden_to_hidden_layers(hidden, wide_layers):
    sac = FastSAC(18, 7, hidden, 1e-3, 0.9, 0.01, 1.0, False, -7.0, wide_dtype=torch.bfloat16)
    assert [i for i, d in enumerate(sac._layer_dtypes) if d is torch.bfloat16] == wide_layers
    assert sac._layer_dtypes.count(None) == len(hidden) + 1 - len(wide_layers)


@pytest.mark.parametrize("speedup,expected", [(0.4, None), (1.2, None), (1.3, torch.bfloat16), (3.0, torch.bfloat16)])
def test_auto_precision_follows_the_measured_bfloat16_speedup(monkeypatch, speedup, expected):
    """"auto" decides by the matmul timing, not by a CPU flag: emulated bfloat16 (slower) and a marginal gain keep
    float32; "float32" and "bfloat16" ignore the measurement."""
    monkeypatch.setattr(sac_fast, "bfloat16_speedup", lambda: speedup)
    assert sac_fast.wide_dtype("auto") is expected
    assert sac_fast.wide_dtype("float32") is None
    assert sac_fast.wide_dtype("bfloat16") is torch.bfloat16


def relative_error(got: torch.Tensor, want: torch.Tensor) -> float:
    return ((got - want).norm() / want.norm()).item()


def test_bfloat16_wide_layers_give_float32_gradients_close_to_float32_ones():
    """Mixed precision changes rounding only: every gradient is float32 and close to the all-float32 one (a hand-
    written backward with a wrong or missing term would be off by ~100%). Not bit-close: rounding flips the ReLU of
    rows whose pre-activation is near zero, which moves single entries by a row's gradient; far below minibatch
    noise."""
    full = make_sac((128, 128), 18, 7)
    mixed = FastSAC(18, 7, (128, 128), lr=1e-3, gamma=0.99, tau=0.05, temperature=0.2, auto_temperature=False,
                    target_entropy=-7.0, wide_dtype=torch.bfloat16)
    mixed.load_state_dict(full.state_dict())
    data = torch.Generator().manual_seed(1)
    obs, next_obs = torch.randn(256, 18, generator=data), torch.randn(256, 18, generator=data)
    action = torch.rand(256, 7, generator=data) * 2 - 1
    critic_in = torch.cat([obs, action], -1)
    grad_q = torch.randn(2, 256, 1, generator=data)
    grad_head = torch.randn(256, 14, generator=data)
    grads = {}
    for name, sac in (("full", full), ("mixed", mixed)):
        q_layers = sac._compute_weights(sac.q.weights, sac.q.biases)
        acts, q_out = sac._q_forward(critic_in, q_layers)
        policy_layers = sac._compute_weights(sac._policy_w, sac._policy_b)
        policy_acts, head = sac._policy_forward(obs, policy_layers)
        grads[name] = (q_out, head, sac._q_grads(acts, grad_q, q_layers),
                       sac._policy_grads(policy_acts, grad_head, policy_layers))
    (q_full, head_full, q_grads_full, pol_grads_full) = grads["full"]
    (q_mixed, head_mixed, q_grads_mixed, pol_grads_mixed) = grads["mixed"]
    assert q_mixed.dtype == head_mixed.dtype == torch.float32
    assert relative_error(q_mixed, q_full) < 0.02 and relative_error(head_mixed, head_full) < 0.02
    for got, want in zip(q_grads_mixed + pol_grads_mixed, q_grads_full + pol_grads_full):
        assert got.dtype == torch.float32 and got.shape == want.shape
        assert relative_error(got, want) < 0.15
    flat = [torch.cat([g.flatten() for g in gs]) for gs in (q_grads_mixed + pol_grads_mixed,
                                                                 q_grads_full + pol_grads_full)]
    assert relative_error(*flat) < 0.05
    torch.manual_seed(5)
    stats_full = full.update(obs, action, torch.randn(256), next_obs)
    torch.manual_seed(5)
    stats_mixed = mixed.update(obs, action, torch.randn(256), next_obs)
    for key in stats_full:
        torch.testing.assert_close(stats_mixed[key], stats_full[key], rtol=0.02, atol=0.02)
    for p in mixed.parameters():
        assert p.dtype == torch.float32
