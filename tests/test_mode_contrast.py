"""benchmarks/mode_contrast.py: the per-mode metrics on hand-built policies, and the script end to end (smoke)."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from mode_contrast import mode_metrics  # noqa: E402

from smm_studio.targets import load_target  # noqa: E402


@pytest.fixture(scope="module")
def target():
    return load_target("two-modes", env="point-mass").samples


def test_scripted_two_mode_targets_follow_the_spec(target):
    minor = target[:, 0] < 0
    assert minor.mean() == pytest.approx(0.2)
    np.testing.assert_allclose(target[minor].mean(0), [-6, 0], atol=0.05)
    np.testing.assert_allclose(target[~minor].mean(0), [6, 0], atol=0.05)
    np.testing.assert_allclose(target[~minor].std(0), [0.5, 0.5], atol=0.03)
    far = load_target("two-modes-far", env="point-mass")
    assert far.horizon == 120
    np.testing.assert_allclose(far.samples[far.samples[:, 0] < 0].mean(0), [-24, 0], atol=0.05)


def test_a_policy_on_the_major_mode_only_has_no_minor_recall_or_share(target):
    policy = np.random.default_rng(0).normal(scale=0.5, size=(3000, 2)) + [6, 0]
    m = mode_metrics(target, policy)
    assert m["major_recall"] > 0.97 and m["major_share"] > 0.97
    assert m["minor_recall"] == 0 and m["minor_share"] == 0
    assert m["precision"] > 0.97 and m["recall"] == pytest.approx(0.8 * m["major_recall"], abs=0.01)


def test_a_policy_split_like_the_target_covers_both_modes(target):
    rng = np.random.default_rng(1)
    policy = np.concatenate([rng.normal(scale=0.5, size=(2400, 2)) + [6, 0],
                             rng.normal(scale=0.5, size=(600, 2)) + [-6, 0]])
    m = mode_metrics(target, policy)
    assert m["minor_recall"] > 0.95 and m["minor_share"] == pytest.approx(0.2, abs=0.02)


@pytest.mark.slow
def test_smoke_run_prints_the_json_table(tmp_path):
    out = subprocess.run([sys.executable, "benchmarks/mode_contrast.py", "--smoke", "--json", "--divergences", "rkl",
                          "fkl", "--figure", str(tmp_path / "fig.png")],
                         cwd=Path(__file__).resolve().parents[1], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout.strip().splitlines()[-1])
    assert set(data) == {"rkl", "fkl", "two-modes-far"}
    for entry in (data["rkl"], data["fkl"], data["two-modes-far"]["fkl"]):
        assert 0 <= entry["minor_recall"] <= 1 and 0 <= entry["minor_share"] <= 1 and len(entry["seeds"]) == 1
    assert (tmp_path / "fig.png").stat().st_size > 10_000
