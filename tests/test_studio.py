"""The studio without a browser: build it on a local viser server and drive its handles, callbacks and click rays."""

from __future__ import annotations

import io
import json

import numpy as np
import pytest
import viser

from smm_studio.fmax.presets import preset_config
from smm_studio.runs import RunStore
from smm_studio.runs.store import create_run
from smm_studio.sketch import Curve, Region
from smm_studio.studio import build_app
from smm_studio.studio.runs_panel import LOGITS, reward_curve
from smm_studio.targets import MAX_FILE_BYTES, MAX_SAMPLES, load_target_file, make_scripted

DOWN = np.array([0.0, 0.0, -1.0])


@pytest.fixture
def app(tmp_path):
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    studio = build_app(server, tmp_path / "runs", tmp_path / "targets")
    studio.monitor.close()  # tests call poll() themselves, so nothing races them
    yield studio
    studio.close()
    server.stop()


def click(app, x: float, y: float, z: float = 50.0) -> None:
    """A click ray straight down onto the horizontal drawing plane."""
    app.scene.handle_ray(None, np.array([x, y, z]), DOWN)


def press(button) -> None:
    """Setting a button's value runs its on_click callbacks (event.client is None), as a browser click would."""
    button.value = True


def last_notice(app) -> str:
    title, body = app.notifications[-1]
    return f"{title}: {body}"


def test_opens_on_point_mass_with_the_infinity_target(app):
    assert app.env.value == "point-mass"
    assert app.target.name == "infinity" and app.target.samples.shape == (4000, 2)
    assert app.runs.divergence.value == "rkl"


def test_clicks_on_the_plane_draw_a_curve_that_becomes_the_target(app):
    for x, y in [(0, 0), (10, 5), (20, 0), (10, -5)]:
        click(app, x, y)
    (curve,) = app.sketch.spec.strokes
    assert isinstance(curve, Curve)
    np.testing.assert_allclose(np.array(curve.points)[:, :2], [(0, 0), (10, 5), (20, 0), (10, -5)])
    assert app.sketch.preview.shape == (4000, 2)  # the live preview
    press(app.sketch.use_button)
    target = app.target
    assert target.name == "sketch" and target.samples.shape == (4000, 2)
    assert json.loads(target.sketch)["strokes"][0]["kind"] == "curve"


def test_tilted_plane_and_surface_clicks(app):
    app.scene.orientation.value = "x = const"
    app.scene.offset.value = 5.0
    app.scene.handle_ray(None, np.array([50.0, 1.0, 2.0]), np.array([-1.0, 0.0, 0.0]))
    np.testing.assert_allclose(app.sketch.spec.strokes[0].points[0], (5.0, 1.0, 2.0))
    app.scene.lands_on.value = "surfaces"
    app.scene.handle_ray(None, np.array([3.0, 4.0, 50.0]), DOWN)  # the point-mass floor tile, top at z = -0.01
    np.testing.assert_allclose(app.sketch.spec.strokes[0].points[1], (3.0, 4.0, -0.01), atol=1e-9)


def test_regions_blobs_weights_and_subtraction(app):
    app.sketch.tool.value = "region"
    app.sketch.size.value = (10.0, 10.0, 1.0)
    click(app, 0, 0)
    app.sketch.stroke.value = "(none)"  # controls now set up the next stroke instead of editing the box
    app.sketch.shape.value = "sphere"
    app.sketch.size.value = (3.0, 0.0, 0.0)
    app.sketch.subtract.value = True
    click(app, 0.5, 8)
    box, region = app.sketch.spec.strokes
    assert box.shape == "box" and not box.subtract
    assert isinstance(region, Region) and region.subtract and region.shape == "sphere"
    click(app, 0, 0)  # on the box's centre handle: selects it rather than adding a stroke
    assert app.sketch.editor.selected == 0 and len(app.sketch.spec.strokes) == 2
    app.sketch.stroke.value = "(none)"
    app.sketch.tool.value = "blob"
    app.sketch.std.value = 0.5
    click(app, 30, 30)
    app.sketch.weight.value = 0.25
    assert app.sketch.spec.strokes[2].weight == 0.25
    samples = app.sketch.preview
    assert (np.linalg.norm(samples - [0.5, 8], axis=1) > 3 - 1e-9).all()


