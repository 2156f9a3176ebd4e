"""Short f-MAX training runs, judged by measured match metrics (budgets in env steps, never seconds)."""

import json
import re
import warnings

import numpy as np
import pytest
import torch

from smm_studio.common import UserError
from smm_studio.fmax.config import DEFAULT_MINUTES, TrainConfig, with_budget
from smm_studio.fmax.presets import preset_config
from smm_studio.fmax.trainer import BEST_KEYS, BudgetSpentError, Learner, Trainer, load_agent, rollout_features
from smm_studio.metrics import match_score
from smm_studio.runs import RunStore
from smm_studio.runs.checkpoint import load_best_policy, save_best_policy
from smm_studio.runs.store import create_run
from smm_studio.envs.fetch import TABLE_CENTER
from smm_studio.targets import Target, make_scripted

FAST = dict(num_envs=8, steps_per_iter=480, warmup_steps=960, eval_every_steps=2400, initial_disc_updates=50,
            disc_recent_episodes=1, checkpoint_every_s=1e9, eval_episodes=16, temperature=0.5)


def blob_target(centre=(6.0, 0.0), std=0.7, horizon=40) -> Target:
    samples = np.random.default_rng(0).normal(centre, std, size=(2000, 2))
    return Target(samples=samples, feature_names=("x", "y"), env="point-mass", horizon=horizon, name="blob")


def train_blob(tmp_path, divergence: str, env_steps: int = 19_200):
    config = preset_config("fast", "point-mass", divergence=divergence, horizon=40, target_name="blob",
                           env_steps=env_steps, **FAST)
    run = create_run(RunStore(tmp_path), config.to_json(), blob_target())
    Trainer(run).train()
    return run


@pytest.mark.slow
@pytest.mark.parametrize("divergence", ["rkl", "js"])
def test_training_moves_the_state_marginal_onto_the_infinity_target(tmp_path, divergence):
    """The default preset on the paper's infinity target, 96k env steps (about 30 s). At 72k, under the 64-wide
    discriminator of 2026-12-24 (more env steps to a match, fewer seconds), the js run's Chamfer distance had fallen
    to 0.67 of its first, short of 0.6; js first matched infinity at 76.8k (seed 0, time_to_match.py)."""
    config = preset_config("fast", "point-mass", divergence=divergence, horizon=120, target_name="infinity",
                           env_steps=96_000, checkpoint_every_s=1e9)
    run = create_run(RunStore(tmp_path), config.to_json(), make_scripted("infinity"))
    Trainer(run).train()
    rows = run.metrics()
    assert [r["env_steps"] for r in rows] == sorted(r["env_steps"] for r in rows)
    first, last = rows[0], rows[-1]
    assert last["chamfer"] < 0.6 * first["chamfer"]
    assert last["kl_policy_target"] < first["kl_policy_target"] - 0.5
    assert last["precision"] > first["precision"] + 0.15
    assert run.status()["state"] == "finished"


