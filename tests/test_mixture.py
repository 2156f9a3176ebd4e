"""The policy mixture (config.policy_mixture, smm_studio/fmax/mixture.py): each episode acts with one member drawn at
its start; the members are the run's policy at its last evaluations, halved where that policy alone ranked higher;
a mixture of two policies that each cover one ray matches a target of both where either alone cannot."""

import copy
import dataclasses

import numpy as np
import pytest
import torch

from smm_studio import FMax
from smm_studio.fmax.config import TrainConfig
from smm_studio.fmax.mixture import PolicyMixture
from smm_studio.fmax.sac import Policy
from smm_studio.fmax.trainer import Learner, Trainer, load_agent, rollout_features
from smm_studio.metrics import mass_tv
from smm_studio.runs import RunStore
from smm_studio.runs.store import create_run
from smm_studio.targets import Target

TINY = dict(warmup_steps=960, eval_every_steps=480, initial_disc_updates=5, num_envs=8, steps_per_iter=480,
            sac_updates_per_iter=5, eval_episodes=4, checkpoint_every_s=1e9, policy_mixture_from=0)


def going(direction, hidden=(8,)) -> Policy:
    """A policy whose deterministic action is tanh(3) ~ 1 along `direction` wherever it is."""
    policy = Policy(3, 2, hidden)
    with torch.no_grad():
        for p in policy.parameters():
            p.zero_()
        policy.head.bias[:2] = 3.0 * torch.tensor(direction, dtype=torch.float32)
    return policy


def test_each_row_acts_with_its_member_and_draws_a_new_one_only_at_an_episode_start():
    policies = [going((1, 0)), going((-1, 0)), going((0, 1))]
    mixture = PolicyMixture(policies[0], size=2)
    for policy in policies:  # the third replaces the first: the newest two are kept
        mixture.add(policy)
    assert mixture.members == 2 and int(mixture.added) == 3
    obs = torch.zeros(400, 3)
    torch.manual_seed(0)
    first = mixture.act(obs, torch.ones(400, dtype=torch.bool), deterministic=True)
    members = mixture.row_members.clone()
    expected = torch.stack([policies[2].act(obs[:1], True)[0], policies[1].act(obs[:1], True)[0]])  # slots 0, 1
    torch.testing.assert_close(first, expected[members])
    assert 160 < int((members == 0).sum()) < 240  # uniform over the two
    again = mixture.act(obs, torch.zeros(400, dtype=torch.bool), deterministic=True)
    torch.testing.assert_close(again, first)  # no episode starts: every row keeps its member
    starts = torch.arange(400) < 200
    mixture.act(obs, starts, deterministic=True)
    assert torch.equal(mixture.row_members[200:], members[200:])
    assert not torch.equal(mixture.row_members[:200], members[:200])


def test_a_mixture_saves_only_its_members_and_loads_back_to_act_as_before(tmp_path):
    policies = [going((1, 0)), going((-1, 0)), going((0, 1))]
    for added in (0, 2, 3):  # empty, part-filled, full and wrapped (the third replaced the first)
        mixture = PolicyMixture(policies[0], size=2)
        for policy in policies[:added]:
            mixture.add(policy)
        torch.save(mixture.state_dict(), tmp_path / "mixture.pt")
        state = torch.load(tmp_path / "mixture.pt", weights_only=True)
        assert state["head.weight"].shape[0] == mixture.members
        loaded = PolicyMixture(policies[0], size=2)
        loaded.load_state_dict(state)
        assert loaded.members == mixture.members and int(loaded.added) == int(mixture.added)
        for got, want in zip(loaded.state_dict().values(), mixture.state_dict().values()):
            torch.testing.assert_close(got, want)
        loaded.add(policies[1])  # the next member goes where it would have gone
        mixture.add(policies[1])
        for got, want in zip(loaded.buffers(), mixture.buffers()):
            torch.testing.assert_close(got, want)
    empty = PolicyMixture(Policy(3, 2, (64,) * 4), size=32)
    torch.save(empty.state_dict(), tmp_path / "empty.pt")
    assert (tmp_path / "empty.pt").stat().st_size < 10_000


def two_rays(horizon=40) -> Target:
    """States along x from 0 to +40 and to -40 in equal shares (a point at full speed one way or the other)."""
    rng = np.random.default_rng(0)
    samples = np.concatenate([rng.uniform(0, 40, (2000, 1)) * [[1, 0]], rng.uniform(0, 40, (2000, 1)) * [[-1, 0]]])
    return Target(samples=samples + rng.normal(0, 0.3, samples.shape), feature_names=("x", "y"), env="point-mass",
                  horizon=horizon, name="two-rays")


def test_a_mixture_of_two_one_ray_policies_matches_two_rays_where_each_alone_cannot():
    target = two_rays()
    config = TrainConfig(env="point-mass", horizon=target.horizon, hidden=[8])
    single, agent = Learner(config, target), Learner(dataclasses.replace(config, policy_mixture=2), target)
    for direction in ((1, 0), (-1, 0)):
        single.sac.policy.load_state_dict(going(direction).state_dict())
        alone = rollout_features(single, 200, True, seed=1).reshape(-1, 2)
        assert mass_tv(alone, target.samples, 2.0) > 0.45  # all on one side
        agent.mixture.add(single.sac.policy)
    both = rollout_features(agent, 200, True, seed=1).reshape(-1, 2)
    assert mass_tv(both, target.samples, 2.0) < 0.15
    assert 0.4 < (both[:, 0] > 0).mean() < 0.6


@pytest.mark.parametrize("members, kept", [(((-1, 0),), 2), (((0, 1), (0, 1)), 1),
                                           (((0, 1), (0, 1), (0, 1), (1, 0)), 2)])