def test_drag_delete_undo_redo(app):
    for x, y in [(0, 0), (10, 0), (20, 5)]:
        click(app, x, y)
    click(app, 10, 0)  # picks the middle control point
    assert app.sketch.editor.selected_point == 1 and app.sketch.drawing.gizmo is not None
    app.sketch.editor.move_selected(np.array([10.0, 7.0, 0.0]))
    assert app.sketch.spec.strokes[0].points[1][:2] == (10.0, 7.0)
    press(app.sketch.delete_point)
    assert len(app.sketch.spec.strokes[0].points) == 2
    press(app.sketch.undo_button)
    assert len(app.sketch.spec.strokes[0].points) == 3
    press(app.sketch.redo_button)
    assert len(app.sketch.spec.strokes[0].points) == 2
    press(app.sketch.delete_stroke)
    assert not app.sketch.spec.strokes


@pytest.mark.parametrize("draw, message", [
    (lambda app: click(app, 1, 1), "at least 2"),
    (lambda app: (setattr(app.sketch.tool, "value", "region"), setattr(app.sketch.size, "value", (4.0, 0.0, 1.0)),
                  click(app, 0, 0)), "zero volume"),
    (lambda app: (setattr(app.sketch.tool, "value", "region"), click(app, 0, 0),
                  setattr(app.sketch.stroke, "value", "(none)"), setattr(app.sketch.subtract, "value", True),
                  setattr(app.sketch.shape, "value", "sphere"), setattr(app.sketch.size, "value", (50.0, 0.0, 0.0)),
                  click(app, 20, 20)), "nothing is left"),
])
def test_bad_sketches_notify_and_keep_the_target(app, draw, message):
    before = app.target
    draw(app)
    press(app.sketch.use_button)
    assert message in last_notice(app)
    assert app.target is before


@pytest.mark.parametrize("count", [0, MAX_SAMPLES + 1])
def test_sample_count_out_of_range_notifies(app, count):
    click(app, 0, 0)
    click(app, 10, 10)
    app.sketch.samples.value = count
    assert "sample count" in last_notice(app)
    press(app.sketch.use_button)
    assert "sample count" in last_notice(app) and app.target.name == "infinity"


def test_save_reopen_and_edit_a_drawn_target(app, tmp_path):
    for x, y in [(0, 0), (10, 5), (20, 0)]:
        click(app, x, y)
    press(app.sketch.use_button)
    app.targets.name.value = "my-curve"
    press(app.targets.save)
    path = tmp_path / "targets" / "my-curve.npz"
    saved = load_target_file(path)
    assert saved.sketch is not None
    (curve,) = app.sketch.spec.strokes
    assert saved.stroke_names == (curve.id,) and (saved.stroke_labels == 0).all()  # one stroke: every sample its own
    press(app.sketch.clear_button)
    assert not app.sketch.spec.strokes
    press(app.targets.load_scripted)
    assert app.target.name == app.targets.scripted.value
    assert "my-curve" in app.targets.saved.options
    app.targets.saved.value = "my-curve"
    press(app.targets.open_saved)
    assert app.target.name == "my-curve"
    assert len(app.sketch.spec.strokes[0].points) == 3  # editable again


def test_bad_names_and_uploads_notify_and_touch_nothing(app, tmp_path):
    app.targets.name.value = "../escape"
    press(app.targets.save)
    assert "invalid target name" in last_notice(app)
    assert not (tmp_path / "escape.npz").exists() and not (tmp_path / "targets").exists()
    before = app.target
    app.targets.upload_bytes(None, "big.npz", b"\0" * (MAX_FILE_BYTES + 1))
    assert "limit" in last_notice(app)
    app.targets.upload_bytes(None, "junk.npz", b"not a zip file")
    assert "not a valid .npz" in last_notice(app)
    buffer = io.BytesIO()
    np.savez(buffer, samples=np.zeros((50, 3)), env=np.array("point-mass"))
    app.targets.upload_bytes(None, "wide.npz", buffer.getvalue())
    assert "columns" in last_notice(app)
    assert app.target is before


