"""Env registry: CLI names -> spec and vectorised constructor; gymnasium ids registered on import; the default env;
each env's task measures (its spec's `task`).

MuJoCo envs are imported lazily so point-mass work never pays for loading MuJoCo. What an env is (features, bounds,
horizon, task measures, starting sketches) is its module's spec; a new env is a module, its entry below and its
presets (fmax/presets.py).
"""

from __future__ import annotations

import importlib

import gymnasium as gym
import numpy as np

from smm_studio.common import UserError
from smm_studio.envs.base import EnvSpec, Task, VectorEnv

# name -> (module, vector env class, gymnasium env class)
_ENVS: dict[str, tuple[str, str, str]] = {
    "point-mass": ("smm_studio.envs.point_mass", "PointMassVectorEnv", "PointMassEnv"),
    "pusher-draw": ("smm_studio.envs.pusher", "PusherDrawVectorEnv", "PusherDrawEnv"),
    "pusher-push": ("smm_studio.envs.pusher", "PusherPushVectorEnv", "PusherPushEnv"),
    "fetch-push": ("smm_studio.envs.fetch", "FetchPushVectorEnv", "FetchPushEnv"),
}
_GYM_IDS = {
    "point-mass": "smm_studio/PointMass-v0",
    "pusher-draw": "smm_studio/PusherDraw-v0",
    "pusher-push": "smm_studio/PusherPush-v0",
    "fetch-push": "smm_studio/FetchPush-v0",
}

ENV_NAMES: tuple[str, ...] = tuple(_ENVS)
DEFAULT_ENV = "point-mass"
"""The env of every way in that is given neither an env nor a target (TrainConfig.env, the studio, sweeps)."""


def _check_name(name: str) -> None:
    if name not in _ENVS:
        raise UserError(f"unknown env {name!r}; choose one of: {', '.join(ENV_NAMES)}")


def vector_env_class(name: str) -> type[VectorEnv]:
    _check_name(name)
    module, cls, _ = _ENVS[name]
    return getattr(importlib.import_module(module), cls)


def gym_id(name: str) -> str:
    """The gymnasium id of env `name`, e.g. "smm_studio/PusherDraw-v0" for pusher-draw."""
    _check_name(name)
    return _GYM_IDS[name]


def get_spec(name: str) -> EnvSpec:
    return vector_env_class(name).spec


def renders_frames(name: str) -> bool:
    """Env `name` can render frames (MuJoCo envs have a camera; the point-mass has none): the one place that
    decides whether a run writes a frame per evaluation for the studio's monitor."""
    return getattr(vector_env_class(name), "camera", None) is not None


def task_of(name: str) -> Task | None:
    """Env `name`'s task measures; None for an env without a task, or a name no env has here (a run from elsewhere)."""
    return get_spec(name).task if name in _ENVS else None


def tasks() -> dict[str, Task]:
    """Every env's task measures, by env name, of the envs that load here (a MuJoCo env's module needs MuJoCo)."""
    found = {}
    for name in ENV_NAMES:
        try:
            task = task_of(name)
        except (ImportError, OSError):  # no MuJoCo, or its native libraries fail to load
            continue
        if task is not None:
            found[name] = task
    return found


def task_metrics(name: str, rollouts: np.ndarray) -> dict[str, float]:
    """Env `name`'s task measures of rollouts [episodes, horizon, features]; {} for envs without a task."""
    task = task_of(name)
    return {} if task is None else task.measure(rollouts)


def task_modes(name: str) -> dict[str, str]:
    """Each task measure of env `name` and which way is better ("max" / "min"); {} for envs without a task."""
    task = task_of(name)
    return {} if task is None else dict(task.modes)


def describe_task(name: str, row: dict) -> str:
    """The task measures of one of env `name`'s metrics rows in words ("" when it has none): the run list's."""
    task = task_of(name)
    return task.describe(row) if task is not None and task.headline in row else ""


def evaluation_rank(name: str, row: dict) -> tuple[float, ...]:
    """How one of env `name`'s evaluations (a metrics row) ranks among its run's, higher is better: a run keeps the
    policy of its best (`--policy best`, the studio's "best"), which is also a sweep trial's best evaluation. Where
    the env has a task, its headline figure first (push success, block in box: what the task asks for; the match
    of a Pusher Push policy that pushes in half its episodes can be near-perfect), then the match score
    (metrics.match_score), which alone ranks the evaluations of envs without a task."""
    from smm_studio.metrics import match_score  # scipy: only where evaluations are ranked, not for the CLI's parser

    task = task_of(name)
    if task is None:
        return (match_score(row),)
    sign = 1.0 if task.modes[task.headline] == "max" else -1.0
    return sign * row[task.headline], match_score(row)


def make_vector_env(name: str, num_envs: int, horizon: int | None = None, threads: int = 1) -> VectorEnv:
    """`num_envs` copies of env `name`; `threads` > 1 steps the MuJoCo envs' MjData on that many threads."""
    cls = vector_env_class(name)
    return cls(num_envs=num_envs, horizon=horizon or cls.spec.default_horizon, threads=threads)


for _name, (_module, _, _gym_cls) in _ENVS.items():
    if _GYM_IDS[_name] not in gym.registry:
        gym.register(id=_GYM_IDS[_name], entry_point=f"{_module}:{_gym_cls}")
