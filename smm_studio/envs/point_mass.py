"""Point-mass: a 2-D position displaced by the action each step (the paper's state-marginal toy domain)."""

from __future__ import annotations

import numpy as np

from smm_studio.envs.base import EnvSpec, GymEnv, VectorEnv

RESET_NOISE = 0.1
BOUND = 40.0  # reachable in a 480-step episode is far more; this frames targets and the drawing space

SPEC = EnvSpec(
    name="point-mass",
    feature_names=("x", "y"),
    feature_low=(-BOUND, -BOUND),
    feature_high=(BOUND, BOUND),
    default_horizon=120,
    obs_dim=3,
    act_dim=2,
    default_target="infinity",
    obs_scale=(10.0, 10.0, 1.0),
    obs_names=("x", "y", "t/T"),
    act_names=("dx", "dy"),
    metric_radius=1.0,
)


class PointMassVectorEnv(VectorEnv):
    """All envs as one [num_envs, 2] array: a step is one array operation."""

    spec = SPEC

    def __init__(self, num_envs: int = 1, horizon: int = SPEC.default_horizon, threads: int = 1):
        super().__init__(num_envs, horizon, threads)
        self.rng = np.random.default_rng()
        self.pos = np.zeros((num_envs, 2))

    def _obs(self) -> np.ndarray:
        obs = np.empty((self.num_envs, 3), np.float32)
        obs[:, :2] = self.pos
        obs[:, 2] = self.t / self.horizon
        return obs

    def reset(self, seed: int | None = None, object_starts: np.ndarray | None = None) -> np.ndarray:
        if object_starts is not None:
            raise ValueError("point-mass has no object to place")
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        self.t = 0
        self.pos = self.rng.normal(0.0, RESET_NOISE, size=(self.num_envs, 2))
        return self._obs()

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, bool]:
        self.pos = self.pos + np.clip(actions, -1.0, 1.0)
        self.t += 1
        return self._obs(), self.t >= self.horizon

    def features(self) -> np.ndarray:
        return self.pos.copy()

    def geometry(self) -> list:
        import trimesh

        # A thin floor tile under the drawing area so the scene has a surface to click on.
        floor = trimesh.creation.box(extents=(2 * BOUND, 2 * BOUND, 0.02))
        floor.apply_translation((0.0, 0.0, -0.02))
        return [floor]


class PointMassEnv(GymEnv):
    """Single-env gymnasium view of the point-mass."""

    vector_class = PointMassVectorEnv
