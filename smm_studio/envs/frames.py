"""Headless RGB frames of the MuJoCo envs' states (the envs' `render`, the trainer's monitor frames, videos).

Rendering needs an OpenGL backend: MUJOCO_GL=egl (the default set here; works on CPU through Mesa's EGL and on
GPUs), osmesa, or glfw (needs a display). Videos of rollouts are smm_studio.render's.
"""

from __future__ import annotations

import importlib
import os
from concurrent.futures import ThreadPoolExecutor
from typing import TYPE_CHECKING

import numpy as np

from smm_studio.common import UserError
from smm_studio.envs import renders_frames, vector_env_class
from smm_studio.envs.base import VectorEnv

if TYPE_CHECKING:
    import mujoco

MAX_MARKERS = 500  # target samples drawn per frame; more only slows rendering and hides the robot
_GL_MODULES = {"egl": "mujoco.egl", "osmesa": "mujoco.osmesa", "glfw": "mujoco.glfw"}
_GL_HELP = "set MUJOCO_GL to one of egl, osmesa, glfw"


def _select_gl_backend() -> str:
    """Point MuJoCo's renderer at the backend MUJOCO_GL names (egl if unset); returns the backend name.

    MuJoCo reads MUJOCO_GL once, when first imported; if that happened before the variable was set, the renderer
    would try the default (glfw, which needs a display), so the choice is made again here. A backend whose
    libraries are missing makes even `import mujoco` fail, so that import happens here too, under the same message.
    """
    backend = os.environ.setdefault("MUJOCO_GL", "egl").strip().lower()
    if backend not in _GL_MODULES:
        raise UserError(f"MUJOCO_GL={backend!r} is not a rendering backend; {_GL_HELP}")
    try:
        context_class = importlib.import_module(_GL_MODULES[backend]).GLContext
        from mujoco.rendering.classic import gl_context
    except Exception as error:  # missing libraries surface as ImportError, OSError, AttributeError or GL errors
        reason = f"{type(error).__name__}: {error}"
        raise UserError(f"MUJOCO_GL={backend} is not usable here ({reason}); {_GL_HELP}") from None
    gl_context.GLContext = context_class
    return backend


def _mujoco_env_class(env_name: str) -> type[VectorEnv]:
    if not renders_frames(env_name):
        raise UserError(f"env {env_name!r} has no MuJoCo model to render; its runs are shown in the studio's plots")
    return vector_env_class(env_name)


def subsample(samples: np.ndarray, limit: int = MAX_MARKERS, seed: int = 0) -> np.ndarray:
    """At most `limit` rows of `samples`, drawn without replacement (all of them if there are fewer)."""
    samples = np.asarray(samples)
    if len(samples) <= limit:
        return samples
    return samples[np.random.default_rng(seed).choice(len(samples), limit, replace=False)]


class FrameRenderer:
    """Renders RGB frames of one MuJoCo env's states, optionally with target markers.

    One GL context per instance: build it once, call `render` per frame, `close` when done (or use `with`).
    A GL context can only be current in one thread, so all GL work runs on the instance's own worker thread:
    `render` may be called from any thread (calls are serialised).
    Frames of any vector env of the same env name can be rendered: `render(vector_env, index)` draws env `index`.
    `camera` is a free MjvCamera set to the env's default view; change its lookat, distance, azimuth and
    elevation to move the view.
    """

    def __init__(self, env_name: str, width: int = 480, height: int = 360, target_samples: np.ndarray | None = None):
        backend = _select_gl_backend()
        import mujoco

        self._env = _mujoco_env_class(env_name)(num_envs=1, horizon=1)
        model = self._env.model
        # Light the scene from the camera too: the Pusher model has only one light, straight above the arm.
        model.vis.headlight.ambient[:] = 0.3
        model.vis.headlight.diffuse[:] = 0.5
        # Coarser spheres and capsules: hundreds of markers per frame dominate software rendering otherwise.
        model.vis.quality.numslices = 12
        model.vis.quality.numstacks = 8
        # Hide Fetch's mocap handle and guide lines: they are control machinery, not scene.
        model.geom_rgba[model.body_mocapid[model.geom_bodyid] >= 0, 3] = 0.0
        # The offscreen framebuffer must hold the frame; the models' default is 640x480.
        model.vis.global_.offwidth = max(model.vis.global_.offwidth, width)
        model.vis.global_.offheight = max(model.vis.global_.offheight, height)
        self._gl_thread = ThreadPoolExecutor(max_workers=1, thread_name_prefix="smm-render")
        try:
            self._renderer = self._gl_thread.submit(mujoco.Renderer, model, height=height, width=width).result()
        except Exception as error:
            self._gl_thread.shutdown()
            reason = f"could not start headless rendering with MUJOCO_GL={backend} ({error})"
            raise UserError(f"{reason}; {_GL_HELP}") from None
        # Marker spheres would cast shadows onto the scene that read as more points.
        self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
        self.camera = mujoco.MjvCamera()
        self._env.camera.apply(self.camera)
        # Sites are markers of the source models (Fetch's unused goal, the block's centre), not scene.
        self._option = mujoco.MjvOption()
        self._option.sitegroup[:] = 0
        self._markers: list[tuple[np.ndarray, np.ndarray, float]] = []
        if target_samples is not None:
            self.set_targets(target_samples)

    def set_targets(self, target_samples: np.ndarray | None) -> None:
        """Draw these feature samples [N, feature_dim] (at most MAX_MARKERS of them) into every later frame."""
        self._markers = []
        if target_samples is None:
            return
        samples = np.asarray(target_samples, np.float64)
        feature_dim = self._env.spec.feature_dim
        if samples.ndim != 2 or samples.shape[1] != feature_dim:
            raise UserError(
                f"target samples must have shape [N, {feature_dim}] for {self._env.spec.name}, got {samples.shape}"
            )
        points = self._env.world_points(subsample(samples))
        for group in self._env.point_groups:
            self._markers.append((points[group.label], np.asarray(group.rgba, np.float32), group.radius))

    def render(self, vector_env: VectorEnv | None = None, index: int = 0) -> np.ndarray:
        """Frame [height, width, 3] uint8 of env `index` of `vector_env` (a vector env of this env name), or of
        the env's nominal start pose when `vector_env` is None."""
        data = self._env.initial_data() if vector_env is None else vector_env.datas[index]
        return self._gl_thread.submit(self._render_data, data).result()

    def _render_data(self, data: mujoco.MjData) -> np.ndarray:
        import mujoco

        self._renderer.update_scene(data, camera=self.camera, scene_option=self._option)
        scene = self._renderer.scene
        identity = np.eye(3).ravel()
        for points, rgba, radius in self._markers:
            size = np.array([radius, 0.0, 0.0])
            for point in points:
                if scene.ngeom >= scene.maxgeom:
                    break
                mujoco.mjv_initGeom(scene.geoms[scene.ngeom], mujoco.mjtGeom.mjGEOM_SPHERE, size, point, identity, rgba)
                scene.ngeom += 1
        return self._renderer.render()

    def close(self) -> None:
        """Free the GL context (do it explicitly: a context freed at interpreter exit can raise). Idempotent."""
        if self._renderer is None:
            return
        self._gl_thread.submit(self._renderer.close).result()
        self._gl_thread.shutdown()
        self._renderer = None

    def __enter__(self) -> FrameRenderer:
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()

