import io
import pickle
import subprocess
import sys

import numpy as np
import pytest

from smm_studio import UserError
from smm_studio.targets import (
    MAX_FILE_BYTES,
    MAX_SAMPLES,
    Target,
    load_target,
    load_target_file,
    make_scripted,
    reach_report,
    scripted_targets,
    target_from_bytes,
)


def npz_bytes(**arrays) -> bytes:
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    return buffer.getvalue()


def npy_bytes(array) -> bytes:
    buffer = io.BytesIO()
    np.save(buffer, array)
    return buffer.getvalue()


PUSHER_PUSH = ("tip_x", "tip_y", "tip_z", "object_x", "object_y")
GOOD = dict(samples=np.random.default_rng(0).normal(size=(100, 2)), feature_names=np.array(["x", "y"]),
            env=np.array("point-mass"))


def test_paper_generators_have_the_paper_sizes_and_shapes():
    infinity = make_scripted("infinity")
    assert infinity.samples.shape == (4000, 2) and infinity.horizon == 120
    assert np.abs(infinity.samples[:, 0]).max() == pytest.approx(12 * np.sqrt(2), abs=1.5)
    spiral = make_scripted("spiral")
    assert spiral.samples.shape == (16000, 2) and spiral.horizon == 480
    assert np.linalg.norm(spiral.samples, axis=1).max() == pytest.approx(16, abs=1.5)


def test_guided_pusher_push_pushes_between_approach_and_dwell():
    paper = make_scripted("pusher-push", seed=3).samples.reshape(200, 100, 5)
    guided = make_scripted("pusher-push-guided", seed=3).samples.reshape(200, 140, 5)
    goal = np.array([0.45, -0.05])
    np.testing.assert_allclose(guided[:, :50], paper[:, :50])  # the same approach leg from the same object starts
    push = guided[:, 50:90]
    np.testing.assert_allclose(push[..., :2], push[..., 3:])  # tip and object move together
    np.testing.assert_allclose(push[..., 2], -0.275)
    distance = np.linalg.norm(push[..., 3:] - goal, axis=2)
    assert (np.diff(distance, axis=1) < 0).all() and np.allclose(distance[:, -1], 0)  # straight to the goal
    dwell = guided[:, 90:]
    np.testing.assert_allclose(dwell[..., :2], dwell[..., 3:])
    assert np.abs(dwell[..., 3:] - goal).max() < 0.12


def test_generators_are_seeded():
    np.testing.assert_array_equal(make_scripted("infinity", seed=3).samples, make_scripted("infinity", seed=3).samples)
    assert not np.array_equal(make_scripted("infinity", seed=3).samples, make_scripted("infinity", seed=4).samples)


def test_all_five_paper_targets_are_listed():
    assert {"infinity", "spiral", "pusher-sin-trace", "pusher-push", "fetch-box"} <= set(scripted_targets())


def test_save_and_load_round_trip(tmp_path):
    target = make_scripted("spiral", n=500, seed=1)
    target.sketch = '{"strokes": []}'
    path = target.save(tmp_path / "s.npz")
    loaded = load_target(str(path))
    np.testing.assert_array_equal(loaded.samples, target.samples)
    assert (loaded.env, loaded.horizon, loaded.feature_names, loaded.sketch) == (
        "point-mass", 480, ("x", "y"), '{"strokes": []}')


def test_stroke_labels_survive_save_and_load_without_pickle(tmp_path):
    labels = np.r_[np.zeros(75, int), np.ones(25, int)]
    target = Target(GOOD["samples"], ("x", "y"), "point-mass", 120, stroke_names=("major", "minor"),
                    stroke_labels=labels)
    np.testing.assert_array_equal(target.stroke_weights(), [0.75, 0.25])
    path = target.save(tmp_path / "t.npz")
    with np.load(path, allow_pickle=False) as arrays:  # plain arrays: strings and integers
        assert arrays["stroke_names"].dtype.kind == "U" and arrays["stroke_labels"].dtype.kind == "i"
    loaded = load_target(str(path))
    assert loaded.stroke_names == ("major", "minor")
    np.testing.assert_array_equal(loaded.stroke_labels, labels)
    unlabelled = load_target(str(Target(GOOD["samples"], ("x", "y"), "point-mass", 120).save(tmp_path / "u.npz")))
    assert unlabelled.stroke_names is None and unlabelled.stroke_labels is None and unlabelled.stroke_weights() is None


def pusher_draw_target(points, **extra) -> Target:
    return Target(np.asarray(points, float), ("tip_x", "tip_y", "tip_z"), "pusher-draw", 500, **extra)