@pytest.mark.slow
def test_bfloat16_wide_layers_still_match_a_blob(tmp_path):
    """Mixed precision (forced, so it runs on CPUs without AMX too) on 128-wide nets moves the policy onto the blob
    6 units from its start. 19.2k env steps is a short, noisy run for 128-wide nets: over 4 seeds each, bfloat16 and
    float32 (C++ and torch updates) reached best precision 0.42-0.90 and min chamfer 0.23-0.89 in the second half;
    a policy left at its start scores precision 0 and chamfer ~6."""
    # The spread above was measured with the discriminator in step and point-mass's schedule before 2026-12-23,
    # pinned here: the thread's one-phase lag slows a run this short (3 seeds: best precision 0.16-0.55 against
    # 0.51-0.85), and the matmuls' precision, not the schedule, is what this test is about.
    config = preset_config("fast", "point-mass", divergence="rkl", horizon=40, target_name="blob", env_steps=19_200,
                           hidden=(128, 128), matmul_precision="bfloat16", parallel_discriminator=False,
                           sac_updates_per_iter=60, disc_updates_per_iter=10, lr=1e-3, disc_lr=3e-4, **FAST)
    run = create_run(RunStore(tmp_path), config.to_json(), blob_target())
    trainer = Trainer(run)
    assert torch.bfloat16 in trainer.agent.sac._layer_dtypes
    trainer.train()
    second_half = run.metrics()[len(run.metrics()) // 2:]
    assert min(r["chamfer"] for r in second_half) < 1.5
    assert max(r["precision"] for r in second_half) > 0.3


@pytest.mark.slow
def test_run_folder_has_everything_and_reloads(tmp_path):
    run = train_blob(tmp_path, "rkl", env_steps=4800)
    assert (run.path / "config.json").is_file() and (run.path / "target.npz").is_file()
    assert run.target().name == "blob"  # the config's name, not the file's
    rows = run.metrics()
    assert rows and {"env_steps", "sac_updates", "disc_updates", "wall_s", "precision", "recall", "chamfer",
                     "kl_policy_target", "kl_target_policy", "disc_loss", "mean_reward"} <= set(rows[-1])
    marginal = run.latest_marginal()
    assert marginal["features"].shape[1] == 2 and marginal["rollouts"].shape[1:] == (40, 2)
    agent = load_agent(run.path)
    assert agent.counters["env_steps"] == rows[-1]["env_steps"]
    # The reloaded policy acts exactly as the trained one did: same deterministic rollout twice.
    a = rollout_features(agent, 4, deterministic=True, seed=1)
    b = rollout_features(load_agent(run.path), 4, deterministic=True, seed=1)
    np.testing.assert_array_equal(a, b)
    status = json.loads((run.path / "status.json").read_text())
    assert status["state"] == "finished" and status["env_steps"] == agent.counters["env_steps"]


@pytest.mark.slow
def test_the_best_matching_evaluation_keeps_its_policy(tmp_path):
    run = train_blob(tmp_path, "rkl", env_steps=9600)
    rows = run.metrics()
    scores = [-(r["kl_target_policy"] + r["kl_policy_target"]) for r in rows]
    best = load_best_policy(run.checkpoints_dir)
    assert best["env_steps"] == rows[scores.index(max(scores))]["env_steps"]
    assert match_score(best) == max(scores)
    agent = load_agent(run.path, "best")
    with pytest.raises(UserError, match="policy must be one of 'latest', 'best', got 'newest'"):
        load_agent(run.path, "newest")
    assert agent.counters["env_steps"] == best["env_steps"]
    for name, value in agent.sac.policy.state_dict().items():
        assert torch.equal(value, best["policy"][name]), name
    # A resumed run keeps the best so far: a worse evaluation later does not replace it. (Resuming needs budget
    # left: a spent one is refused; 9600 more env steps are a budget counted from the start, written to the run.)
    with pytest.raises(BudgetSpentError, match="already spent its budget"):
        Trainer(run, resume=True)
    trainer = Trainer(run, resume=True, env_steps=9600)
    assert trainer.config.env_steps == run.config()["env_steps"] == trainer.agent.counters["env_steps"] + 9600
    assert trainer.best == {k: best[k] for k in BEST_KEYS}
    assert run.summary().best == trainer.best  # the run list shows it (status.json)
    # A best policy saved before the score used the KLs: they are read back from its evaluation's metrics row.
    save_best_policy(run.checkpoints_dir, {"policy": best["policy"], "env_steps": best["env_steps"],
                                           "precision": best["precision"], "recall": best["recall"]})
    trainer = Trainer(run, resume=True)
    assert trainer.best == {k: best[k] for k in BEST_KEYS}


def test_a_task_envs_best_policy_is_its_best_task_figure_then_its_best_match(tmp_path, monkeypatch):
    import smm_studio.fmax.trainer as trainer_module

    target = make_scripted("pusher-push", n=400)
    config = preset_config("fast", "pusher-push", horizon=10, target_name="pusher-push", num_envs=2, eval_episodes=2,
                           steps_per_iter=10, env_steps=100_000)
    run = create_run(RunStore(tmp_path), config.to_json(), target)
    trainer = Trainer(run)
    # (push success, each kNN KL) per evaluation: the third pushes as often as the second and matches better; the
    # fourth matches best of all but pushes less.
    for k, (push, kl) in enumerate([(0.5, 0.1), (0.9, 2.0), (0.9, 1.0), (0.6, 0.0)]):
        monkeypatch.setattr(trainer_module, "task_metrics", lambda env, rollouts, push=push: {"push_success": push})
        monkeypatch.setattr(trainer.target_index, "metrics", lambda features, radius, kl=kl: {
            "precision": 1.0, "recall": 1.0, "kl_target_policy": kl, "kl_policy_target": kl})
        trainer.agent.counters["env_steps"] = 1000 * (k + 1)
        trainer.evaluate({})
    trainer.checkpoint()
    best = load_best_policy(run.checkpoints_dir)
    assert (best["env_steps"], best["push_success"], best["kl_target_policy"]) == (3000, 0.9, 1.0)
    # A best policy kept before the task's figure ranked them: its push success comes from its metrics row.
    save_best_policy(run.checkpoints_dir, {"policy": best["policy"], **{k: best[k] for k in BEST_KEYS}})
    assert Trainer(run, resume=True).best == {k: best[k] for k in BEST_KEYS} | {"push_success": 0.9}


def test_a_budget_given_is_that_much_more_from_where_the_run_is():
    config = TrainConfig(minutes=None, env_steps=None)
    assert (with_budget(config).minutes, with_budget(config).env_steps) == (DEFAULT_MINUTES, None)  # a new run
    assert with_budget(TrainConfig(env_steps=500)) == TrainConfig(env_steps=500)  # its own budget, kept
    trained = {"env_steps": 4000, "wall_s": 90.0}
    assert with_budget(TrainConfig(env_steps=5000), trained=trained) == TrainConfig(env_steps=5000)  # to finish it
    more = with_budget(TrainConfig(env_steps=5000), env_steps=1000, trained=trained)
    assert (more.minutes, more.env_steps) == (None, 5000)  # 1000 more from 4000, whatever the budget was
    both = with_budget(TrainConfig(minutes=1.0), minutes=2, env_steps=3000, trained=trained)
    assert (both.minutes, both.env_steps) == (3.5, 7000)  # whichever comes first
    new = with_budget(TrainConfig(minutes=9.0), minutes=2)  # a new run: from 0
    assert (new.minutes, new.env_steps) == (2, None)
    for kwargs, message in ((dict(env_steps=0), "env_steps must be an integer >= 1"),
                            (dict(env_steps=1.5), "env_steps must be an integer >= 1"),
                            (dict(env_steps=True), "env_steps must be an integer >= 1"),
                            (dict(minutes=-1), "minutes must be a finite number > 0"),
                            (dict(minutes=float("inf")), "minutes must be a finite number > 0")):
        with pytest.raises(UserError, match=message):
            with_budget(config, trained=trained, **kwargs)


def test_policy_average_weighs_env_steps_exponentially_after_a_uniform_start():
    config = preset_config("fast", "point-mass", horizon=40, target_name="blob", policy_average_steps=1000)
    agent = Learner(config, blob_target())
    policy, average = agent.sac.policy, agent.policy
    assert average is not policy

    def set_policy(value):
        with torch.no_grad():
            for p in policy.parameters():
                p.fill_(value)

    set_policy(1.0)
    agent.update_policy_average(10)  # the first step copies: the random initial policy weighs nothing
    assert all(torch.equal(p, torch.ones_like(p)) for p in average.parameters())
    set_policy(3.0)
    agent.update_policy_average(10)  # e^(-10/1000) would weigh the new policy 1%; the uniform start weighs it 1/2
    assert all(torch.allclose(p, torch.full_like(p, 2.0)) for p in average.parameters())
    set_policy(6.0)
    agent.update_policy_average(int(1000 * np.log(4)))  # weight 1 - 1/4 = 0.75 > 1/3
    assert all(torch.allclose(p, torch.full_like(p, 2.0 + 0.75 * 4.0), atol=1e-3) for p in average.parameters())
    # Without averaging the run's policy is the learning one.
    plain = Learner(preset_config("fast", "point-mass", horizon=40, target_name="blob"), blob_target())
    assert plain.policy is plain.sac.policy


@pytest.mark.slow
def test_an_averaged_policy_is_what_evaluations_use_and_checkpoints_keep(tmp_path):
    config = preset_config("fast", "point-mass", horizon=40, target_name="blob", env_steps=4800,
                           policy_average_steps=2000, **FAST | {"eval_every_steps": 10**6})
    run = create_run(RunStore(tmp_path), config.to_json(), blob_target())  # one evaluation: at the end
    trainer = Trainer(run)
    trainer.train()
    agent = trainer.agent
    assert agent.policy_average_count == len(range(960, 4800 + 1, 480))  # a phase at warm-up's end (960), 1440, ...
    learning, average = agent.sac.policy.state_dict(), agent.policy.state_dict()
    assert any(not torch.equal(learning[k], average[k]) for k in learning)
    # The average is no function of the learning weights for autograd: no graph grows with every update.
    assert all(p.grad_fn is None and not p.requires_grad for p in agent.policy_average.parameters())
    obs = np.zeros((3, agent.spec.obs_dim), np.float32)
    np.testing.assert_array_equal(agent.act(obs, deterministic=True),
                                  agent.policy_average.act(agent.scale_obs(obs), True).numpy())
    reloaded = load_agent(run.path)
    for name, value in reloaded.policy.state_dict().items():
        assert torch.equal(value, average[name]), name
    assert reloaded.policy_average_count == agent.policy_average_count
    # The best policy (of the one evaluation) is the averaged one, and loads as the run's policy.
    best = load_best_policy(run.checkpoints_dir)
    assert best["env_steps"] == agent.counters["env_steps"]
    assert all(torch.equal(best["policy"][k], average[k]) for k in average)
    best_agent = load_agent(run.path, "best")
    assert all(torch.equal(best_agent.policy.state_dict()[k], average[k]) for k in average)
    # A run checkpointed before it averaged resumes with the average started from its policy.
    state = agent.state_dict()
    del state["policy_average"], state["policy_average_count"]
    fresh = Learner(config, blob_target())
    fresh.load_state_dict(state)
    assert all(torch.equal(fresh.policy.state_dict()[k], learning[k]) for k in learning)


@pytest.mark.slow
def test_averaging_leaves_the_learning_policy_as_it_trains_without(tmp_path):
    """Collection uses the learning policy, so one seed trains the same learning policy with or without an average
    (docs/concepts.md#presets)."""
    learning = []
    for average in (None, 1000):
        config = preset_config("fast", "point-mass", horizon=40, target_name="blob", env_steps=2400,
                               policy_average_steps=average, **FAST | {"eval_every_steps": 960})
        trainer = Trainer(create_run(RunStore(tmp_path), config.to_json(), blob_target()))
        trainer.train()
        learning.append(trainer.agent.sac.policy.state_dict())
    assert all(torch.equal(learning[0][k], learning[1][k]) for k in learning[0])


@pytest.mark.parametrize("observe_time", [True, False])
def test_observe_time_decides_whether_the_networks_see_the_time_entry(tmp_path, observe_time):
    """observe_time=False zeroes the observation's time entry wherever the networks read it: the replay buffer
    holds none, and the policy acts the same at any t; with True (the default) both depend on t."""
    config = preset_config("fast", "point-mass", horizon=40, target_name="blob", env_steps=1920,
                           observe_time=observe_time, **FAST)
    trainer = Trainer(create_run(RunStore(tmp_path), config.to_json(), blob_target()))
    trainer.train()
    agent = trainer.agent
    stored_time = agent.buffer.data["obs"][:agent.buffer.size, -1]
    assert bool(stored_time.any()) == observe_time
    obs = np.zeros((2, agent.spec.obs_dim), np.float32)
    obs[1, -1] = 0.9
    actions = agent.act(obs, deterministic=True)
    assert np.array_equal(actions[0], actions[1]) == (not observe_time)


@pytest.mark.slow
def test_how_often_a_run_evaluates_does_not_change_what_it_learns(tmp_path):
    """Evaluations seed their own random numbers from the run's seed and env steps, so two eval schedules train the
    same networks, and the evaluation both make at the same env steps is the same."""
    trainers = []
    for every in (960, 2880):
        config = preset_config("fast", "point-mass", horizon=40, target_name="blob", env_steps=2880,
                               **FAST | {"eval_every_steps": every})
        trainer = Trainer(create_run(RunStore(tmp_path), config.to_json(), blob_target()))
        trainer.train()
        trainers.append(trainer)
    nets = [[*t.agent.sac.policy.parameters(), *t.agent.sac.q.parameters(), *t.agent.disc.parameters()]
            for t in trainers]
    assert all(torch.equal(a, b) for a, b in zip(*nets))
    rows = [{r["env_steps"]: r for r in t.run.metrics()} for t in trainers]
    assert sorted(rows[0]) == [960, 1920, 2880] and sorted(rows[1]) == [2880]
    assert rows[0][2880]["kl_policy_target"] == rows[1][2880]["kl_policy_target"]


def test_a_learned_temperature_is_recorded_in_every_evaluation(tmp_path):
    """With auto_temperature the evaluations record the temperature as it moves (and reading it warns of nothing)."""
    config = preset_config("fast", "point-mass", horizon=40, target_name="blob", env_steps=2880,
                           **FAST | {"eval_every_steps": 960, "auto_temperature": True, "temperature": 2.0})
    trainer = Trainer(create_run(RunStore(tmp_path), config.to_json(), blob_target()))
    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)
        trainer.train()
    temperatures = [row["temperature"] for row in trainer.run.metrics()]
    assert len(temperatures) == 3 and temperatures[0] != 2.0 and len(set(temperatures)) == 3
    assert temperatures[-1] == pytest.approx(np.exp(trainer.agent.sac.log_alpha.item()))


