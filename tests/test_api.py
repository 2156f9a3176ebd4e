"""The Python API (smm_studio.FMax) and the one run-creation path behind it, the CLI and the studio."""

import threading

import numpy as np
import pytest
import torch

import smm_studio
from smm_studio import FMax, UserError
from smm_studio.fmax.config import DEFAULT_MINUTES
from smm_studio.launch import create_training_run
from smm_studio.runs import Run
from smm_studio.targets import Target

# A small, fast schedule (a few seconds per 2-3k env steps on one core).
TINY = dict(warmup_steps=960, eval_every_steps=960, initial_disc_updates=5, num_envs=8, steps_per_iter=480,
            sac_updates_per_iter=10, eval_episodes=8, checkpoint_every_s=1e9)


def blob(horizon=40) -> Target:
    samples = np.random.default_rng(0).normal((4.0, 0.0), 0.7, size=(500, 2))
    return Target(samples=samples, feature_names=("x", "y"), env="point-mass", horizon=horizon, name="blob")


def torch_globals():
    return torch.get_num_threads(), torch.get_rng_state().clone()


def assert_same_globals(before, after):
    assert before[0] == after[0]
    assert torch.equal(before[1], after[1])


def test_horizon_comes_from_the_target_and_no_budget_means_the_default(tmp_path):
    spiral = create_training_run(tmp_path, "spiral")
    assert (spiral.config()["horizon"], spiral.config()["minutes"], spiral.config()["env_steps"]) == \
        (480, DEFAULT_MINUTES, None)
    drawn = create_training_run(tmp_path, blob(horizon=33), env_steps=100)
    assert (drawn.config()["horizon"], drawn.config()["minutes"], drawn.config()["target_name"]) == (33, None, "blob")
    # No target: the env's default one.
    assert create_training_run(tmp_path, env="pusher-draw").config()["target_name"] == "pusher-sin-trace"


@pytest.mark.parametrize("kwargs, message", [
    (dict(target="spiral", env="pusher-draw"), "is for env 'point-mass', not 'pusher-draw'"),
    (dict(target="infinity", overrides={"nosuch": 1}), "unknown config field 'nosuch'"),
    (dict(target="infinity", overrides={"env": "point-mass"}), "env is not an override"),
    (dict(target="infinity", divergence="kl-ish"), "unknown divergence 'kl-ish'"),
    (dict(target="infinity", overrides={"lr": -1.0}), "lr must be > 0"),
])
def test_bad_choices_are_refused_before_any_folder_is_made(tmp_path, kwargs, message):
    with pytest.raises(UserError, match=message):
        create_training_run(tmp_path / "runs", **kwargs)
    assert not (tmp_path / "runs").exists()


