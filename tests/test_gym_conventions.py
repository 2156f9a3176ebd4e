"""gymnasium's conventions: render_mode="rgb_array" frames, `unwrapped.model` / `.data` on the MuJoCo envs, and a
trained run's reward on any env through FMaxReward (stable-baselines3's SAC trains on it)."""

from __future__ import annotations

import warnings

import gymnasium as gym
import mujoco
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env

from smm_studio import FMax, FMaxReward, UserError
from smm_studio.targets import Target


@pytest.mark.parametrize("gym_id", ["smm_studio/PusherDraw-v0", "smm_studio/PusherPush-v0", "smm_studio/FetchPush-v0"])
def test_rgb_array_frames_follow_the_state_and_model_data_are_mujocos(gl_backend, gym_id):
    env = gym.make(gym_id, render_mode="rgb_array", width=96, height=72)
    assert env.metadata["render_fps"] in (20, 25)
    env.reset(seed=0)
    model, data = env.unwrapped.model, env.unwrapped.data
    assert isinstance(model, mujoco.MjModel) and isinstance(data, mujoco.MjData)
    first = env.render()
    assert first.shape == (72, 96, 3) and first.dtype == np.uint8 and first.std() > 5  # a scene, not a blank
    qpos = data.qpos.copy()
    for _ in range(20):
        env.step(np.ones(env.action_space.shape, np.float32))
    assert not np.allclose(env.unwrapped.data.qpos, qpos)  # `data` is the live state that step() advances
    assert np.abs(env.render().astype(int) - first).mean() > 0.5  # and the frame shows it
    env.close()


def test_pusher_draw_passes_check_env_with_its_render_check(gl_backend):
    env = gym.make("smm_studio/PusherDraw-v0", render_mode="rgb_array", width=64, height=48)
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*infinity.*")  # unbounded observations are intended
        check_env(env.unwrapped)
    env.close()


def test_an_unsupported_render_mode_is_refused():
    with pytest.raises(UserError, match="cannot render with render_mode='ansi' \\(supported: rgb_array\\)"):
        gym.make("smm_studio/PusherDraw-v0", render_mode="ansi")
    with pytest.raises(UserError, match=r"supported: none"):
        gym.make("smm_studio/PointMass-v0", render_mode="rgb_array")


BLOB = (4.0, 0.0)
TINY = dict(warmup_steps=960, eval_every_steps=960, initial_disc_updates=50, num_envs=8, steps_per_iter=480,
            sac_updates_per_iter=10, eval_episodes=8, checkpoint_every_s=1e9)


@pytest.fixture(scope="module")
def blob_run(tmp_path_factory):
    """A briefly trained point-mass run on a blob 4 units from the start: its discriminator already tells the blob
    from where a random policy goes."""
    samples = np.random.default_rng(0).normal(BLOB, 0.5, size=(500, 2))
    target = Target(samples=samples, feature_names=("x", "y"), env="point-mass", horizon=20, name="blob")
    agent = FMax(target=target, run_dir=tmp_path_factory.mktemp("reward") / "blob", **TINY)
    return agent.learn(env_steps=960, progress=False)


def mean_return(env: gym.Env, policy, episodes: int = 10) -> float:
    """Mean return over seeded episodes."""
    returns = []
    for episode in range(episodes):
        obs, _ = env.reset(seed=episode)
        total, done = 0.0, False
        while not done:
            obs, reward, terminated, truncated, _ = env.step(policy(obs))
            total += reward
            done = terminated or truncated
        returns.append(total)
    return float(np.mean(returns))


def test_fmax_reward_is_the_runs_discriminator_reward(blob_run):
    env = FMaxReward(blob_run.make_env(), blob_run.run_dir)
    env.reset(seed=0)
    _, reward, _, _, info = env.step(np.array([1.0, 0.0], np.float32))
    expected = blob_run.agent.rewards(torch.tensor(info["features"], dtype=torch.float32)[None])[0]
    assert reward == pytest.approx(float(expected), rel=1e-5) and info["env_reward"] == 0.0
    wrong = FMaxReward(gym.make("smm_studio/PusherDraw-v0"), blob_run.run_dir)
    wrong.reset(seed=0)
    with pytest.raises(UserError, match=r"matches 2 features \(x, y\), got 3"):
        wrong.step(np.zeros(7, np.float32))
    custom = FMaxReward(gym.make("smm_studio/PusherDraw-v0"), blob_run.run_dir,
                        features=lambda env, obs, info: info["features"][:2])
    custom.reset(seed=0)
    assert np.isfinite(custom.step(np.zeros(7, np.float32))[1])


@pytest.mark.slow
def test_stable_baselines3_sac_trains_on_the_fmax_reward(blob_run):
    sb3 = pytest.importorskip("stable_baselines3", reason="stable-baselines3 (the dev extra) is not installed")
    env = FMaxReward(blob_run.make_env(), blob_run.run_dir)
    rng = np.random.default_rng(0)
    random_return = mean_return(env, lambda obs: rng.uniform(-1, 1, 2).astype(np.float32))
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # small batches: more threads only contend for a busy machine's cores
    try:
        model = sb3.SAC("MlpPolicy", env, seed=0, learning_starts=200, device="cpu")
        model.learn(total_timesteps=2000)
    finally:
        torch.set_num_threads(threads)
    trained_return = mean_return(env, lambda obs: model.predict(obs, deterministic=True)[0])
    # Measured: random actions return about -70 per 20-step episode, SB3's SAC after 2000 steps about +110. It
    # maximises this fixed reward, heading out past the blob (a discriminator trained for 960 steps only saw
    # states near the start, so its logit keeps growing that way): f-MAX's own loop retrains the discriminator
    # against the policy, which is what stops at the target.
    assert trained_return > random_return + 50