def test_anneal_lowers_learning_rates_and_temperature_linearly_from_its_start():
    config = preset_config("fast", "point-mass", horizon=40, target_name="blob", anneal_start=0.5,
                           lr_final_fraction=0.1, temperature_final_fraction=0.4, temperature=0.5)
    agent = Learner(config, blob_target())

    def state():
        return ([o.param_groups[0]["lr"] for o in agent.sac.optimizers().values()],
                agent.disc_trainer.optim.param_groups[0]["lr"], float(agent.sac.log_alpha.exp()))

    for spent, factor, temperature in ((0.25, 1.0, 0.5), (0.75, 0.55, 0.35), (1.0, 0.1, 0.2), (1.5, 0.1, 0.2)):
        agent.anneal(spent)
        sac_lrs, disc_lr, alpha = state()
        assert sac_lrs == pytest.approx([config.lr * factor] * len(sac_lrs))
        assert disc_lr == pytest.approx(config.disc_lr * factor)
        assert alpha == pytest.approx(temperature)
    # Off by default: nothing changes.
    plain = Learner(preset_config("fast", "point-mass", horizon=40, target_name="blob"), blob_target())
    plain.anneal(0.9)
    assert plain.sac.q_optim.param_groups[0]["lr"] == plain.config.lr


@pytest.mark.parametrize("settings,message", [
    (dict(anneal_start=1.0), "anneal-start must be in [0, 1)"),
    (dict(anneal_start=0.5, lr_final_fraction=0.0), "lr-final-fraction must be in (0, 1]"),
    (dict(anneal_start=0.5, temperature_final_fraction=0.5, auto_temperature=True), "needs auto-temperature off"),
])
def test_bad_anneal_settings_are_refused(settings, message):
    with pytest.raises(UserError, match=re.escape(message)):
        TrainConfig(**settings).validate()