def test_upload_a_target_file(app):
    target = make_scripted("spiral")
    app.targets.upload_bytes(None, "spiral.npz", target.to_bytes())
    assert app.target.name == "spiral" and len(app.target.samples) == len(target.samples)


def test_divergence_dropdown_redraws_the_reward_shape(app):
    app.runs.divergence.value = "fkl"
    x, y = app.runs.reward_plot.data
    np.testing.assert_allclose(x, LOGITS)
    np.testing.assert_allclose(y, reward_curve("fkl"))
    assert "forward KL" in app.runs.divergence_label.content and "support term" in app.runs.divergence_label.content
    # The reward a forward-KL run trains on: e^l, flat above its preset's cap of 2.
    np.testing.assert_allclose(y, np.exp(np.minimum(LOGITS, 2.0)), rtol=1e-6)
    app.runs.divergence.value = "rkl"
    np.testing.assert_allclose(app.runs.reward_plot.data[1], LOGITS)
    assert "support term" not in app.runs.divergence_label.content


def test_start_without_a_budget_gets_the_clis_default_and_the_targets_horizon(app, monkeypatch):
    """Start run creates its run through the CLI's path (create_training_run): no budget means DEFAULT_MINUTES
    there too, and the horizon is the target's (the spiral's 480, not the env's 120)."""
    from smm_studio.studio import runs_panel

    started = []
    monkeypatch.setattr(runs_panel, "start_training", lambda run, resume=False: started.append(run) or FakeProcess())
    app.set_target(make_scripted("spiral", n=500))
    app.runs.minutes.value = 0
    app.runs.env_steps.value = 0
    press(app.runs.start_button)
    (run,) = started
    config = run.config()
    assert (config["minutes"], config["env_steps"]) == (runs_panel.DEFAULT_MINUTES, None)
    assert (config["target_name"], config["horizon"], config["preset"]) == ("spiral", 480, "fast")


def test_start_takes_the_settings_field_on_top_of_the_preset_and_refuses_bad_ones(app, monkeypatch):
    from smm_studio.studio import runs_panel

    started = []
    monkeypatch.setattr(runs_panel, "start_training", lambda run, resume=False: started.append(run) or FakeProcess())
    app.set_target(make_scripted("spiral", n=500))
    for bad, message in (("temperature", "a setting must be KEY=VALUE, got 'temperature'"),
                         ("nonsense=1", "unknown config field 'nonsense'"),
                         ("temperature=warm", "temperature must be a number, got 'warm'"),
                         ("temperature=0.5\ntemperature=1", "setting 'temperature' is given twice"),
                         ("object_start_fraction=0.5", "point-mass has no object to start elsewhere"),
                         ("divergence=fkl", "divergence has its own control above")):
        app.runs.settings.value = bad
        press(app.runs.start_button)
        assert message in last_notice(app) and last_notice(app).startswith("Run not started")
    assert not started and not app.store.summaries()

    app.runs.settings.value = "temperature = 0.5\n\ngamma=0.95\nhidden=[64, 64]"
    press(app.runs.start_button)
    (run,) = started
    config = run.config()
    assert (config["temperature"], config["gamma"], config["hidden"]) == (0.5, 0.95, [64, 64])
    assert config["grad_pen_weight"] == preset_config("fast", "point-mass").grad_pen_weight  # the rest: the preset's


class FakeProcess:
    """Stands in for a trainer process (Popen's poll) where a test only checks what Start run wrote."""

    def poll(self) -> int:
        return 0


