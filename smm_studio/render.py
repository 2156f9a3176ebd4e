"""Headless videos of policy rollouts, with the target cloud drawn into every frame (frames: smm_studio.envs.frames).

Rendering needs an OpenGL backend: MUJOCO_GL=egl (the default set here; works on CPU through Mesa's EGL and on
GPUs), osmesa, or glfw (needs a display).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from smm_studio.common import UserError
from smm_studio.envs.frames import FrameRenderer, _mujoco_env_class

VIDEO_SUFFIXES = (".mp4", ".gif")

Policy = Callable[[np.ndarray], np.ndarray]


def _video_writer(out_path: Path, fps: int):
    import imageio.v2 as imageio

    if out_path.suffix == ".gif":
        return imageio.get_writer(out_path, mode="I", duration=1000.0 / fps, loop=0)
    # macro_block_size 2: keep the frame size as is (yuv420p only needs even sides) instead of rescaling it.
    return imageio.get_writer(out_path, fps=fps, codec="libx264", pixelformat="yuv420p", macro_block_size=2)


def render_rollouts(
    env_name: str,
    horizon: int,
    policy: Policy | None,
    target_samples: np.ndarray | None,
    out_path: Path,
    episodes: int = 1,
    width: int = 480,
    height: int = 360,
    fps: int = 30,
    seed: int = 0,
) -> Path:
    """Roll out `policy` for `episodes` episodes of `horizon` steps and write them as one video.

    Args:
        env_name: a MuJoCo env name (pusher-draw, pusher-push, fetch-push); point-mass raises UserError.
        horizon: steps per episode.
        policy: maps observations [1, obs_dim] float32 (as the env returns them) to actions [1, act_dim] in
            [-1, 1]; None means uniformly random actions.
        target_samples: feature samples [N, feature_dim] drawn as marker spheres (at most 500), or None.
        out_path: .mp4 (H.264 through imageio-ffmpeg) or .gif.
        episodes: episode e starts from `env.reset(seed=seed + e)`.
        width, height: frame size in pixels (even numbers for .mp4).
        fps: frames per second of the video.
        seed: seeds the episode starts and the random actions.

    Returns:
        `out_path`, holding episodes * (horizon + 1) frames (each episode's start state, then one frame per step).
    """
    out_path = Path(out_path)
    if out_path.suffix not in VIDEO_SUFFIXES:
        raise UserError(f"video file must end in {' or '.join(VIDEO_SUFFIXES)}, got {out_path.name!r}")
    if episodes < 1 or horizon < 1:
        raise UserError(f"episodes and horizon must be >= 1, got {episodes} and {horizon}")
    if out_path.suffix == ".mp4" and (width % 2 or height % 2):
        raise UserError(f"an .mp4 needs an even width and height, got {width}x{height}")
    with FrameRenderer(env_name, width, height, target_samples) as frames:
        env = _mujoco_env_class(env_name)(num_envs=1, horizon=horizon)
        rng = np.random.default_rng(seed)
        out_path.parent.mkdir(parents=True, exist_ok=True)
        writer = _video_writer(out_path, fps)
        try:
            for episode in range(episodes):
                obs = env.reset(seed=seed + episode)
                writer.append_data(frames.render(env))
                done = False
                while not done:
                    if policy is None:
                        actions = rng.uniform(-1.0, 1.0, (1, env.spec.act_dim))
                    else:
                        actions = np.asarray(policy(obs), np.float64).reshape(1, env.spec.act_dim)
                    obs, done = env.step(actions)
                    writer.append_data(frames.render(env))
        finally:
            writer.close()
    return out_path
