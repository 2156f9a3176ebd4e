"""The gymnasium view of the MuJoCo vector envs, in its own module: it renders through smm_studio.render, which
itself builds on the vector envs in _mujoco."""

from __future__ import annotations

import gymnasium as gym
import mujoco
import numpy as np

from smm_studio.envs._mujoco import MujocoVectorEnv
from smm_studio.envs.base import GymEnv
from smm_studio.envs.frames import FrameRenderer


class MujocoGymEnv(GymEnv):
    """Single-env gymnasium view of a MuJoCo vector env; subclasses set `vector_class`.

    As gymnasium's MuJoCo envs: `model` and `data` are the MjModel and MjData (read them, or set state and call
    mj_forward), and `render_mode="rgb_array"` makes `render()` return the current frame [height, width, 3] uint8
    from the env's default camera (headless, MUJOCO_GL=egl by default).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}
    vector_class: type[MujocoVectorEnv]

    def __init__(self, horizon: int | None = None, render_mode: str | None = None, width: int = 480,
                 height: int = 360):
        super().__init__(horizon, render_mode)
        self.width, self.height = width, height
        self._renderer = None  # FrameRenderer, made at the first render()

    @property
    def model(self) -> mujoco.MjModel:
        """The env's MjModel."""
        return self._vec.model

    @property
    def data(self) -> mujoco.MjData:
        """The env's MjData (the state reset and step act on)."""
        return self._vec.datas[0]

    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            gym.logger.warn("render() without a render_mode: make the env with render_mode='rgb_array'")
            return None
        if self._renderer is None:
            self._renderer = FrameRenderer(self.vector_class.spec.name, self.width, self.height)
        return self._renderer.render(self._vec, 0)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        super().close()