def fake_run(store: RunStore, state: str = "running"):
    """A run folder as a trainer would leave it, without training."""
    target = make_scripted("infinity", n=500)
    run = create_run(store, preset_config("fast", "point-mass", env_steps=10_000).to_json(), target)
    run.write_status(state, env_steps=4000, wall_s=10.0, pid=None)
    run.append_metrics({"env_steps": 2000, "precision": 0.2, "recall": 0.1, "chamfer": 5.0, "disc_loss": 1.3,
                        "mean_reward": -1.0})
    run.append_metrics({"env_steps": 4000, "precision": 0.5, "recall": 0.4, "chamfer": 2.0, "disc_loss": 1.1,
                        "mean_reward": -0.5})
    rng = np.random.default_rng(0)
    run.save_marginal(4000, rng.normal(size=(2000, 2)), rng.normal(size=(4, 120, 2)), keep_snapshot=False)
    return run


def test_run_list_monitor_overlay_and_compare_table(app):
    run = fake_run(app.store, "stopped")
    other = fake_run(app.store, "finished")
    app.monitor.poll()
    assert set(app.runs.rows) == {run.run_id, other.run_id}  # runs from before the studio started
    row = app.runs.rows[run.run_id]
    assert "stopped" in row.line.content and row.progress.value == 40.0 and not row.resume.disabled
    assert "best" not in row.line.content  # no best-policy record: nothing claimed
    run.write_status("stopped", env_steps=4000, wall_s=10.0, best={"env_steps": 2000, "precision": 0.9, "recall": 0.8})
    app.monitor.poll()
    assert "best 0.90 / 0.80 at 2,000 steps" in row.line.content
    row.show.value = True
    app.runs.rows[other.run_id].show.value = True
    app.monitor.poll()
    assert app.monitor.overlay_updates == 2
    assert len(app.monitor.overlays[run.run_id].clouds["position"].points) == 2000
    app.monitor.poll()
    assert app.monitor.overlay_updates == 2  # unchanged snapshots send nothing
    assert run.run_id in app.monitor.table.content and other.run_id in app.monitor.table.content
    app.monitor.focus(run.run_id)
    app.monitor.poll()
    x, precision, recall = app.monitor.plots["match"].data
    np.testing.assert_allclose(x, [2000, 4000])
    np.testing.assert_allclose(precision, [0.2, 0.5])
    run.save_marginal(6000, np.zeros((3000, 2)), np.zeros((2, 120, 2)), keep_snapshot=False)
    app.monitor.poll(full=False)
    assert len(app.monitor.overlays[run.run_id].clouds["position"].points) == 3000
    row.show.value = False
    assert run.run_id not in app.monitor.overlays


def test_the_mass_measure_and_each_strokes_share_are_shown_for_a_drawn_target(app):
    from smm_studio.sketch import Blob, SketchSpec, sample_sketch
    from smm_studio.targets import Target

    spec = SketchSpec("point-mass", samples=1000, strokes=[Blob((-5, 0, 0), 0.3, weight=3.0, id="major"),
                                                           Blob((5, 0, 0), 0.3, weight=1.0, id="minor")])
    drawn = sample_sketch(spec, ("x", "y"), np.random.default_rng(0))
    target = Target(drawn.samples, ("x", "y"), "point-mass", 120, stroke_names=drawn.stroke_names,
                    stroke_labels=drawn.stroke_labels)
    run = create_run(app.store, preset_config("fast", "point-mass", env_steps=10_000).to_json(), target)
    run.write_status("running", env_steps=4000, wall_s=10.0, pid=None)
    run.append_metrics({"env_steps": 4000, "precision": 0.8, "recall": 0.9, "chamfer": 0.3, "mass_tv": 0.3,
                        "mass_tv_floor": 0.08})
    policy = np.r_[np.full((10, 2), [-5.0, 0.0]), np.full((30, 2), [5.0, 0.0]), np.full((10, 2), [0.0, 9.0])]
    run.save_marginal(4000, policy, np.zeros((1, 120, 2)), keep_snapshot=False)
    app.monitor.focus(run.run_id)
    app.monitor.poll()
    assert "mass TV 0.30 (floor 0.08)" in app.runs.rows[run.run_id].line.content
    np.testing.assert_allclose(app.monitor.plots["mass"].data[1:], [[0.3], [0.08]])
    assert app.monitor.shares.visible
    assert "| major | 0.25 | 0.75 |" in app.monitor.shares.content  # the 10 states at (0, 9) are on no stroke
    assert "| minor | 0.75 | 0.25 |" in app.monitor.shares.content
    app.monitor.focus(fake_run(app.store).run_id)  # a scripted target: no strokes
    app.monitor.poll()
    assert not app.monitor.shares.visible


