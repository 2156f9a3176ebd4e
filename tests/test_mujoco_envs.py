"""The MuJoCo envs: gymnasium compliance, the paper's start distributions and model changes, the vector contract."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
import trimesh
from gymnasium.utils.env_checker import check_env

from smm_studio.envs import get_spec, make_vector_env
from smm_studio.envs.fetch import (
    COLLIDING_ROBOT_GEOMS,
    OBJECT_DISTANCE,
    TABLE_CENTER,
    FetchPushVectorEnv,
    fetch_model,
)
from smm_studio.envs.pusher import GOAL_XY, OBJECT_Z

GYM_IDS = {
    "pusher-draw": "smm_studio/PusherDraw-v0",
    "pusher-push": "smm_studio/PusherPush-v0",
    "fetch-push": "smm_studio/FetchPush-v0",
}
ENV_NAMES = tuple(GYM_IDS)


def random_rollout(env, steps: int, seed: int = 0) -> np.ndarray:
    """Features [steps, num_envs, d] under uniformly random actions."""
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    features = []
    for _ in range(steps):
        env.step(rng.uniform(-1.0, 1.0, (env.num_envs, env.spec.act_dim)))
        features.append(env.features())
    return np.array(features)


@pytest.mark.parametrize("name", ENV_NAMES)
def test_check_env(name):
    env = gym.make(GYM_IDS[name])
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*infinity.*")  # unbounded observations are intended
        check_env(env.unwrapped, skip_render_check=True)
    obs, info = env.reset(seed=3)
    spec = get_spec(name)
    assert obs.shape == (spec.obs_dim,) and obs.dtype == np.float32
    assert info["features"].shape == (spec.feature_dim,)
    assert env.action_space.shape == (spec.act_dim,)
    env.close()


@pytest.mark.parametrize("name", ENV_NAMES)
def test_spec_is_consistent(name):
    spec = get_spec(name)
    low, high = spec.bounds()
    assert len(spec.feature_names) == len(low) == len(high)
    assert np.all(low < high)
    assert len(spec.obs_scale) == spec.obs_dim
    env = make_vector_env(name, 2)
    obs = env.reset(seed=0)
    assert obs.shape == (2, spec.obs_dim) and obs.dtype == np.float32
    assert env.horizon == spec.default_horizon


@pytest.mark.parametrize("name", ENV_NAMES)
def test_time_feature_and_truncation(name):
    env = make_vector_env(name, 2, horizon=4)
    obs = env.reset(seed=0)
    assert np.all(obs[:, -1] == 0.0)
    for t in range(1, 5):
        obs, truncated = env.step(np.zeros((2, env.spec.act_dim)))
        assert np.allclose(obs[:, -1], t / 4)
        assert truncated == (t == 4)


@pytest.mark.parametrize("name", ENV_NAMES)
def test_features_shape_and_bounds(name):
    env = make_vector_env(name, 3)
    features = random_rollout(env, 40)
    assert features.dtype == np.float64 and features.shape == (40, 3, env.spec.feature_dim)
    low, high = env.spec.bounds()
    assert np.all(features >= low) and np.all(features <= high)


@pytest.mark.parametrize("name", ["pusher-push", "fetch-push"])
def test_stepping_on_threads_gives_the_same_trajectories(name):
    """Each thread steps its own group of MjData: the thread count changes nothing but the speed."""
    act_dim = get_spec(name).act_dim
    actions = np.random.default_rng(2).uniform(-1.0, 1.0, (20, 5, act_dim))
    serial, threaded = make_vector_env(name, 5), make_vector_env(name, 5, threads=2)
    assert threaded.threads == 2 and make_vector_env(name, 1, threads=4).threads == 1
    np.testing.assert_array_equal(serial.reset(seed=3), threaded.reset(seed=3))
    for action in actions:
        np.testing.assert_array_equal(serial.step(action)[0], threaded.step(action)[0])
        np.testing.assert_array_equal(serial.features(), threaded.features())
    threaded.close()
    with pytest.raises(ValueError, match="threads must be >= 1"):
        make_vector_env(name, 2, threads=0)


@pytest.mark.parametrize("name", ENV_NAMES)
def test_vector_env_equals_single_env(name):
    """Env 0 of a vector env follows the same trajectory as a one-env vector env and the gymnasium env."""
    act_dim = get_spec(name).act_dim
    actions = np.random.default_rng(1).uniform(-1.0, 1.0, (5, act_dim))
    many, one = make_vector_env(name, 3), make_vector_env(name, 1)
    single = gym.make(GYM_IDS[name]).unwrapped
    obs, _ = single.reset(seed=7)
    # The gymnasium env seeds its vector env with a draw from its own seeded generator.
    seed = int(np.random.default_rng(7).integers(2**31))
    np.testing.assert_array_equal(many.reset(seed=seed)[0], one.reset(seed=seed)[0])
    np.testing.assert_array_equal(obs, one.reset(seed=seed)[0])
    for action in actions:
        obs_many, _ = many.step(np.tile(action, (3, 1)))
        obs_one, _ = one.step(action[None])
        obs, *_ = single.step(action.astype(np.float32))
        np.testing.assert_array_equal(obs_many[0], obs_one[0])
        np.testing.assert_allclose(obs, obs_one[0], atol=1e-6)  # float32 actions


@pytest.mark.parametrize("name", ENV_NAMES)
def test_seeding(name):
    env = make_vector_env(name, 4)
    first = env.reset(seed=5)
    np.testing.assert_array_equal(first, env.reset(seed=5))
    assert not np.array_equal(first, env.reset(seed=6))
    assert not np.array_equal(first[0], first[1])  # envs get their own start noise


@pytest.mark.parametrize("name", ENV_NAMES)
def test_actions_are_checked_and_clipped(name):
    env = make_vector_env(name, 2)
    env.reset(seed=0)
    with pytest.raises(ValueError):
        env.step(np.zeros((3, env.spec.act_dim)))
    env.step(np.full((2, env.spec.act_dim), 5.0))
    clipped = env.features()
    env.reset(seed=0)
    env.step(np.ones((2, env.spec.act_dim)))
    np.testing.assert_array_equal(clipped, env.features())


@pytest.mark.parametrize("name", ENV_NAMES)
def test_geometry_and_world_points(name):
    env = make_vector_env(name, 1)
    meshes = env.geometry()
    assert meshes and all(isinstance(m, trimesh.Trimesh) and len(m.faces) > 0 for m in meshes)
    assert all(np.all(np.isfinite(m.vertices)) for m in meshes)
    env.reset(seed=0)
    points = env.world_points(env.features())
    assert points and all(p.shape == (1, 3) for p in points.values())


def test_pusher_draw_model():
    env = make_vector_env("pusher-draw", 1)
    model = env.model
    np.testing.assert_allclose(model.jnt_range[model.joint("r_shoulder_pan_joint").id], (-3.14, 3.14))
    assert model.nq == 7  # the object and goal are gone
    assert model.geom("table").pos[2] < -1.0  # out of the arm's reach
    obs = env.reset(seed=0)
    np.testing.assert_allclose(obs[0, :3], (0.821, -0.6, 0.0), atol=1e-6)  # tip at the initial pose
    assert np.all(obs[0, 3:10] == 0.0)
    assert np.all(np.abs(obs[0, 10:17]) <= 0.005)  # joint velocities: U(-0.005, 0.005)


def test_pusher_draw_pans_past_the_stock_range():
    env = make_vector_env("pusher-draw", 1, horizon=60)
    env.reset(seed=0)
    pan = np.zeros((1, 7))
    pan[0, 0] = 1.0
    for _ in range(60):
        env.step(pan)
    assert env.datas[0].qpos[0] > 1.8  # the stock range stops at 1.714602


def test_pusher_push_object_start_distribution():
    env = make_vector_env("pusher-push", 1000)
    env.reset(seed=0)
    model = env.model
    np.testing.assert_allclose(model.jnt_range[model.joint("r_shoulder_pan_joint").id], (-2.2854, 1.714602))
    features = env.features()
    offset = features[:, 3:] - np.array(GOAL_XY)
    assert np.all(np.abs(offset[:, 0]) <= 0.2)
    assert np.all((offset[:, 1] >= -0.3) & (offset[:, 1] <= 0.0))
    assert np.all(np.linalg.norm(offset, axis=1) > 0.17)
    # The whole allowed region is used: both sides in x, and deep in y.
    assert offset[:, 0].min() < -0.18 and offset[:, 0].max() > 0.18 and offset[:, 1].min() < -0.28
    heights = np.array([data.xpos[model.body("object").id, 2] for data in env.datas])
    np.testing.assert_allclose(heights, OBJECT_Z)
    np.testing.assert_allclose(features[:, :3], np.tile((0.821, -0.6, 0.0), (1000, 1)), atol=1e-6)


def test_fetch_start_and_fixed_height():
    env = make_vector_env("fetch-push", 64)
    obs = env.reset(seed=0)
    features = env.features()
    np.testing.assert_allclose(features[:, 2:], np.tile(TABLE_CENTER, (64, 1)), atol=1e-3)
    np.testing.assert_allclose(np.linalg.norm(features[:, :2] - features[:, 2:], axis=1), OBJECT_DISTANCE, atol=1e-9)
    angles = np.arctan2(*(features[:, :2] - features[:, 2:]).T[::-1])
    assert np.histogram(angles, bins=4, range=(-np.pi, np.pi))[0].min() > 0  # directions all round
    assert env.spec.act_dim == 2 and env.spec.obs_dim == obs.shape[1]
    start_z = obs[:, 2].copy()
    rng = np.random.default_rng(0)
    for _ in range(20):
        obs, _ = env.step(rng.uniform(-1.0, 1.0, (64, 2)))
    assert np.abs(obs[:, 2] - start_z).max() < 0.005  # the gripper stays at its height
    finger = env.model.joint("robot0:l_gripper_finger_joint").qposadr[0]
    assert all(data.qpos[finger] == 0.0 for data in env.datas)  # blocked closed


def test_fetch_gripper_pushes_the_block():
    env = make_vector_env("fetch-push", 1)
    env.reset(seed=1)
    start = env.features()[0]
    direction = (start[:2] - start[2:]) / OBJECT_DISTANCE
    for _ in range(15):
        env.step(0.5 * direction[None])
    moved = env.features()[0, :2] - start[:2]
    assert moved @ direction > 0.05


class FetchWithArmCollisions(FetchPushVectorEnv):
    def _load_model(self):
        return fetch_model(arm_collisions=True)


def test_the_arm_links_left_out_of_collisions_touch_only_the_floor_over_the_box():
    # As shipped, every robot geom collides. Over the box (x 1.14-1.49, y 0.50-1.00) and 5 cm around it, the only
    # contact of a geom the env leaves out is the base on the floor, so leaving them out changes no contact there.
    env = FetchWithArmCollisions(16)
    model = env.model
    low, high = np.array([1.09, 0.45]), np.array([1.54, 1.05])
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    left_out, block_pushed, reach = set(), 0, []
    for _ in range(150):
        grip = env.features()[:, 2:]
        reach.append(grip)
        steer = (np.clip(grip, low, high) - grip) / 0.02  # back into the region
        env.step(np.clip(rng.uniform(-1.0, 1.0, (16, 2)) + steer, -1.0, 1.0))
        for data in env.datas:
            for contact in data.contact[: data.ncon]:
                names = {model.geom(contact.geom1).name, model.geom(contact.geom2).name}
                if "object0" in names and names & set(COLLIDING_ROBOT_GEOMS):
                    block_pushed += 1
                if any(n.startswith("robot0:") and n not in COLLIDING_ROBOT_GEOMS for n in names):
                    left_out.add(frozenset(names))
    reach = np.concatenate(reach)
    assert block_pushed > 100  # the gripper did push the block about
    assert reach[:, 0].min() < 1.12 and reach[:, 0].max() > 1.50 and reach[:, 1].min() < 0.48  # to the edges
    assert left_out == {frozenset({"robot0:base_link", "floor0"})}


def test_fetch_runs_with_only_the_gripper_and_fingers_colliding():
    env = make_vector_env("fetch-push", 4)
    model = env.model
    robot = [g for g in range(model.ngeom) if model.geom(g).name.startswith("robot0:")]
    colliding = {model.geom(g).name for g in robot if model.geom_contype[g] or model.geom_conaffinity[g]}
    assert colliding == set(COLLIDING_ROBOT_GEOMS) and len(robot) == 17
    slides = [model.joint(f"robot0:slide{i}").qposadr[0] for i in range(3)]
    env.reset(seed=0)
    start = [data.qpos[slides].copy() for data in env.datas]
    rng = np.random.default_rng(0)
    for _ in range(50):
        env.step(rng.uniform(-1.0, 1.0, (4, 2)))
    for data, before in zip(env.datas, start):  # the base stands without its floor contact
        np.testing.assert_allclose(data.qpos[slides], before, atol=1e-6)


@pytest.mark.parametrize("name", ENV_NAMES)
def test_default_target_lies_inside_the_bounds(name):
    from smm_studio.targets import make_scripted, validate

    spec = get_spec(name)
    target = make_scripted(spec.default_target)
    assert target.env == name
    validate(target)
    low, high = spec.bounds()
    assert np.all(target.samples >= low) and np.all(target.samples <= high)


def test_fetch_object_starts_place_the_block_and_keep_it_off_the_gripper_and_on_the_table():
    env = make_vector_env("fetch-push", 4)
    env.reset(seed=0)
    own_draw = env.features()[1, :2].copy()
    starts = np.array([[1.2, 0.6], [np.nan, np.nan], [TABLE_CENTER[0] + 0.01, TABLE_CENTER[1]], [2.0, 0.0]])
    env.reset(seed=0, object_starts=starts)
    features = env.features()
    np.testing.assert_allclose(features[0, :2], (1.2, 0.6))
    np.testing.assert_allclose(features[1, :2], own_draw)  # NaN: the env's own start, as without starts
    gripper = features[2, 2:]
    assert np.linalg.norm(features[2, :2] - gripper) == pytest.approx(OBJECT_DISTANCE)  # moved out of the fingers
    assert (features[2, :2] - gripper)[0] > 0  # along the direction asked for
    assert 1.05 < features[3, 0] < 1.55 and 0.40 < features[3, 1] < 1.10  # clipped onto the table top
    for _ in range(10):
        env.step(np.zeros((4, 2)))
    np.testing.assert_allclose(env.features()[0, :2], (1.2, 0.6), atol=1e-3)  # it rests there
    with pytest.raises(ValueError, match="shape"):
        env.reset(object_starts=np.zeros((3, 2)))


def test_pusher_push_places_its_object_where_asked():
    env = make_vector_env("pusher-push", 2)
    env.reset(seed=0, object_starts=np.array([[0.6, -0.3], [np.nan, np.nan]]))
    features = env.features()
    np.testing.assert_allclose(features[0, 3:], (0.6, -0.3))
    assert np.linalg.norm(features[1, 3:] - (0.45, -0.05)) > 0.17  # a NaN row keeps the env's own draw
    for _ in range(10):
        env.step(np.zeros((2, 7)))
    np.testing.assert_allclose(env.features()[0, 3:], (0.6, -0.3), atol=1e-6)  # untouched, it stays


def test_envs_without_an_object_refuse_object_starts():
    assert get_spec("pusher-draw").object_columns is None
    with pytest.raises(ValueError, match="no object"):
        make_vector_env("pusher-draw", 2).reset(object_starts=np.zeros((2, 2)))
    with pytest.raises(ValueError, match="no object"):
        make_vector_env("point-mass", 2).reset(object_starts=np.zeros((2, 2)))
