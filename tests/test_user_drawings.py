"""benchmarks/user_drawings.py's suite: as broad as issue 39 asks, every drawing a valid target within reach, and
`--export-targets` writes them as target files with their stroke labels."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from smm_studio.targets import load_target_file

BENCHMARKS = Path(__file__).resolve().parent.parent / "benchmarks"
sys.path.insert(0, str(BENCHMARKS))
from user_drawings import DRAWINGS, drawing_target  # noqa: E402


def test_the_suite_is_as_broad_as_the_issue_asks():
    count = {env: sum(d.env == env for d in DRAWINGS) for env in ("point-mass", "pusher-draw", "pusher-push",
                                                                   "fetch-push")}
    assert count["point-mass"] >= 6 and count["pusher-draw"] >= 8
    assert count["pusher-push"] >= 2 and count["fetch-push"] >= 2
    kinds = {d.kind for d in DRAWINGS if d.env == "point-mass"}
    assert {"open curve", "closed curve", "glyph", "region", "ring", "blobs"} <= kinds
    assert {"open curve", "closed curve", "region"} <= {d.kind for d in DRAWINGS if d.env == "pusher-draw"}
    assert len({d.name for d in DRAWINGS}) == len(DRAWINGS)


@pytest.mark.parametrize("drawing", DRAWINGS, ids=[d.name for d in DRAWINGS])
def test_every_drawing_is_a_target_within_reach(drawing):
    target = drawing_target(drawing)
    assert target.env == drawing.env and target.sketch is not None
    assert not target.reach().worth_a_warning(), target.reach().message()
    if drawing.env in ("point-mass", "pusher-draw"):  # one feature group, no couplings: labelled by stroke
        assert target.stroke_labels is not None and len(target.stroke_labels) == len(target.samples)


def test_drawings_of_weighted_strokes_keep_their_weights():
    weights = {d.name: drawing_target(d).stroke_weights() for d in DRAWINGS if d.name in ("pm-blobs-75-25",
                                                                                          "pm-three-blobs")}
    np.testing.assert_allclose(weights["pm-blobs-75-25"], [0.75, 0.25])
    np.testing.assert_allclose(weights["pm-three-blobs"], [0.5, 0.3, 0.2])


def test_export_targets_writes_loadable_labelled_files(tmp_path):
    proc = subprocess.run([sys.executable, str(BENCHMARKS / "user_drawings.py"), "--export-targets", str(tmp_path),
                           "--envs", "point-mass"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    names = sorted(d.name for d in DRAWINGS if d.env == "point-mass")
    assert sorted(p.stem for p in tmp_path.glob("*.npz")) == names
    letter = load_target_file(tmp_path / "pm-letter-t.npz")
    assert letter.stroke_names == ("bar", "stem")
    np.testing.assert_array_equal(letter.samples, drawing_target(next(d for d in DRAWINGS
                                                                      if d.name == "pm-letter-t")).samples)


@pytest.mark.parametrize("args, message", [(["--set", "grad_pen_per_radius"], "KEY=VALUE"),
                                           (["--set", "lr=fast"], "--set: lr must be a number"),
                                           (["--env-steps", "0"], "--env-steps must be >= 1"),
                                           (["--minutes", "2", "--env-steps", "1000"], "not allowed with")])
def test_bad_budgets_and_settings_are_refused_with_exit_2(args, message):
    proc = subprocess.run([sys.executable, str(BENCHMARKS / "user_drawings.py"), *args, "--list"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and message in proc.stderr, proc.stderr


def test_settings_and_an_env_step_budget_reach_the_runs(tmp_path):
    from user_drawings import BY_NAME, train_and_evaluate

    result = train_and_evaluate(BY_NAME["pm-letter-t"], 0, None, str(tmp_path), smoke=False,
                                settings={"grad_pen_per_radius": True, "warmup_steps": 200, "steps_per_iter": 200,
                                          "eval_every_steps": 400, "eval_episodes": 4, "horizon": 20,
                                          "checkpoint_every_s": 1e9},
                                env_steps=800)
    (run,) = tmp_path.iterdir()
    config = json.loads((run / "config.json").read_text())
    assert config["grad_pen_per_radius"] is True and config["env_steps"] == 800 and config["minutes"] is None
    assert result["budget"] == "800 env steps" and result["settings"]["grad_pen_per_radius"] is True