def test_a_done_runs_policy_downloads_as_onnx(app):
    ort = pytest.importorskip("onnxruntime", reason="onnxruntime is not installed (the `export` extra)")
    from smm_studio.fmax.config import TrainConfig
    from smm_studio.fmax.trainer import Learner
    from smm_studio.runs.checkpoint import save_checkpoint

    run = fake_run(app.store, "running")  # with no live process: interrupted
    config = TrainConfig.from_json(run.config())
    config.eval_episodes = 2  # the export evaluates its policy first
    run.write_config(config.to_json())
    agent = Learner(config, run.target())
    save_checkpoint(run.checkpoints_dir, 4000, agent.state_dict())
    app.monitor.poll()
    row = app.runs.rows[run.run_id]
    assert row.download.disabled
    assert app.runs.download_policy(None, run.run_id) is None and "interrupted" in last_notice(app)
    run.write_status("stopped", env_steps=4000, wall_s=10.0, pid=None)
    app.monitor.poll()
    assert not row.download.disabled
    data = app.runs.download_policy(None, run.run_id)  # from Python there is no client to send it to
    assert data == (run.path / "export" / "policy-latest.onnx").read_bytes()
    obs = np.array([[1.0, -2.0, 0.5]], np.float32)
    (action,) = ort.InferenceSession(data, providers=["CPUExecutionProvider"]).run(["action"], {"obs": obs})
    np.testing.assert_allclose(action, agent.act(obs, deterministic=True), atol=1e-5)


def test_task_metrics_of_a_push_run_are_plotted_and_listed(app):
    target = make_scripted("pusher-push", n=1000)
    run = create_run(app.store, preset_config("fast", "pusher-push", env_steps=100_000).to_json(), target)
    run.write_status("running", env_steps=20_000, wall_s=30.0, pid=None)
    for steps, success, close, distance in ((10_000, 0.0, 0.0, 0.24), (20_000, 0.5, 0.25, 0.1)):
        run.append_metrics({"env_steps": steps, "precision": 0.5, "recall": 0.4, "chamfer": 0.1, "disc_loss": 1.0,
                            "mean_reward": -1.0, "push_success": success, "push_success_8cm": close,
                            "final_object_goal_distance": distance})
    point_mass = fake_run(app.store, "finished")
    app.monitor.poll()
    assert "push 50% within 0.1 m (25% within 0.08), final distance 0.100 m" in app.runs.rows[run.run_id].line.content
    assert "push" not in app.runs.rows[point_mass.run_id].line.content
    app.monitor.focus(run.run_id)
    app.monitor.poll()
    push_plot = app.monitor.plots["push task"]
    assert push_plot.visible and not app.monitor.plots["box task"].visible
    x, success, close, distance = push_plot.data
    np.testing.assert_allclose(x, [10_000, 20_000])
    np.testing.assert_allclose(success, [0.0, 0.5])
    np.testing.assert_allclose(distance, [0.24, 0.1])
    app.runs.rows[run.run_id].show.value = True
    app.monitor.poll()
    assert "| push_success | block_in_box |" in app.monitor.table.content
    assert app.monitor.table.content.splitlines()[-1].endswith("| 0.5 | – |")
    app.monitor.focus(point_mass.run_id)
    app.monitor.poll()
    assert not push_plot.visible  # a point-mass run has no task measures