@pytest.mark.parametrize("settings,message", [
    (dict(lr_final_fraction=0.5), "lr-final-fraction sets where an anneal ends: it needs anneal-start"),
    (dict(temperature_final_fraction=0.5), "temperature-final-fraction sets where an anneal ends"),
])
def test_an_anneal_end_without_its_start_is_refused_for_new_runs_and_old_runs_still_resume(tmp_path, settings,
                                                                                              message):
    from smm_studio.launch import training_config

    with pytest.raises(UserError, match=re.escape(message)):
        training_config("infinity", overrides=settings)
    saved = create_run(RunStore(tmp_path), TrainConfig(**settings, **FAST).to_json(), make_scripted("infinity"))
    assert Trainer(saved).config.anneal_start is None  # written before the refusal: it loads as it trained


@pytest.mark.parametrize("name,mechanism,on", [("policy_mixture_from", "policy-mixture", 2),
                                               ("disc_accuracy_cap_from", "disc-accuracy-cap", 0.8),
                                               ("disc_updates_late_from", "disc-updates-late", 5)])
def test_a_start_without_its_mechanism_is_refused_and_a_presets_own_start_is_not(name, mechanism, on):
    from smm_studio.launch import training_config

    with pytest.raises(UserError, match=re.escape(f"{name.replace('_', '-')} sets when {mechanism} starts: "
                                                  f"it needs {mechanism}")):
        training_config("infinity", overrides={name: 1000, mechanism.replace("-", "_"): None})
    started = training_config("infinity", overrides={name: 1000, mechanism.replace("-", "_"): on})[0]
    assert getattr(started, name) == 1000
    # Point-mass's preset starts its mixture at 500k env steps; a user who turns the mixture off is not refused,
    # nor one who names a start at its default.
    assert training_config("infinity", overrides={"policy_mixture": None})[0].policy_mixture is None
    default = TrainConfig.__dataclass_fields__[name].default
    assert getattr(training_config("infinity", overrides={name: default, mechanism.replace("-", "_"): None})[0],
                   name) == default


@pytest.mark.slow
def test_an_annealed_run_trains_at_the_lower_rates_the_budget_sets(tmp_path):
    """The rates the metrics rows report fall with the env steps spent, and updates use them (the C++ kernel
    keeps its own copy of the learning rate)."""
    config = preset_config("fast", "point-mass", horizon=40, target_name="blob", env_steps=4800, anneal_start=0.0,
                           lr_final_fraction=0.01, **FAST | {"eval_every_steps": 960})
    trainer = Trainer(create_run(RunStore(tmp_path), config.to_json(), blob_target()))
    trainer.train()
    rows = trainer.run.metrics()
    lrs = [r["lr"] for r in rows]
    assert lrs == sorted(lrs, reverse=True) and lrs[0] < config.lr
    # Each phase trains on what was just collected, at the rate of the env steps spent with it: the last, at 4800.
    assert lrs[-1] == pytest.approx(config.lr * 0.01)
    assert lrs[0] == pytest.approx(config.lr * (1 - 0.99 * rows[0]["env_steps"] / 4800))
    sac = trainer.agent.sac
    before = [p.clone() for p in sac.policy.parameters()]
    sac.set_learning_rate(0.0)
    batch = trainer.agent.buffer.sample(64)
    sac.update(batch["obs"], batch["action"], torch.zeros(64), batch["next_obs"])
    assert all(torch.equal(a, b) for a, b in zip(before, sac.policy.parameters()))


def test_rewards_are_recomputed_from_the_current_discriminator(tmp_path):
    config = preset_config("fast", "point-mass", horizon=40, target_name="blob", env_steps=960, **FAST)
    run = create_run(RunStore(tmp_path), config.to_json(), blob_target())
    trainer = Trainer(run)
    obs = trainer.env.reset(seed=0)
    trainer.collect(obs, 960, random=True)
    features = trainer.agent.buffer.data["next_features"][:256]
    before = trainer.agent.rewards(features).clone()
    trainer.train_phase(disc_updates=20)  # a trainer's first phase: its updates first, then SAC's on them
    first = trainer.agent.rewards(features).clone()
    assert not np.allclose(before.numpy(), first.numpy())
    trainer.train_phase(disc_updates=20)
    # On its own thread a phase's discriminator updates reach the rewards at the next phase: one phase's lag.
    assert torch.equal(first, trainer.agent.rewards(features))
    trainer.train_phase(disc_updates=20)
    assert not np.allclose(first.numpy(), trainer.agent.rewards(features).numpy())
    trainer.wait_for_discriminator()


def test_the_discriminators_thread_leaves_a_run_reproducible(tmp_path):
    """On its own thread the discriminator draws from its own random stream and its updates are joined at fixed
    points, so how the two threads interleave does not change what a run learns."""
    nets = []
    for attempt in range(2):
        config = preset_config("fast", "point-mass", horizon=40, target_name="blob", env_steps=2880, **FAST)
        assert config.parallel_discriminator
        trainer = Trainer(create_run(RunStore(tmp_path), config.to_json(), blob_target()))
        trainer.train()
        assert trainer.disc_thread is None  # joined and shut down on return
        nets.append([*trainer.agent.sac.policy.parameters(), *trainer.agent.disc.parameters()])
    assert all(torch.equal(a, b) for a, b in zip(*nets))