def test_reach_counts_the_samples_each_limit_puts_out_of_reach():
    shoulder = np.array([0.0, -0.6, 0.0])
    inside = shoulder + [[0.5, 0.0, 0.0], [0.821, 0.0, 0.0], [0.0, 0.3, 0.5]]  # the tip's start: fully extended
    beyond = shoulder + [[0.85, 0.0, 0.0], [0.0, 0.5, -0.7]]  # within the env's bounds, past the arm's reach
    report = pusher_draw_target(np.repeat(np.r_[inside, beyond], 2, axis=0)).reach()  # 10 samples: the minimum
    np.testing.assert_array_equal(report.out, [False] * 6 + [True] * 4)
    assert report.share == pytest.approx(0.4) and report.worth_a_warning()
    assert report.message() == ("40% of the target lies out of pusher-draw's reach: 40% farther than the arm's "
                                "reach (0.821 m from the shoulder at (0.0, -0.6, 0.0))")
    push = Target(np.array([[0.5, -0.6, -0.2, 0.45, -0.05], [0.5, -0.6, -0.4, 0.45, -0.05],
                            [0.5, -0.6, -0.2, 0.9, -0.05]] * 4), PUSHER_PUSH, "pusher-push", 200).reach()
    assert [round(share, 3) for _, share in push.limits] == [0.333, 0.333]  # through the table; the object too far
    assert "below the table top" in push.message() and "cannot push the object" in push.message()
    fetch = make_scripted("fetch-box")
    off_table = fetch.samples + [0.0, 1.0, 0.0, 1.0]
    assert fetch.reach().share == 0.0
    assert reach_report(off_table, "fetch-push").share == 1.0


def test_reach_measures_how_far_past_each_limit_a_sample_lies():
    shoulder = np.array([0.0, -0.6, 0.0])
    report = pusher_draw_target(np.repeat(shoulder + [[0.5, 0, 0], [0.85, 0, 0], [0.0, 0.0, 0.95]], 4, 0)).reach()
    np.testing.assert_allclose(report.excess[::4], [0.0, 0.85 - 0.822, 0.95 - 0.822], atol=1e-9)
    assert report.past_radius(0.05) == pytest.approx(1 / 3) and report.past_radius(0.2) == 0.0
    assert report.match_note(0.05) == "33% more than the 0.05 match radius past it, which no policy can match"
    # A box limit: the distance to the box, the excess of each column beyond its bound combined
    tips = np.repeat([[0.5, -0.6, -0.2], [0.5, -0.6, -0.355]], 5, 0)  # above, and 3 cm below, the table top (-0.325)
    below = Target(np.c_[tips, np.tile([0.45, -0.05], (10, 1))], PUSHER_PUSH, "pusher-push", 200).reach()
    np.testing.assert_allclose(below.excess, [0.0] * 5 + [0.03] * 5, atol=1e-9)


def test_the_paper_sin_trace_lies_partly_out_of_the_arms_reach_but_within_the_match_radius_of_it():
    # Radius up to 0.8 around the shoulder's axis and |z| up to 0.3: up to 0.854 from the shoulder.
    report = make_scripted("pusher-sin-trace").reach()
    assert 0.10 < report.share < 0.16 and report.worth_a_warning()
    assert report.past_radius(0.05) == 0.0 and report.match_note(0.05).startswith("all of it within the 0.05")
    assert not make_scripted("pusher-push").reach().worth_a_warning()  # ~1% at object centres just past reach


def test_reach_names_the_strokes_out_of_reach_and_refuses_a_target_wholly_there():
    near, far = np.tile([0.5, -0.6, 0.0], (60, 1)), np.tile([0.85, -0.6, 0.0], (40, 1))
    labels = np.r_[np.zeros(60, int), np.ones(40, int)]
    report = pusher_draw_target(np.r_[near, far], stroke_names=("c1", "c2"), stroke_labels=labels).reach()
    assert report.strokes == (("c2", 1.0),)
    assert report.message().endswith("; strokes: c2 (100% of it)")
    with pytest.raises(UserError, match=r"whole target lies out of env pusher-draw's reach \(100% farther than the arm's"):
        pusher_draw_target(far)


def test_save_is_atomic_and_keeps_the_old_file_on_failure(tmp_path, monkeypatch):
    path = make_scripted("infinity", n=100).save(tmp_path / "t.npz")
    before = path.read_bytes()
    import smm_studio.targets as targets_module

    def boom(*_a, **_k):
        raise OSError("disk full")

    monkeypatch.setattr(targets_module.os, "replace", boom)
    with pytest.raises(OSError):
        make_scripted("infinity", n=200).save(path)
    assert path.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["t.npz"]  # no temp file left behind


class Evil:
    def __reduce__(self):
        return (print, ("pwned",))