@pytest.mark.slow
def test_learn_evaluate_predict_save_load(tmp_path):
    before = torch_globals()
    agent = FMax(target=blob(), divergence="js", seed=3, run_dir=tmp_path / "demo", **TINY)
    assert (agent.config.env, agent.config.horizon, agent.config.seed) == ("point-mass", 40, 3)
    assert agent.learn(env_steps=1920, progress=False) is agent
    assert agent.env_steps >= 1920
    assert Run(tmp_path / "demo").status()["state"] == "finished"
    assert_same_globals(before, torch_globals())

    # learn() again trains that many more steps, continuing the same run; without a budget it would finish the
    # run's own, spent already.
    first = agent.env_steps
    with pytest.raises(UserError, match="already spent its budget .1920 env steps.*give minutes or env steps"):
        agent.learn(progress=False)
    assert agent.env_steps == first
    agent.learn(env_steps=960, progress=False)
    assert agent.env_steps >= first + 960 and agent.config.env_steps == first + 960
    steps = [row["env_steps"] for row in agent.metrics()]
    assert steps == sorted(set(steps)) and steps[-1] == agent.env_steps

    metrics = agent.evaluate(episodes=4)
    assert {"precision", "recall", "chamfer", "kl_policy_target", "kl_target_policy"} <= set(metrics)
    assert agent.evaluate(episodes=4) == metrics  # seeded: action noise included
    assert agent.evaluate(episodes=4, seed=7) != metrics
    drawn = agent.evaluate(episodes=4, seed=7, draws=2)
    assert drawn["recall"] == pytest.approx((agent.evaluate(episodes=4, seed=7)["recall"]
                                             + agent.evaluate(episodes=4, seed=8)["recall"]) / 2)
    for bad in (0, 1.5, True):
        with pytest.raises(UserError, match="draws must be an integer >= 1"):
            agent.evaluate(episodes=4, draws=bad)
    assert_same_globals(before, torch_globals())

    obs = np.zeros(3, np.float32)
    action = agent.predict(obs, deterministic=True)
    assert action.shape == (2,) and np.all(np.abs(action) <= 1)
    assert agent.predict(np.zeros((5, 3)), deterministic=True).shape == (5, 2)
    with pytest.raises(UserError, match=r"shape \[3\] or \[n, 3\]"):
        agent.predict(np.zeros(4))

    loaded = FMax.load(tmp_path / "demo")
    assert loaded.env_steps == agent.env_steps
    np.testing.assert_array_equal(loaded.predict(np.ones((6, 3)), deterministic=True),
                                  agent.predict(np.ones((6, 3)), deterministic=True))
    assert loaded.evaluate(episodes=4) == metrics
    best = FMax.load(tmp_path / "demo", policy="best")
    assert best.env_steps in steps
    with pytest.raises(UserError, match="policy must be one of 'latest', 'best', got 'newest'"):
        FMax.load(tmp_path / "demo", policy="newest")
    assert_same_globals(before, torch_globals())

    copy = agent.save(tmp_path / "elsewhere" / "copy")
    np.testing.assert_array_equal(FMax.load(copy).predict(np.ones((6, 3)), deterministic=True),
                                  agent.predict(np.ones((6, 3)), deterministic=True))
    with pytest.raises(UserError, match="already exists"):
        agent.save(copy)
    # A loaded copy trains on from where it was saved, leaving the original alone.
    FMax.load(copy).learn(env_steps=480, progress=False)
    assert FMax.load(copy).env_steps > agent.env_steps == FMax.load(tmp_path / "demo").env_steps


def test_learn_runs_in_a_background_thread_and_stops_on_request(tmp_path):
    agent = FMax(target=blob(), run_dir=tmp_path / "bg", **TINY)
    errors = []

    def train():
        try:
            agent.learn(env_steps=10_000_000, progress=False)  # stopped long before
        except BaseException as exc:  # noqa: BLE001 - the test reports whatever the thread raised
            errors.append(exc)

    worker = threading.Thread(target=train)
    worker.start()
    while not agent.metrics() and worker.is_alive():  # stop once it has evaluated at least once
        worker.join(0.05)
    with pytest.raises(UserError, match="already learning"):
        agent.learn(env_steps=10, progress=False)
    assert agent.stop() is True
    worker.join(120)
    assert not worker.is_alive() and errors == []
    assert Run(agent.run_dir).status()["state"] == "stopped"
    assert 0 < agent.env_steps < 10_000_000
    assert agent.stop() is False


def test_learn_validates_its_budget(tmp_path):
    agent = FMax(target=blob(), run_dir=tmp_path / "b", **TINY)
    for kwargs, message in ((dict(env_steps=0), "env_steps"), (dict(minutes=-1), "minutes"),
                            (dict(env_steps=1.5), "env_steps"), (dict(minutes=True), "minutes")):
        with pytest.raises(UserError, match=message):
            agent.learn(**kwargs)


def test_fmax_refuses_an_existing_run_folder_and_loads_a_fresh_one(tmp_path):
    FMax(target="infinity", run_dir=tmp_path / "r")
    with pytest.raises(UserError, match="already exists and is not empty"):
        FMax(target="infinity", run_dir=tmp_path / "r")
    fresh = FMax.load(tmp_path / "r")  # made, never trained: an untrained agent
    assert fresh.env_steps == 0 and fresh.config.horizon == 120
    with pytest.raises(UserError, match="not a run folder"):
        FMax.load(tmp_path / "nowhere")


def test_public_names_are_exported_lazily():
    assert smm_studio.FMax is FMax
    with pytest.raises(AttributeError):
        smm_studio.NoSuchThing  # noqa: B018