def test_without_the_thread_a_phases_rewards_come_from_its_own_discriminator_updates(tmp_path):
    config = preset_config("fast", "point-mass", horizon=40, target_name="blob", env_steps=960,
                           parallel_discriminator=False, **FAST)
    trainer = Trainer(create_run(RunStore(tmp_path), config.to_json(), blob_target()))
    trainer.collect(trainer.env.reset(seed=0), 960, random=True)
    features = trainer.agent.buffer.data["next_features"][:256]
    before = trainer.agent.rewards(features).clone()
    trainer.train_phase(disc_updates=20)
    assert trainer.agent.reward_disc is trainer.agent.disc
    assert not np.allclose(before.numpy(), trainer.agent.rewards(features).numpy())


def test_the_discriminator_takes_its_late_number_of_updates_from_the_env_steps_named_on(tmp_path):
    config = preset_config("fast", "point-mass", horizon=40, target_name="blob", env_steps=4800,
                           disc_updates_late=1, disc_updates_late_from=2880, **FAST | {"eval_every_steps": 960})
    assert config.disc_updates_per_iter == 5
    trainer = Trainer(create_run(RunStore(tmp_path), config.to_json(), blob_target()))
    trainer.train()
    updates = {row["env_steps"]: row["disc_updates"] for row in trainer.run.metrics()}
    # 50 at the warm-up's end (960); phases after 1440-2400 env steps take 5, from 2880 on 1
    assert updates == {960: 50, 1920: 60, 2880: 66, 3840: 68, 4800: 70}


def test_a_capped_discriminator_skips_updates_from_the_env_steps_named_on_and_says_what_share(tmp_path):
    shares = {}
    for cap in (None, 0.6):
        config = preset_config("fast", "point-mass", horizon=40, target_name="blob", env_steps=3840,
                               disc_accuracy_cap=cap, disc_accuracy_cap_from=1920,
                               **FAST | {"eval_every_steps": 960})
        trainer = Trainer(create_run(RunStore(tmp_path / str(cap)), config.to_json(), blob_target()))
        trainer.train()
        shares[cap] = [row.get("disc_skipped_share") for row in trainer.run.metrics()]
    assert shares[None] == [None] * 4  # no cap, no figure
    # A random policy beside a blob is easy to tell apart: held at 0.6, most of the pairs are skipped, but none
    # before the env steps named.
    assert shares[0.6][0] == 0 and min(shares[0.6][2:]) >= 0.5


def test_n_step_returns_sum_the_current_rewards_of_each_envs_next_steps_within_its_episode(tmp_path):
    config = preset_config("fast", "point-mass", horizon=40, target_name="blob", env_steps=960, n_step=4, **FAST)
    trainer = Trainer(create_run(RunStore(tmp_path), config.to_json(), blob_target()))
    trainer.collect(trainer.env.reset(seed=0), 2 * 40 * 8 + 8 * 10, random=True)  # 2 episodes, 10 steps of a third
    agent, gamma = trainer.agent, config.gamma
    rewards = agent.rewards(agent.buffer.data["next_features"][:agent.buffer.size])
    per_env = rewards.view(-1, 8).t()  # [env, step], the rows in the order they were collected
    batch = agent.buffer.sample_n_step(2000, 4, gamma)
    returns, mean_reward = agent.n_step_returns(batch)
    for i in range(0, 2000, 37):
        step, env = divmod(int(batch["rows"][i, 0]), 8)
        k = min(4, 40 - step % 40, 90 - step)  # the episode's end (every 40 steps) or the newest step (89)
        want = sum(gamma ** j * per_env[env, step + j] for j in range(k))
        torch.testing.assert_close(returns[i], want)
        torch.testing.assert_close(batch["discount"][i], torch.tensor(gamma ** k))
    assert mean_reward.shape == () and torch.isfinite(mean_reward)
    stats = trainer.train_phase(disc_updates=5)
    assert all(torch.isfinite(v) for v in stats.values())


def test_configs_from_before_a_field_keep_their_behaviour():
    """A run folder written before grad_pen_batch existed penalised every interpolate, and resumes that way;
    a new config round-trips its value."""
    old = preset_config("fast", "point-mass").to_json()
    del old["grad_pen_batch"]
    assert TrainConfig.from_json(old).grad_pen_batch is None
    new = preset_config("fast", "point-mass")
    assert new.grad_pen_batch == 128 and TrainConfig.from_json(new.to_json()) == new
    assert preset_config("paper", "point-mass").grad_pen_batch is None
    # Before reward_logit_max existed, "fkl" meant FAIRL's reward: such a run resumes as fairl; a new fkl stays fkl.
    old_fkl = preset_config("fast", "point-mass", divergence="fkl").to_json()
    del old_fkl["reward_logit_max"]
    assert TrainConfig.from_json(old_fkl).divergence == "fairl"
    new_fkl = preset_config("fast", "point-mass", divergence="fkl")
    assert TrainConfig.from_json(new_fkl.to_json()).divergence == "fkl"


def test_point_mass_discount_looks_a_24th_of_a_long_episode_ahead_and_is_never_shorter_than_at_120_steps():
    gammas = {h: preset_config("fast", "point-mass", horizon=h).gamma for h in (40, 120, 240, 480, 960)}
    assert gammas == {40: 0.9, 120: 0.9, 240: 0.9, 480: pytest.approx(0.95), 960: pytest.approx(0.975)}
    assert preset_config("fast", "point-mass", horizon=480, gamma=0.99).gamma == 0.99  # --set wins
    assert preset_config("fast", "pusher-draw", horizon=500).gamma == TrainConfig.gamma  # point-mass only