BAD_FILES = {
    "nan": (npz_bytes(**{**GOOD, "samples": np.full((100, 2), np.nan)}), "NaN or inf"),
    "inf": (npz_bytes(**{**GOOD, "samples": np.r_[GOOD["samples"], [[np.inf, 0]]]}), "NaN or inf"),
    "empty": (npz_bytes(**{**GOOD, "samples": np.zeros((0, 2))}), "0 samples"),
    "one-d": (npz_bytes(**{**GOOD, "samples": np.zeros(100)}), "2-D"),
    "three-d": (npz_bytes(**{**GOOD, "samples": np.zeros((10, 10, 2))}), "2-D"),
    "wrong columns": (npz_bytes(**{**GOOD, "samples": np.zeros((100, 3))}), "3 columns"),
    "strings": (npz_bytes(**{**GOOD, "samples": np.array([["a", "b"]] * 20)}), "numbers"),
    "object array": (npz_bytes(**{**GOOD, "samples": np.array([[Evil(), 1]] * 20, dtype=object)}), "pickled"),
    "no samples": (npz_bytes(env=np.array("point-mass")), "no 'samples'"),
    "no env": (npz_bytes(samples=GOOD["samples"]), "which env"),
    "unknown env": (npz_bytes(**{**GOOD, "env": np.array("mars-rover")}), "unknown env"),
    "wrong names": (npz_bytes(**{**GOOD, "feature_names": np.array(["a", "b"])}), "do not match"),
    "far away": (npz_bytes(**{**GOOD, "samples": np.full((100, 2), 1e30)}), "reachable bounds"),
    "too many": (npz_bytes(**{**GOOD, "samples": np.zeros((MAX_SAMPLES + 1, 2))}), "limit"),
    "too few": (npz_bytes(**{**GOOD, "samples": np.zeros((3, 2))}), "at least"),
    "bad horizon": (npz_bytes(**GOOD, horizon=np.array(0)), "horizon"),
    "float horizon": (npz_bytes(**GOOD, horizon=np.array(1.5)), "horizon"),
    "random bytes": (np.random.default_rng(0).bytes(1000), "not a valid .npz"),
    "zero bytes": (b"", "empty"),
    "plain text": (b"x,y\n1,2\n3,4\n", "not a valid .npz"),
    "pickle": (pickle.dumps({"samples": [[1, 2]]}), "not a valid .npz"),
    "npy not npz": (npy_bytes(np.zeros((100, 2))), "single .npy"),
    "labels without names": (npz_bytes(**GOOD, stroke_labels=np.zeros(100, int)), "only one of them"),
    "names without labels": (npz_bytes(**GOOD, stroke_names=np.array(["a"])), "only one of them"),
    "short labels": (npz_bytes(**GOOD, stroke_names=np.array(["a"]), stroke_labels=np.zeros(99, int)),
                     "100 integers"),
    "float labels": (npz_bytes(**GOOD, stroke_names=np.array(["a"]), stroke_labels=np.zeros(100)), "100 integers"),
    "label past the names": (npz_bytes(**GOOD, stroke_names=np.array(["a", "b"]),
                                       stroke_labels=np.r_[np.zeros(99, int), 2]), "index its 2 stroke names"),
    "numeric names": (npz_bytes(**GOOD, stroke_names=np.array([1, 2]), stroke_labels=np.zeros(100, int)),
                      "string array"),
}


@pytest.mark.parametrize("case", list(BAD_FILES))
def test_bad_target_files_are_refused_with_a_named_problem(case):
    data, message = BAD_FILES[case]
    with pytest.raises(UserError, match=message):
        target_from_bytes(data, name=case)


def test_oversized_upload_is_refused_before_parsing():
    with pytest.raises(UserError, match="MiB"):
        target_from_bytes(b"\0" * (MAX_FILE_BYTES + 1), name="big")


def test_missing_path_and_unknown_name(tmp_path):
    with pytest.raises(UserError, match="does not exist"):
        load_target_file(tmp_path / "nope.npz")
    with pytest.raises(UserError, match="neither a scripted target"):
        load_target("no-such-target")


def test_scripted_target_for_the_wrong_env_is_refused():
    with pytest.raises(UserError, match="is for env 'point-mass'"):
        load_target("infinity", env="pusher-draw")


@pytest.mark.parametrize("n", [0, -5, MAX_SAMPLES + 1])
def test_bad_sample_counts_are_refused(n):
    with pytest.raises(UserError, match="sample count"):
        make_scripted("infinity", n=n)


def test_target_constructor_validates():
    with pytest.raises(UserError, match="NaN"):
        Target(samples=np.full((20, 2), np.nan), feature_names=("x", "y"), env="point-mass", horizon=120)


def test_cli_targets_make_and_list(tmp_path):
    out = tmp_path / "inf.npz"
    run = subprocess.run([sys.executable, "-m", "smm_studio", "targets", "make", "infinity", "--out", str(out),
                          "--n", "500", "--seed", "2"], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    assert load_target_file(out).samples.shape == (500, 2)
    listing = subprocess.run([sys.executable, "-m", "smm_studio", "targets", "list"], capture_output=True, text=True)
    assert "spiral" in listing.stdout and "fetch-box" in listing.stdout
