"""Env registry: CLI names -> spec and vectorised constructor; gymnasium ids registered on import.

MuJoCo envs are imported lazily so point-mass work never pays for loading MuJoCo.
"""

from __future__ import annotations

import importlib

import gymnasium as gym

from smm_studio.common import UserError
from smm_studio.envs.base import EnvSpec, VectorEnv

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


def make_vector_env(name: str, num_envs: int, horizon: int | None = None, threads: int = 1) -> VectorEnv:
    """`num_envs` copies of env `name`; `threads` > 1 steps the MuJoCo envs' MjData on that many threads."""
    cls = vector_env_class(name)
    return cls(num_envs=num_envs, horizon=horizon or cls.spec.default_horizon, threads=threads)


for _name, (_module, _, _gym_cls) in _ENVS.items():
    if _GYM_IDS[_name] not in gym.registry:
        gym.register(id=_GYM_IDS[_name], entry_point=f"{_module}:{_gym_cls}")
