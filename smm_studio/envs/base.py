"""The vectorised-environment contract every smm-studio env implements.

All envs of a VectorEnv run in lockstep: episodes have a fixed horizon and no terminal states (as in the paper),
so one step counter serves every env and the normalised time t/T is the last observation entry.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass
from typing import Callable

import gymnasium as gym
import numpy as np

from smm_studio.common import UserError


@dataclass(frozen=True)
class ReachLimit:
    """One place a feature group certainly cannot be: farther than `radius` from `center` (a ball), or outside the
    box `low`..`high`, over the feature columns `columns`. Warnings name it by `description`."""

    description: str  # completes "x% of the target lies ...", e.g. "farther than 0.821 m from the shoulder"
    columns: tuple[int, ...]
    center: tuple[float, ...] | None = None
    radius: float = 0.0
    low: tuple[float, ...] | None = None
    high: tuple[float, ...] | None = None

    def excess(self, samples: np.ndarray) -> np.ndarray:
        """[N] float: how far each of the samples [N, d] (all features) lies past this limit, in its columns'
        units; 0 within it."""
        x = np.asarray(samples, np.float64)[:, list(self.columns)]
        if self.center is not None:
            return np.maximum(np.linalg.norm(x - np.asarray(self.center), axis=1) - self.radius, 0.0)
        return np.linalg.norm(np.maximum(np.asarray(self.low) - x, 0.0) + np.maximum(x - np.asarray(self.high), 0.0),
                              axis=1)


@dataclass(frozen=True)
class Task:
    """An env's task measures, computed from evaluated rollouts [E, T, d]. `modes` names each (its metrics-row key;
    the headline first, the rest in the order the studio plots them) with which way is better, "max" or "min" (a
    sweep's metric). Evaluations, `eval`, the API, sweeps and the studio read them from the env's spec."""

    title: str  # of the studio's plot of the measures
    measure: Callable[[np.ndarray], dict[str, float]]
    modes: dict[str, str]
    describe: Callable[[dict], str]  # a metrics row's measures in words (the run list)

    @property
    def headline(self) -> str:
        return next(iter(self.modes))


@dataclass(frozen=True)
class EnvSpec:
    """Static facts about an env, known without building it."""

    name: str  # CLI name (the registry's key)
    feature_names: tuple[str, ...]  # the matched state features, in target-column order
    feature_low: tuple[float, ...]  # reachable bounds of each feature (validate targets, frame the drawing space)
    feature_high: tuple[float, ...]
    default_horizon: int
    obs_dim: int  # including the normalised time
    act_dim: int
    default_target: str  # name of the scripted target shown first for this env
    obs_names: tuple[str, ...]  # what each observation entry is, "t/T" last (an exported policy's layout)
    act_names: tuple[str, ...]  # what each action entry drives
    metric_radius: float  # the match's precision/recall radius and mass cell: the features' scale, under any preset
    obs_scale: tuple[float, ...] | None = None  # divide observations by this before the networks (None: 1)
    object_columns: tuple[int, ...] | None = None  # the object's x, y features, where reset can place it there
    reach: tuple[ReachLimit, ...] = ()  # where the features certainly cannot go (targets warn of shares there)
    task: Task | None = None  # the task's own success measures, for envs with a task beyond the match
    sketch_templates: tuple[str, ...] = ()  # names of the studio's starting sketches (sketch.templates), paper's first

    def __post_init__(self):
        if len(self.obs_names) != self.obs_dim or self.obs_names[-1:] != ("t/T",):
            raise ValueError(f"{self.name}: obs_names must name all {self.obs_dim} entries, t/T last")
        if len(self.act_names) != self.act_dim:
            raise ValueError(f"{self.name}: act_names must name all {self.act_dim} entries")

    @property
    def feature_dim(self) -> int:
        return len(self.feature_names)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return np.asarray(self.feature_low, np.float64), np.asarray(self.feature_high, np.float64)


class VectorEnv(abc.ABC):
    """`num_envs` copies of one env stepped together; actions in [-1, 1]^act_dim."""

    spec: EnvSpec

    def __init__(self, num_envs: int, horizon: int, threads: int = 1):
        if num_envs < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        if horizon < 1:
            raise ValueError(f"horizon must be >= 1, got {horizon}")
        if threads < 1:
            raise ValueError(f"threads must be >= 1, got {threads}")
        self.num_envs = num_envs
        self.horizon = horizon
        self.threads = min(threads, num_envs)  # a step may use this many threads (MuJoCo envs; point-mass uses one)
        self.t = 0

    @abc.abstractmethod
    def reset(self, seed: int | None = None, object_starts: np.ndarray | None = None) -> np.ndarray:
        """Start new episodes in every env; returns observations [num_envs, obs_dim] float32. `object_starts`
        [num_envs, 2] (envs whose spec has object_columns): env i's object starts at row i's x, y instead of the
        env's own draw; a row of NaN keeps the draw."""

    @abc.abstractmethod
    def step(self, actions: np.ndarray) -> tuple[np.ndarray, bool]:
        """Apply actions [num_envs, act_dim]; returns (observations, truncated). truncated is True once t == horizon;
        the caller then resets."""

    @abc.abstractmethod
    def features(self) -> np.ndarray:
        """Matched features of the current states, [num_envs, feature_dim] float64."""

    def geometry(self) -> list:
        """Static scene geometry as trimesh meshes in feature-space coordinates (for the studio's 3-D view)."""
        return []

    def close(self) -> None:
        pass

    def time_feature(self) -> float:
        return self.t / self.horizon


class GymEnv(gym.Env):
    """Single-env gymnasium view of a vector env; reward 0 (the trainer supplies the f-MAX reward; wrap the env in
    `smm_studio.FMaxReward` for a trained run's).

    Subclasses set `vector_class`. info["features"] holds the matched features of the current state. `horizon`
    is the episode length (truncation); `render_mode` one of metadata["render_modes"] or None.
    """

    metadata = {"render_modes": []}
    vector_class: type[VectorEnv]

    def __init__(self, horizon: int | None = None, render_mode: str | None = None):
        spec = self.vector_class.spec
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            modes = ", ".join(self.metadata["render_modes"]) or "none"
            raise UserError(f"{spec.name} cannot render with render_mode={render_mode!r} (supported: {modes})")
        self.render_mode = render_mode
        self._vec = self.vector_class(num_envs=1, horizon=horizon or spec.default_horizon)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(spec.obs_dim,), dtype=np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(spec.act_dim,), dtype=np.float32)

    @property
    def vector_env(self) -> VectorEnv:
        """The one-env vector env underneath (its model and data, e.g. for rendering)."""
        return self._vec

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        obs = self._vec.reset(seed=int(self.np_random.integers(2**31)))
        return obs[0], {"features": self._vec.features()[0]}

    def step(self, action):
        obs, truncated = self._vec.step(np.asarray(action, np.float64)[None])
        return obs[0], 0.0, False, truncated, {"features": self._vec.features()[0]}