def test_a_presets_support_radius_follows_the_match_radius_a_user_sets():
    assert preset_config("fast", "pusher-draw").support_radius == 0.05
    assert preset_config("fast", "pusher-draw", metric_radius=0.03).support_radius == 0.03
    assert preset_config("fast", "pusher-draw", metric_radius=0.03, support_radius=0.08).support_radius == 0.08
    assert preset_config("fast", "point-mass", divergence="chi2", metric_radius=0.5).support_radius == 0.5
    assert preset_config("fast", "point-mass").support_radius is None


def test_forward_kl_preset_rewards_off_support_states_with_the_support_term():
    """fkl's preset: the logit capped at 2 (u <= e^2) on the target's support (within the match radius of a target
    sample), off_support_reward elsewhere, whatever the discriminator extrapolates there."""
    config = preset_config("fast", "point-mass", divergence="fkl", horizon=40, target_name="blob")
    assert (config.reward_logit_max, config.support_radius) == (2.0, config.metric_radius)
    agent = Learner(config, blob_target())
    with torch.no_grad():  # a discriminator that calls everything very target-like
        agent.disc.head.bias.fill_(50.0)
    agent.refresh_reward_disc()
    rewards = agent.rewards(torch.tensor([[6.0, 0.0], [6.5, 0.3], [30.0, 30.0], [0.0, 0.0]]))
    expected_on = config.reward_scale * float(np.exp(2.0))
    torch.testing.assert_close(rewards, torch.tensor([expected_on, expected_on, -5.0 * config.reward_scale,
                                                      -5.0 * config.reward_scale]), rtol=1e-5, atol=1e-5)


def fetch_grid_target() -> Target:
    """Fetch blocks on a 5 mm grid over x 1.1-1.5, y 0.5-0.9, each with the gripper 5 cm beside it in x."""
    box = np.stack(np.meshgrid(np.linspace(1.1, 1.5, 81), np.linspace(0.5, 0.9, 81)), -1).reshape(-1, 2)
    return Target(samples=np.concatenate([box, box + [0.05, 0.0]], axis=1),
                  feature_names=("object_x", "object_y", "gripper_x", "gripper_y"), env="fetch-push", horizon=200,
                  name="grid")


def test_group_support_test_catches_a_block_just_past_the_box_that_the_joint_test_passes():
    """Fetch's groups (object, gripper) are each tested against the target's samples of that group alone: a block
    1 cm past the box's edge with the gripper beside it is within 3 cm of a joint sample but 1 cm from every block
    sample, so a group radius of 5 mm puts it off the support; the joint test still catches a gripper off its ring."""
    target = fetch_grid_target()
    states = torch.tensor([[1.3, 0.7, 1.35, 0.7],  # block in the box, gripper on its side: on the support
                           [1.51, 0.7, 1.56, 0.7],  # block 1 cm past the box's edge
                           [1.3, 0.7, 1.3, 0.7]])  # block in the box, gripper on top of it: off the joint support
    rewards = {}
    for joint, group in ((0.03, None), (0.03, 0.005), (None, 0.005)):
        config = preset_config("fast", "fetch-push", support_radius=joint, group_support_radius=group, horizon=200,
                               target_name="grid", temperature=0.5, off_support_reward=-5.0)
        agent = Learner(config, target)
        with torch.no_grad():  # a discriminator that calls everything very target-like: rkl's r = l at the clamp
            agent.disc.head.bias.fill_(50.0)
        agent.refresh_reward_disc()
        rewards[joint, group] = (agent.rewards(states) / config.reward_scale).tolist()
    assert rewards[0.03, None] == pytest.approx([10.0, 10.0, -5.0])
    assert rewards[0.03, 0.005] == pytest.approx([10.0, -5.0, -5.0])
    assert rewards[None, 0.005] == pytest.approx([10.0, -5.0, 10.0])


def test_group_support_radii_per_group_test_only_the_groups_they_name():
    """A mapping {group: radius} tests each named group at its own radius and leaves the others untested; a name
    the env has no group of is refused before a run is made."""
    from smm_studio.launch import training_config

    target = fetch_grid_target()
    states = torch.tensor([[1.3, 0.7, 1.35, 0.7],  # both on their own samples
                           [1.51, 0.7, 1.36, 0.7],  # block 1 cm past the box, gripper on its samples
                           [1.3, 0.7, 1.35, 0.95]])  # block in the box, gripper 5 cm past its samples
    rewards = {}
    for name, radii in (("object", {"object": 0.005}), ("gripper", {"gripper": 0.005}),
                        ("both", {"object": 0.005, "gripper": 0.1})):
        config = preset_config("fast", "fetch-push", support_radius=None, group_support_radius=radii, horizon=200,
                               target_name="grid", temperature=0.5, off_support_reward=-5.0)
        agent = Learner(config, target)
        with torch.no_grad():
            agent.disc.head.bias.fill_(50.0)
        agent.refresh_reward_disc()
        rewards[name] = (agent.rewards(states) / config.reward_scale).tolist()
    assert rewards["object"] == pytest.approx([10.0, -5.0, 10.0])
    assert rewards["gripper"] == pytest.approx([10.0, 10.0, -5.0])
    assert rewards["both"] == pytest.approx([10.0, -5.0, 10.0])  # the gripper's 5 cm is within its 10 cm
    with pytest.raises(UserError, match="names no feature group 'block'; this env's groups: 'object', 'gripper'"):
        training_config("fetch-box", env="fetch-push", overrides={"group_support_radius": {"block": 0.005}})


def test_a_support_test_finer_than_the_targets_spacing_is_refused():
    """A support radius below the target's sample spacing would put the target's own samples off its support: a
    5 mm grid's blocks tested at 4 mm all have no other sample within it, at 6 mm they all do; the 10k-sample Fetch
    box rejects 16.5% of its blocks at 3 mm, the 40k-sample one 0.1%."""
    from smm_studio.launch import training_config

    grid = fetch_grid_target()
    training_config(grid, overrides={"group_support_radius": {"object": 0.006}})
    with pytest.raises(UserError, match=r"support test of object_x, object_y at radius 0.004 puts 100.0% of the "
                                        r"target's own samples off the support \(at most 1% allowed\): its 6561 "
                                        r"samples are too sparse there; give the target more samples or the "
                                        r"test a larger radius \(the setting support_radius=R, or "
                                        r"group_support_radius"):
        training_config(grid, overrides={"group_support_radius": {"object": 0.004}})
    fine = {"group_support_radius": {"object": 0.003}}
    with pytest.raises(UserError, match=r"puts 16.5% of the target's own samples off the support"):
        training_config(make_scripted("fetch-box", n=10_000), overrides=fine)
    training_config(make_scripted("fetch-box", n=40_000), overrides=fine)


