"""Headless rendering: frames, target markers, videos of the expected length, and clear errors."""

from __future__ import annotations

import threading

import imageio.v3 as iio
import numpy as np
import pytest

from smm_studio import UserError
from smm_studio.envs import make_vector_env
from smm_studio.envs.frames import MAX_MARKERS, FrameRenderer, _select_gl_backend, subsample
from smm_studio.render import render_rollouts

W, H = 96, 72
pytestmark = pytest.mark.usefixtures("gl_backend")


def sin_trace(n: int = 2000) -> np.ndarray:
    a = np.linspace(-np.pi, np.pi, n, endpoint=False)
    return np.stack([0.75 * np.cos(a), 0.75 * np.sin(a) - 0.6, 0.3 * np.sin(2 * (a + np.pi))], axis=1)


@pytest.mark.parametrize("name", ["pusher-draw", "pusher-push", "fetch-push"])
def test_frame_is_an_image_of_the_scene(name):
    env = make_vector_env(name, 2)
    env.reset(seed=0)
    with FrameRenderer(name, W, H) as frames:
        image = frames.render(env, 1)
        still = frames.render()
    assert image.shape == (H, W, 3) and image.dtype == np.uint8
    assert image.std() > 10  # not blank
    assert still.shape == image.shape


def test_target_markers_are_drawn():
    with FrameRenderer("pusher-draw", W, H) as frames:
        plain = frames.render()
        frames.set_targets(sin_trace())
        marked = frames.render()
        frames.set_targets(None)
        cleared = frames.render()
    assert np.abs(marked.astype(int) - plain).sum(axis=2).astype(bool).mean() > 0.01
    np.testing.assert_array_equal(plain, cleared)


def test_fetch_frames_follow_the_env_state():
    env = make_vector_env("fetch-push", 2)
    env.reset(seed=0)  # the two blocks start in different places
    with FrameRenderer("fetch-push", W, H) as frames:
        assert not np.array_equal(frames.render(env, 0), frames.render(env, 1))


def test_render_from_another_thread():
    """The studio renders from its callback threads; the GL context lives on the renderer's own thread."""
    with FrameRenderer("pusher-push", W, H) as frames:
        here = frames.render()
        there = []
        worker = threading.Thread(target=lambda: there.append(frames.render()))
        worker.start()
        worker.join()
        frames.close()  # closing twice is harmless
    np.testing.assert_array_equal(here, there[0])


def test_target_shape_is_checked():
    with FrameRenderer("pusher-push", W, H) as frames, pytest.raises(UserError, match="shape"):
        frames.set_targets(np.zeros((10, 3)))


def test_subsample_caps_the_markers():
    samples = np.arange(3000.0).reshape(1000, 3)
    assert len(subsample(samples)) == min(1000, MAX_MARKERS)
    assert len(subsample(samples[:10])) == 10


@pytest.mark.parametrize("suffix", [".gif", ".mp4"])
def test_render_rollouts_writes_a_video(tmp_path, suffix):
    out = render_rollouts("pusher-draw", 6, None, sin_trace(), tmp_path / f"run{suffix}", episodes=2, width=W, height=H)
    frames = iio.imread(out)
    assert frames.shape == (2 * 7, H, W, 3)
    assert frames.std() > 10
    assert not np.array_equal(frames[0], frames[6])  # random actions move the arm


def test_render_rollouts_calls_the_policy(tmp_path):
    seen = []

    def policy(obs: np.ndarray) -> np.ndarray:
        seen.append(obs)
        return np.tile([1.0, -1.0], (len(obs), 1))

    render_rollouts("fetch-push", 4, policy, None, tmp_path / "fetch.gif", width=W, height=H)
    assert len(seen) == 4 and all(o.shape == (1, 23) and o.dtype == np.float32 for o in seen)


def test_point_mass_has_nothing_to_render(tmp_path):
    with pytest.raises(UserError, match="point-mass"):
        render_rollouts("point-mass", 5, None, None, tmp_path / "pm.gif")


def test_bad_video_suffix(tmp_path):
    with pytest.raises(UserError, match=".mp4"):
        render_rollouts("pusher-draw", 5, None, None, tmp_path / "video.avi")


def test_unknown_gl_backend_is_a_user_error(monkeypatch):
    monkeypatch.setenv("MUJOCO_GL", "nonsense")
    with pytest.raises(UserError, match="egl, osmesa, glfw"):
        _select_gl_backend()