def test_where_the_policy_alone_ranks_above_the_mixture_the_mixture_keeps_its_newer_half(tmp_path, members, kept):
    # The policy goes +x. With a -x member the mixture covers both rays and is kept whole; with members that go
    # off the target (+y) the policy alone matches better, and the mixture keeps its newer half: the policy alone
    # (1 of 3), or the policy and the +x member before it (2 of 5), evaluated again.
    target = two_rays()
    config = TrainConfig(env="point-mass", horizon=target.horizon, hidden=[8], policy_mixture=8, eval_episodes=40,
                         eval_deterministic=True, render_frames=False)
    trainer = Trainer(create_run(RunStore(tmp_path), config.to_json(), target))
    agent = trainer.agent
    for direction in members:
        agent.mixture.add(going(direction))
    agent.sac.policy.load_state_dict(going((1, 0)).state_dict())
    rollouts, figures = trainer.evaluate_policy(seed=3, frame=None)
    assert figures["mixture_members"] == agent.mixture.members == kept
    kept_first = going((-1, 0) if kept == len(members) + 1 else (1, 0))
    torch.testing.assert_close(agent.mixture.head.bias[0], kept_first.head.bias)
    left = (rollouts[..., 0] < 0).mean()
    assert 0.2 < left < 0.8 if kept == len(members) + 1 else left == 0  # the figures are those of what is kept
    up = (rollouts[..., 1] > 1).mean()
    assert up == 0  # no member that goes up is left
    trainer.env.close()


def test_the_newest_member_is_the_evaluated_policy_and_the_mixture_resumes_with_the_run(tmp_path):
    agent = FMax(env="point-mass", seed=0, run_dir=tmp_path / "pm", policy_mixture=3, **TINY)
    agent.learn(env_steps=2880, progress=False)  # evaluations at 960, 1440, 1920, 2400, 2880
    rows = agent.run.metrics()
    sizes = [row["mixture_members"] for row in rows]
    assert sizes[0] == 1 and all(1 <= n <= 3 for n in sizes)
    assert all(b in (min(a + 1, 3), min(a + 1, 3) // 2) for a, b in zip(sizes, sizes[1:]))  # joined, or halved
    mixture = agent.agent.mixture
    assert mixture.members == sizes[-1]
    newest = (int(mixture.added) - 1) % mixture.size
    torch.testing.assert_close(mixture.head.weight[newest], agent.agent.policy.head.weight)  # trained no further

    latest, best = load_agent(agent.run_dir), load_agent(agent.run_dir, "best")
    torch.testing.assert_close(latest.mixture.state_dict(), mixture.state_dict())
    best_row = next(row for row in rows if row["env_steps"] == best.counters["env_steps"])
    assert best.mixture.members == best_row["mixture_members"]  # the mixture as it was then

    again = FMax.load(agent.run_dir)
    again.learn(env_steps=960, progress=False)  # two more evaluations
    assert len(again.run.metrics()) == len(rows) + 2
    assert again.agent.mixture.members == again.run.metrics()[-1]["mixture_members"]


def test_a_mixture_from_later_env_steps_acts_as_the_policy_alone_until_then(tmp_path):
    """Before policy_mixture_from the run evaluates and acts with its policy alone, trained as without a mixture."""
    alone = FMax(env="point-mass", seed=0, run_dir=tmp_path / "alone", policy_mixture=None, **TINY)
    alone.learn(env_steps=2880, progress=False)
    late = FMax(env="point-mass", seed=0, run_dir=tmp_path / "late", policy_mixture=3,
                **TINY | {"policy_mixture_from": 1920})
    late.learn(env_steps=2880, progress=False)  # evaluations at 960, 1440, 1920, 2400, 2880
    rows, alone_rows = late.run.metrics(), alone.run.metrics()
    assert [row["mixture_members"] for row in rows[:2]] == [0, 0] and rows[2]["mixture_members"] == 1
    for row, alone_row in zip(rows[:2], alone_rows[:2]):
        assert row["kl_policy_target"] == alone_row["kl_policy_target"]
    assert all(row["mixture_members"] >= 1 for row in rows[2:])
    torch.testing.assert_close(late.agent.policy.head.weight, alone.agent.policy.head.weight)


def test_predict_draws_members_at_the_envs_time_zero(tmp_path):
    agent = FMax(env="point-mass", seed=0, run_dir=tmp_path / "pm", policy_mixture=3, **TINY)
    agent.learn(env_steps=2880, progress=False)
    env = agent.make_env()
    obs, _ = env.reset(seed=0)
    drawn = []
    for _ in range(12):  # a new episode each time from time 0: its member is drawn again
        agent.predict(obs)
        drawn.append(int(agent.agent.mixture.row_members[0]))
        mid = copy.deepcopy(obs)
        mid[-1] = 0.5
        agent.predict(mid)
        assert int(agent.agent.mixture.row_members[0]) == drawn[-1]  # mid-episode: the same member
    assert len(set(drawn)) > 1


def test_a_mujoco_mixture_run_keeps_one_frame_of_what_it_acts_with(tmp_path):
    agent = FMax(env="pusher-draw", seed=0, run_dir=tmp_path / "pd", policy_mixture=4, render_frames=True,
                 warmup_steps=200, steps_per_iter=200, num_envs=4, horizon=20, eval_every_steps=200,
                 initial_disc_updates=2, sac_updates_per_iter=2, eval_episodes=4, checkpoint_every_s=1e9)
    agent.learn(env_steps=1000, progress=False)
    frames = sorted(p.name for p in agent.run.frame_path().parent.glob("*.jpg"))
    assert frames == ["frame.jpg"]  # the policy-alone evaluation's frame is either moved there or removed
    assert agent.run.metrics()[-1]["mixture_members"] >= 1