def test_off_support_slope_makes_the_penalty_grow_with_the_distance_past_the_support():
    """With off_support_slope the reward off the support falls by the slope per unit of distance past the radius,
    summed over the tests: blocks 1 and 3 cm past a grid's edge, tested at 5 mm, pay 0.5 and 2.5 more at 100/m."""
    target = fetch_grid_target()
    states = torch.tensor([[1.3, 0.7, 1.35, 0.7], [1.51, 0.7, 1.36, 0.7], [1.53, 0.7, 1.36, 0.7],
                           [1.53, 0.7, 1.35, 0.95]])  # the last: the gripper also 5 cm past its samples
    config = preset_config("fast", "fetch-push", support_radius=None, group_support_radius=0.005,
                           off_support_slope=100.0, off_support_reward=-5.0, horizon=200, target_name="grid",
                           temperature=0.5)
    agent = Learner(config, target)
    with torch.no_grad():
        agent.disc.head.bias.fill_(50.0)
    agent.refresh_reward_disc()
    rewards = (agent.rewards(states) / config.reward_scale).tolist()
    assert rewards == pytest.approx([10.0, -5.5, -7.5, -7.5 - 4.5], abs=1e-4)
    with pytest.raises(UserError, match="off-support-slope must be >= 0, got -1"):
        preset_config("fast", "fetch-push", off_support_slope=-1.0).validate()


def test_chi2_and_neyman_presets_bound_their_exponential_rewards():
    """chi2 (e^{2l} - 1) gets forward KL's treatment, capped at l = 1 and the support term; neyman (2 - 2e^{-l})
    sees the logit floored at -1, so a discriminator at its clamp costs 2 - 2e a step, not 2 - 2e^10."""
    states = torch.tensor([[6.0, 0.0], [30.0, 30.0]])  # on the blob, far off it
    chi2 = preset_config("fast", "point-mass", divergence="chi2", horizon=40, target_name="blob")
    agent = Learner(chi2, blob_target())
    with torch.no_grad():
        agent.disc.head.bias.fill_(50.0)
    agent.refresh_reward_disc()
    torch.testing.assert_close(agent.rewards(states), chi2.reward_scale * torch.tensor([np.exp(2.0) - 1, -5.0], dtype=torch.float32),
                               rtol=1e-5, atol=1e-5)
    neyman = preset_config("fast", "point-mass", divergence="neyman", horizon=40, target_name="blob")
    assert (neyman.reward_logit_min, neyman.support_radius) == (-1.0, None)
    agent = Learner(neyman, blob_target())
    with torch.no_grad():  # everything very policy-like
        agent.disc.head.bias.fill_(-50.0)
    agent.refresh_reward_disc()
    torch.testing.assert_close(agent.rewards(states), neyman.reward_scale * torch.full((2,), 2 - 2 * np.e, dtype=torch.float32),
                               rtol=1e-5, atol=1e-5)