def test_unavailable_env_is_left_out_of_the_dropdown(tmp_path, monkeypatch):
    import smm_studio.studio.app as studio_app

    real = studio_app.env_availability

    def without_pusher():
        out = real()
        out["pusher-draw"] = "ImportError: No module named 'mujoco'"
        return out

    monkeypatch.setattr(studio_app, "env_availability", without_pusher)
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        studio = build_app(server, tmp_path / "runs", tmp_path / "targets")
        studio.monitor.close()
        assert "pusher-draw" not in studio.env.options and "point-mass" in studio.env.options
        assert not studio.switch_env(None, "no-such-env")
        assert "Cannot open env" in last_notice(studio) and studio.env.value == "point-mass"
        studio.close()
    finally:
        server.stop()


def test_fetch_push_template_builds_the_paper_target_in_the_ui(app):
    pytest.importorskip("mujoco")
    assert app.switch_env(None, "fetch-push")
    assert app.sketch.couplings.template.visible
    press(app.sketch.couplings.template)
    press(app.sketch.use_button)
    target = app.target
    assert target.name == "sketch" and target.env == "fetch-push" and target.samples.shape == (10_000, 4)
    gap = np.linalg.norm(target.samples[:, 2:] - target.samples[:, :2], axis=1)
    assert gap.min() >= 0.04 - 1e-9 and gap.max() <= 0.06 + 1e-9


def test_pusher_push_templates_offer_the_paper_target_and_the_guided_push(app):
    pytest.importorskip("mujoco")
    assert app.switch_env(None, "pusher-push")
    choice = app.sketch.couplings.template_choice
    assert choice.visible and tuple(choice.options) == ("paper's target", "guided (push leg)")
    sizes = {}
    for label in choice.options:
        choice.value = label
        press(app.sketch.couplings.template)
        press(app.sketch.use_button)
        sizes[label] = app.target.samples.shape
        tip, obj = app.target.samples[:, :2], app.target.samples[:, 3:]
        # Tip on the object away from C: only the approach's last point in the paper's target (one per imagined
        # episode), the whole push leg too in the guided one.
        pushing = (np.linalg.norm(tip - obj, axis=1) < 1e-9) & (np.linalg.norm(obj - [0.45, -0.05], axis=1) > 0.1)
        sizes[label + " pushing"] = int(pushing.sum())
    assert sizes["paper's target"] == (20_000, 5) and sizes["guided (push leg)"] == (28_000, 5)
    assert sizes["paper's target pushing"] == 200 and sizes["guided (push leg) pushing"] > 2000


def test_rendered_frames_of_the_focused_run_show_in_the_monitor(app):
    from PIL import Image

    run = fake_run(app.store, "running")
    app.monitor.poll()
    app.monitor.focus(run.run_id)
    app.monitor.poll()
    assert not app.monitor.frame.visible  # no frame written: point-mass runs have none
    Image.fromarray(np.full((48, 64, 3), 200, np.uint8)).save(run.frame_path())
    app.monitor.poll()
    assert app.monitor.frame.visible and app.monitor.frame.image.shape == (48, 64, 3)


@pytest.mark.parametrize("signal_name, delay", [("SIGINT", 0.0), ("SIGINT", 1.0), ("SIGTERM", 1.0)],
                         ids=["ctrl-c-while-starting", "ctrl-c-once-started", "sigterm"])
def test_serve_stops_cleanly_on_ctrl_c_or_sigterm(tmp_path, signal_name, delay):
    import signal
    import subprocess
    import sys
    import time

    code = ("from pathlib import Path; from smm_studio.studio import serve; "
            f"serve(port=0, runs_dir=Path({str(tmp_path / 'runs')!r}), targets_dir=Path({str(tmp_path / 't')!r}))")
    process = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                               text=True)
    try:
        deadline = time.monotonic() + 60
        for line in process.stdout:
            if "http://" in line or time.monotonic() > deadline:
                break
        # viser prints its URL before its constructor returns: no delay lands the signal in the start-up
        time.sleep(delay)
        process.send_signal(getattr(signal, signal_name))
        assert process.wait(timeout=30) == 0, process.stdout.read()[-2000:]
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()


