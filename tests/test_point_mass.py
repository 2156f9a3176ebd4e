import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import smm_studio.envs as envs
from smm_studio import UserError
from smm_studio.envs.point_mass import PointMassVectorEnv


def test_point_mass_passes_gymnasium_check_env():
    env = gym.make("smm_studio/PointMass-v0")
    check_env(env.unwrapped, skip_render_check=True)


def test_actions_are_added_to_the_position_and_clipped():
    env = PointMassVectorEnv(num_envs=3, horizon=5)
    env.reset(seed=0)
    start = env.features()
    env.step(np.array([[0.5, -0.5], [2.0, 0.0], [-3.0, -3.0]]))
    np.testing.assert_allclose(env.features() - start, [[0.5, -0.5], [1.0, 0.0], [-1.0, -1.0]])


def test_time_feature_and_horizon():
    env = PointMassVectorEnv(num_envs=4, horizon=3)
    obs = env.reset(seed=1)
    assert obs.shape == (4, 3) and obs.dtype == np.float32 and np.all(obs[:, 2] == 0)
    truncated = [env.step(np.zeros((4, 2)))[1] for _ in range(3)]
    assert truncated == [False, False, True]
    assert np.allclose(env._obs()[:, 2], 1.0)


def test_reset_is_near_the_origin_and_seeded():
    a = PointMassVectorEnv(num_envs=1000).reset(seed=3)
    b = PointMassVectorEnv(num_envs=1000).reset(seed=3)
    np.testing.assert_array_equal(a, b)
    assert abs(a[:, :2].std() - 0.1) < 0.01


def test_vector_env_matches_gym_env_dynamics():
    env = gym.make("smm_studio/PointMass-v0", horizon=120)
    obs, info = env.reset(seed=0)
    np.testing.assert_allclose(obs[:2], info["features"], rtol=1e-6)
    obs, reward, terminated, truncated, info = env.step(np.array([1.0, 0.0], np.float32))
    assert reward == 0.0 and not terminated and not truncated
    np.testing.assert_allclose(obs[:2], info["features"], rtol=1e-6)


def test_registry_names_envs_and_refuses_unknown():
    assert envs.get_spec("point-mass").feature_names == ("x", "y")
    with pytest.raises(UserError, match="unknown env 'cartpole'"):
        envs.get_spec("cartpole")


def test_geometry_is_trimesh():
    import trimesh

    meshes = PointMassVectorEnv(1).geometry()
    assert meshes and all(isinstance(m, trimesh.Trimesh) for m in meshes)