@pytest.mark.slow
def test_forward_kl_training_covers_the_infinity_target(tmp_path):
    """The default preset for fkl on infinity, 48k env steps (about a minute on one core). Measured for seed 0:
    first evaluation precision 0.97 / recall 0.48 (the policy starts on the curve's crossing), recall 0.78 and
    KL(target || policy) 3.9 -> 1.7 at 48k."""
    config = preset_config("fast", "point-mass", divergence="fkl", horizon=120, target_name="infinity",
                           env_steps=48_000, checkpoint_every_s=1e9)
    run = create_run(RunStore(tmp_path), config.to_json(), make_scripted("infinity"))
    Trainer(run).train()
    rows = run.metrics()
    first, last = rows[0], rows[-1]
    assert last["recall"] > first["recall"] + 0.15
    assert last["kl_target_policy"] < first["kl_target_policy"] - 1.0
    assert min(r["precision"] for r in rows[len(rows) // 2:]) > 0.8


@pytest.mark.slow
def test_pusher_draw_tip_moves_onto_a_blob(tmp_path):
    """A MuJoCo task: the Pusher Draw preset's logit alone (its support term off, the pull this test measures)
    brings the arm's tip onto a 3 cm blob 0.3-0.4 m from where the random-action tip goes, in 30k env steps (~30 s
    of CPU). Over seeds 0-2 (2026-12-20) the lowest chamfer of the second half was 0.41-0.73 of the first
    evaluation's and the best recall 0.48-0.84 (a tip that never arrives has recall 0); with the penalty per metre
    instead of per radius (grad_pen_per_radius=False), 0.35-0.44 and 0.67-0.84: the sharper logit approaches a far
    blob more slowly. The discriminator in step, as when those were measured: with its thread's one-phase lag seed 0
    on an AVX-512 VM reached recall 0.24 in 30k env steps; in step seeds 0-2 reached 0.80-0.88 (2026-12-24)."""
    samples = np.random.default_rng(0).normal((0.5, -0.1, -0.1), 0.03, size=(2000, 3))
    target = Target(samples=samples, feature_names=("tip_x", "tip_y", "tip_z"), env="pusher-draw", horizon=50,
                    name="blob")
    config = preset_config("fast", "pusher-draw", horizon=50, target_name="blob", env_steps=30_000,
                           warmup_steps=2000, eval_every_steps=4000, initial_disc_updates=50, eval_episodes=8,
                           checkpoint_every_s=1e9, support_radius=None, parallel_discriminator=False)
    run = create_run(RunStore(tmp_path), config.to_json(), target)
    Trainer(run).train()
    rows = run.metrics()
    second_half = rows[len(rows) // 2:]
    assert min(r["chamfer"] for r in second_half) < 0.85 * rows[0]["chamfer"]
    assert max(r["recall"] for r in second_half) > 0.3


@pytest.mark.slow
def test_pusher_draw_traces_a_thin_circle_with_the_penalty_per_radius(tmp_path):
    """Issue 39: on a 1 cm-thin circle of radius 15 cm, the default Pusher Draw preset (the gradient penalty per
    metric radius) puts far more of the tip's states on the curve within 50k env steps than the same preset with the
    penalty per metre, whose tip wanders the disc inside it. Last evaluation's precision over seeds 0-2
    (2026-12-20, before the preset's support term, which stays off here): 0.35-0.44 per radius, 0.05-0.07 per
    metre."""
    rng = np.random.default_rng(0)
    angle = rng.uniform(0, 2 * np.pi, 4000)
    circle = np.stack([0.45 + 0.15 * np.cos(angle), -0.6 + 0.15 * np.sin(angle), np.zeros_like(angle)], 1)
    target = Target(samples=circle + rng.normal(0, 0.01, circle.shape), feature_names=("tip_x", "tip_y", "tip_z"),
                    env="pusher-draw", horizon=500, name="circle")
    assert preset_config("fast", "pusher-draw").grad_pen_per_radius  # the preset's own setting is the one tested
    precision = {}
    for per_radius in (False, True):
        config = preset_config("fast", "pusher-draw", target_name="circle", env_steps=50_000, eval_every_steps=10_000,
                               eval_episodes=8, checkpoint_every_s=1e9, grad_pen_per_radius=per_radius,
                               support_radius=None)
        run = create_run(RunStore(tmp_path), config.to_json(), target)
        Trainer(run).train()
        precision[per_radius] = run.metrics()[-1]["precision"]
    assert precision[True] > 0.2
    assert precision[True] > precision[False] + 0.15


@pytest.mark.slow
def test_pusher_draw_support_term_brings_the_tip_onto_a_thin_line_far_from_its_start(tmp_path):
    """Issue 39: on a 1 cm-thin straight line 58 cm long, 36 cm from where the tip starts, the default Pusher Draw
    preset (the support term at the match radius) puts far more of the tip's states on the line within 50k env
    steps than the same preset without it, where the logit alone pulls the tip too weakly and the approach takes a
    third of the episode. Last evaluation's precision over seeds 0-2 (2026-12-23): 0.58-0.81 with the term,
    0.06-0.16 without."""
    rng = np.random.default_rng(0)
    line = np.array([0.45, -0.85, -0.1]) + rng.uniform(0, 1, (4000, 1)) * np.array([0.0, 0.5, 0.3])
    target = Target(samples=line + rng.normal(0, 0.01, line.shape), feature_names=("tip_x", "tip_y", "tip_z"),
                    env="pusher-draw", horizon=500, name="line")
    assert preset_config("fast", "pusher-draw").support_radius == 0.05  # the preset's own setting is the one tested
    precision = {}
    for support_radius in (None, 0.05):
        config = preset_config("fast", "pusher-draw", target_name="line", env_steps=50_000, eval_every_steps=10_000,
                               eval_episodes=8, checkpoint_every_s=1e9, support_radius=support_radius)
        run = create_run(RunStore(tmp_path), config.to_json(), target)
        Trainer(run).train()
        precision[support_radius] = run.metrics()[-1]["precision"]
    assert precision[0.05] > 0.4
    assert precision[0.05] > precision[None] + 0.3


def test_object_starts_put_a_share_of_training_episodes_blocks_on_jittered_target_samples(tmp_path):
    """object_start_fraction: that share of the envs' training episodes start with the block at a random target
    sample's block position plus Gaussian jitter, the others (NaN) as the env starts; training collects from them."""
    blocks = np.repeat([[1.2, 0.55], [1.45, 0.95]], 50, axis=0)  # two block positions, the gripper 5 cm beside
    target = Target(samples=np.concatenate([blocks, blocks + [0.05, 0.0]], axis=1),
                    feature_names=("object_x", "object_y", "gripper_x", "gripper_y"), env="fetch-push", horizon=10,
                    name="two-points")

    def trainer(**overrides) -> Trainer:
        config = preset_config("fast", "fetch-push", horizon=10, target_name="two-points", num_envs=100,
                               steps_per_iter=1000, warmup_steps=1000, env_steps=1000, checkpoint_every_s=1e9,
                               **overrides)
        return Trainer(create_run(RunStore(tmp_path), config.to_json(), target))

    assert trainer(object_start_fraction=0.0).object_starts() is None
    starts = trainer(object_start_fraction=0.5, object_start_noise=0.01).object_starts()
    placed = ~np.isnan(starts).any(axis=1)
    assert 30 <= placed.sum() <= 70
    offsets = starts[placed, None, :] - np.array([[1.2, 0.55], [1.45, 0.95]])[None]
    nearest = np.argmin(np.linalg.norm(offsets, axis=-1), axis=1)
    assert 0.3 < nearest.mean() < 0.7  # both samples drawn
    jitter = offsets[np.arange(len(nearest)), nearest]
    np.testing.assert_allclose(jitter.std(0), 0.01, rtol=0.3)
    np.testing.assert_allclose(jitter.mean(0), 0.0, atol=0.005)

    everywhere = trainer(object_start_fraction=1.0, object_start_noise=0.0, initial_disc_updates=0,
                         sac_updates_per_iter=0)
    everywhere.train()  # 10 steps of random actions in 100 envs: the first step's blocks are where they started
    first_blocks = everywhere.agent.buffer.data["next_features"][:100, :2].numpy()
    at_a_sample = np.linalg.norm(first_blocks[:, None, :] - np.array([[1.2, 0.55], [1.45, 0.95]])[None], axis=-1)
    assert at_a_sample.min(1).max() < 0.005  # not on the env's own ring, 8 cm around the gripper
    assert np.linalg.norm(first_blocks - np.asarray(TABLE_CENTER), axis=1).min() > 0.15


def test_object_starts_are_refused_where_the_env_has_no_object():
    from smm_studio.launch import training_config

    with pytest.raises(UserError, match="object-start-fraction: point-mass has no object to start elsewhere"):
        training_config("infinity", overrides={"object_start_fraction": 0.5})
    with pytest.raises(UserError, match=r"object-start-fraction must be in \[0, 1\], got 1.5"):
        training_config("fetch-box", overrides={"object_start_fraction": 1.5})
    with pytest.raises(UserError, match="object-start-noise must be >= 0"):
        training_config("fetch-box", overrides={"object_start_noise": -0.01})