def test_pusher_push_target_built_by_clicks_and_the_episode_builder(app):
    pytest.importorskip("mujoco")
    sk = app.sketch

    def add(group: str, tool: str, x: float, y: float, **controls) -> None:
        sk.stroke.value = "(none)"  # set up a new stroke rather than edit the last one
        sk.group.value = group
        sk.tool.value = tool
        for name, value in controls.items():
            getattr(sk, name).value = value
        click(app, x, y, z=5.0)

    assert app.switch_env(None, "pusher-push")
    add("tip", "blob", 0.821, -0.6, std=0.0)
    assert app.scene.offset.value == 0.0 or sk.spec.strokes[0].mean[2] == app.scene.offset.value
    add("object", "region", 0.45, -0.2, shape="box", size=(0.2, 0.15, 0.05), subtract=False)
    assert app.scene.offset.value == pytest.approx(-0.275, abs=0.01)  # the object's plane: the table top
    add("object", "region", 0.45, -0.05, shape="sphere", size=(0.17, 0.0, 0.0), subtract=True)
    add("object", "blob", 0.30, -0.05, std=0.02)
    assert [s.id for s in sk.spec.strokes] == ["b1", "r1", "r2", "b2"]
    c = sk.couplings
    c.starts["tip"].value, c.starts["object"].value = "b1", "r1"
    c.leg_to["tip"].value, c.leg_to["object"].value = "@object", "(stay)"
    c.leg_mode.value, c.leg_steps.value = "move", 50
    press(c.add_leg)
    c.leg_to["tip"].value, c.leg_to["object"].value = "@object", "b2"
    c.leg_mode.value = "dwell"
    press(c.add_leg)
    press(sk.use_button)
    target = app.target
    assert target.name == "sketch", app.notifications
    s = target.samples.reshape(-1, 100, 5)
    np.testing.assert_allclose(s[:, 0, :2], np.tile([0.821, -0.6], (len(s), 1)))  # every episode starts at A
    np.testing.assert_allclose(s[:, 49, :2], s[:, 49, 3:])  # the tip reaches the object
    np.testing.assert_allclose(s[:, 50:, :2], s[:, 50:, 3:])  # and they dwell together near C
    assert np.abs(s[:, 50:, 3:] - [0.30, -0.05]).max() < 0.15


def test_a_stroke_drawn_out_of_the_arms_reach_is_marked_and_warned_of(app):
    pytest.importorskip("mujoco")
    sk = app.sketch
    assert app.switch_env(None, "pusher-draw")
    sk.radius.value = 0.01
    for x, y in [(0.4, -0.7), (0.5, -0.6), (0.4, -0.5)]:  # in front of the shoulder at (0, -0.6, 0)
        click(app, x, y, z=5.0)
    assert "Out of reach" not in sk.status.content
    press(sk.new_curve)
    for x, y in [(0.85, -0.2), (0.85, 0.1)]:  # 0.93-1.1 m from the shoulder: past the arm's 0.821 m
        click(app, x, y, z=5.0)
    near, far = sk.spec.strokes
    assert "**Out of reach** (purple): " in sk.status.content and f"{far.id} (100% of it)" in sk.status.content
    assert "past it, which no policy can match" in sk.status.content  # the preview says what the notice says
    marked = sk.drawing._out_of_reach["tip"]
    assert marked.visible and 0 < len(marked.points) < len(sk.preview)
    press(sk.use_button)
    assert app.target.name == "sketch"  # used, with a warning that names the share and the stroke
    title, body = app.notifications[-1]
    assert title == "Part of the target is out of reach" and "farther than the arm's reach" in body
    assert f"{far.id} (100% of it)" in body and near.id not in body.split("strokes:")[1]
    assert "more than the 0.05 match radius past it, which no policy can match" in body  # 11-28 cm past
    assert "**Out of reach:**" in app.targets.info.content and "0.05 match radius" in app.targets.info.content
    for _ in range(3):  # the two clicks and the new curve: back to the reachable stroke alone, nothing marked
        press(sk.undo_button)
    assert sk.spec.strokes == [near] and sk.preview is not None
    assert not sk.drawing._out_of_reach["tip"].visible and "Out of reach" not in sk.status.content


@pytest.fixture
def context(tmp_path):
    """A StudioContext of a test's own: a panel is built on it alone, and cross-panel events are recorded."""
    from smm_studio.studio.context import StudioContext
    from smm_studio.studio.envview import env_view

    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    events = []
    ctx = StudioContext(server, RunStore(tmp_path / "runs"), tmp_path / "targets",
                        set_target=lambda target, spec: events.append(("set_target", target, spec)))
    ctx.view = env_view("point-mass")
    yield ctx, events
    server.stop()


def test_targets_panel_on_its_own_context_loads_and_draws(context):
    from smm_studio.studio.targets_panel import TargetsPanel

    ctx, events = context
    panel = TargetsPanel(ctx)
    panel.refresh()
    assert "spiral" in panel.scripted.options
    panel.scripted.value = "spiral"
    press(panel.load_scripted)
    ((kind, target, spec),) = events
    assert kind == "set_target" and target.name == "spiral" and spec is None
    ctx.target = target
    panel.draw()
    assert panel._root is not None and panel._root.name == "/target"
    press(panel.download)  # from Python there is no client to send the file to; a target exists: no notice
    assert not ctx.notifications


def test_runs_panel_and_monitor_talk_only_through_their_callbacks(context):
    from smm_studio.studio.monitor import MonitorPanel
    from smm_studio.studio.runs_panel import RunsPanel

    ctx, _ = context
    shown = []
    runs = RunsPanel(ctx, show_run=lambda run_id, on: shown.append((run_id, on)), focus_run=lambda run_id: None)
    listed = []
    monitor = MonitorPanel(ctx, on_list=listed.append, on_shown=runs.mark_shown)
    run = fake_run(ctx.store, "stopped")
    monitor.poll()
    assert [s.run_id for s in listed[-1]] == [run.run_id] and not runs.rows  # the monitor only reports
    runs.sync(listed[-1], monitor.shown)
    runs.rows[run.run_id].show.value = True
    assert shown == [(run.run_id, True)]  # the runs panel only asks
    monitor.set_shown(run.run_id, False)
    assert runs.rows[run.run_id].show.value is False


def test_couplings_json_applies_to_a_sketch_with_drawn_strokes(app):
    pytest.importorskip("mujoco")
    assert app.switch_env(None, "fetch-push")
    app.sketch.tool.value = "region"
    click(app, 1.3, 0.75)  # a box for the object group, its points stored as tuples
    couplings = app.sketch.couplings
    couplings.json.value = json.dumps([{"kind": "ring", "group": "gripper", "anchor": "object", "r_min": 0.04,
                                        "r_max": 0.06}])
    press(couplings.apply)
    assert not [n for n in app.notifications if n[0] == "Couplings not applied"], app.notifications
    (ring,) = app.sketch.spec.couplings
    assert (ring.group, ring.anchor, ring.r_max) == ("gripper", "object", 0.06)
    press(app.sketch.undo_button)  # one undo step
    assert not app.sketch.spec.couplings and len(app.sketch.spec.strokes) == 1


def test_sketch_panel_on_its_own_context_draws_and_hands_over_a_target(context):
    from smm_studio.studio.envview import env_view
    from smm_studio.studio.sketch_panel import SketchPanel

    ctx, events = context
    heights = []
    panel = SketchPanel(ctx, set_plane_height=heights.append)
    panel.reset(env_view("point-mass"))
    for x, y in [(0, 0), (10, 5), (20, 0)]:
        panel.on_scene_point(None, np.array([x, y, 0.0]), np.array([x, y, 50.0]), DOWN)
    assert len(panel.spec.strokes[0].points) == 3 and panel.preview.shape == (4000, 2)
    press(panel.use_button)
    ((kind, target, spec),) = events
    assert kind == "set_target" and target.name == "sketch" and spec is None
    assert not heights  # point-mass has one group: the plane never moves
