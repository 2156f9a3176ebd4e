"""Each performance benchmark runs with --smoke (tiny sizes, seconds) and prints its figures. The figures themselves
are measured on an idle machine and kept under docs/results/ (benchmarks/record.py); CI only checks that the scripts
work."""

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

BENCHMARKS = Path(__file__).resolve().parent.parent / "benchmarks"
HAVE_SB3 = importlib.util.find_spec("stable_baselines3") is not None
CHROMIUM = Path("/usr/bin/chromium")


def run_smoke(script: str, *extra: str) -> tuple[str, dict]:
    proc = subprocess.run([sys.executable, str(BENCHMARKS / script), "--smoke", "--json", *extra],
                          capture_output=True, text=True, timeout=240, cwd=BENCHMARKS.parent)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    lines = proc.stdout.strip().splitlines()
    return proc.stdout, json.loads(lines[-1])


@pytest.mark.slow
def test_sac_throughput_smoke():
    out, figures = run_smoke("sac_throughput.py")
    for setting in ("64x4", "256x2"):
        assert figures[f"ours_{setting}"] > 0 and figures[f"ours_update_{setting}"] > 0
        assert figures[f"ours_trainer_{setting}"] > 0  # with the f-MAX reward pass
        assert figures.get(f"ours_torch_{setting}", 0) > 0 or "C++ kernels not built" in out
        assert 0 < figures[f"flop_fraction_{setting}"] and 0 < figures[f"phase_flop_fraction_{setting}"]
        if HAVE_SB3:
            assert figures[f"sb3_{setting}"] > 0
        else:
            assert f"sb3_{setting}" not in figures and "stable-baselines3 not installed" in out
    assert "updates/s" in out


def test_rollout_throughput_smoke():
    out, figures = run_smoke("rollout_throughput.py", "--envs", "point-mass", "pusher-draw")
    for env in ("point-mass", "pusher-draw"):
        assert figures[f"raw_{env}"] > 0 and figures[f"collect_{env}"] > 0
    assert "collect/raw" in out


def test_scripted_push_smoke():
    out, figures = run_smoke("scripted_push.py")
    assert figures["episodes"] == 4 and 0 <= figures["push_success"] <= 1
    assert figures["by_start"]["dx < 0"]["episodes"] + figures["by_start"]["dx >= 0"]["episodes"] == 4
    assert "within 0.1 m of the goal" in out


def test_scripted_push_needs_the_fork_inside_the_object():
    """The object is nearly massless against its joints' damping: the fork held 5 cm inside it pushes it from the
    corner the learned policies miss and from the far side to the goal; merely touching it barely moves it."""
    sys.path.insert(0, str(BENCHMARKS))
    from scripted_push import GOAL, scripted_rollouts

    starts = GOAL + np.array([[0.15, -0.25], [-0.15, -0.25]])
    pushing = scripted_rollouts(2, 0, depth=0.05, object_starts=starts)
    assert (np.linalg.norm(pushing[:, -1, 3:5] - GOAL, axis=1) < 0.1).all()
    touching = scripted_rollouts(2, 0, depth=0.0, object_starts=starts)
    assert (np.linalg.norm(touching[:, -1, 3:5] - touching[:, 0, 3:5], axis=1) < 0.1).all()


@pytest.mark.slow
def test_disc_update_smoke():
    out, figures = run_smoke("disc_update.py")
    assert figures["updates_per_s_point-mass_paper"] > 0 and figures["reward_rows_per_s_pusher-draw"] > 0
    assert figures["flop_fraction_pusher-draw_fast"] > 0 and figures["reward_flop_fraction_point-mass"] > 0
    assert "updates/s" in out and "rows/s" in out and "FLOP bound" in out


@pytest.mark.slow
def test_time_to_match_smoke():
    out, figures = run_smoke("time_to_match.py", "--targets", "infinity")
    (run,) = figures["runs"]
    assert run["target"] == "infinity" and run["env_steps"] >= 1200 and run["wall_s"] > 0
    assert 0 <= run["precision"] <= 1 and 0 <= run["recall"] <= 1
    assert "median time to precision and recall" in out


@pytest.mark.slow
def test_iteration_profile_smoke():
    """Every part of a run is timed, on both threads: the parts add up to the run's CPU."""
    out, figures = run_smoke("iteration_profile.py", "--envs", "point-mass")
    (run,) = figures["runs"]
    assert run["env"] == "point-mass" and run["parallel_discriminator"] and run["env_steps"] >= 2000
    parts = run["parts_cpu_s"]
    assert parts["disc_update"] > 0 and parts["sac_update"] > 0 and parts["eval_rollouts"] > 0
    assert sum(parts.values()) == pytest.approx(run["cpu_s"], rel=0.01)
    assert run["cpu_s"] > run["main_thread_cpu_s"]  # the discriminator's thread did some of it
    assert "disc_wait" in out


@pytest.mark.parametrize("script,option", [("iteration_profile.py", "--variant"), ("time_to_match.py", "--set")])
@pytest.mark.parametrize("setting,message", [("no_such_field=1", "unknown config field"),
                                             ("lr=fast", "lr must be a number"), ("lr", "KEY=VALUE")])
def test_a_bad_setting_is_refused_before_any_run(script, option, setting, message):
    proc = subprocess.run([sys.executable, str(BENCHMARKS / script), option, setting], capture_output=True,
                          text=True, timeout=120, cwd=BENCHMARKS.parent)
    assert proc.returncode == 2 and message in proc.stderr and option in proc.stderr, proc.stderr


@pytest.mark.slow
def test_studio_run_list_smoke():
    out, figures = run_smoke("studio_run_list.py")
    assert figures["runs"] == 50 and figures["ticks"] == 3
    assert 0 < figures["tick_median_ms"] <= figures["tick_max_ms"]
    assert figures["uncached_summaries_median_ms"] > 0 and "run-list tick" in out


@pytest.mark.slow
def test_match_quality_smoke():
    out, figures = run_smoke("match_quality.py", "--tasks", "pusher-push-guided", "fetch-push", "--draws", "2")
    push, fetch = figures["runs"]
    assert push["target"] == "pusher-push-guided" and push["env_steps"] >= 800 and len(push["curve"]) >= 2
    assert 0 <= push["eval"]["push_success_8cm"] <= push["eval"]["push_success"] <= 1
    assert all("push_success" in row for row in push["curve"]) and "block_in_box" in fetch["curve"][-1]
    assert 0 <= fetch["eval"]["box_cells_visited"] <= 1
    assert [draw["seed"] for draw in fetch["eval"]["per_draw"]] == [12345, 12346]  # eval's default seed, then the next
    in_box = [draw["block_in_box"] for draw in fetch["eval"]["per_draw"]]
    assert fetch["eval"]["block_in_box"] == pytest.approx(np.mean(in_box))
    assert "| pusher-push-guided, seed 0, 800 env steps |" in out and "the mean of 2 draws" in out


@pytest.mark.slow
def test_user_drawings_smoke():
    pytest.importorskip("mujoco")
    out, figures = run_smoke("user_drawings.py", "--envs", "point-mass", "pusher-draw", "--drawings", "pm-letter-t",
                             "pd-circle-flat")
    letter, circle = figures["runs"]
    assert (letter["drawing"], circle["drawing"]) == ("pm-letter-t", "pd-circle-flat") and circle["env_steps"] >= 800
    assert 0 <= letter["eval"]["mass_tv_floor"] <= 1 and 0 <= letter["eval"]["mass_tv"] <= 1
    assert letter["eval"]["stroke_weights"] == {"bar": 0.5, "stem": 0.5}  # two strokes of equal weight
    assert set(letter["eval"]["stroke_shares"]) == {"bar", "stem"} and len(circle["curve"]) >= 2
    assert "| pm-letter-t | point-mass | 0, 800 env steps | 800 |" in out and "mass TV (floor)" in out


def test_mujoco_env_steps_smoke():
    proc = subprocess.run([sys.executable, str(BENCHMARKS / "mujoco_env_steps.py"), "--smoke"], capture_output=True,
                          text=True, timeout=240, cwd=BENCHMARKS.parent)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    header, *rows, shipped = proc.stdout.strip().splitlines()
    assert "2 threads steps/s" in header and "as shipped" in shipped and shipped.endswith("x")
    assert [row.split()[0] for row in rows] == ["pusher-draw", "pusher-push", "fetch-push"]
    assert all(float(value) > 0 for row in rows for value in row.split()[1:])


@pytest.mark.slow
def test_sweep_scaling_smoke():
    pytest.importorskip("ray")
    out, figures = run_smoke("sweep_scaling.py")
    assert figures["env_steps_per_trial"] == 2880 and len(figures["rates_together"]) == 2
    assert figures["rate_alone"] > 0 and figures["scaling"] > 0 and figures["plain_start_s"] > 0
    assert len(figures["overhead_s"]) == 3 and "Ray overhead per trial" in out


@pytest.mark.slow
@pytest.mark.browser
@pytest.mark.skipif(not CHROMIUM.exists(), reason="needs Debian chromium at /usr/bin/chromium")
def test_studio_overlay_rate_smoke():
    out, figures = run_smoke("studio_overlay_rate.py")
    assert figures["trainer_state"] == "running" and figures["points"] == 20_000
    assert figures["server_hz"] > 0 and figures["browser_hz"] > 0  # clouds reached the page
    assert "cloud frames/s received" in out


@pytest.mark.slow
@pytest.mark.browser
@pytest.mark.skipif(not CHROMIUM.exists(), reason="needs Debian chromium at /usr/bin/chromium")
def test_studio_click_latency_smoke():
    out, figures = run_smoke("studio_click_latency.py")
    assert figures["clicks"] == 3 and figures["trainer_state"] == "running"
    assert 0 < figures["median_ms"] <= figures["p95_ms"] and figures["frames_per_s"] > 0
    assert "click-to-feedback latency over 3 clicks" in out


@pytest.mark.parametrize("script, bad", [("studio_click_latency.py", ["--clicks", "0"]),
                                         ("studio_overlay_rate.py", ["--seconds", "0"])])
def test_studio_benchmarks_refuse_bad_sizes(script, bad):
    proc = subprocess.run([sys.executable, str(BENCHMARKS / script), *bad], capture_output=True, text=True,
                          timeout=60, cwd=BENCHMARKS.parent)
    assert proc.returncode == 2 and bad[0] in proc.stderr


@pytest.mark.slow
def test_policy_mixture_of_one_is_the_runs_last_evaluation_and_more_members_draw_from_older_ones(tmp_path):
    """K=1 is the last evaluation's own states (subsampled to their own size: a permutation), so its figures are
    the metrics row's; K=2 mixes in the evaluation before at the same sample size."""
    from smm_studio.fmax.presets import preset_config
    from smm_studio.fmax.trainer import Trainer
    from smm_studio.runs import RunStore
    from smm_studio.runs.store import create_run
    from smm_studio.targets import Target

    samples = np.random.default_rng(0).normal((6.0, 0.0), 0.7, size=(2000, 2))
    target = Target(samples=samples, feature_names=("x", "y"), env="point-mass", horizon=40, name="blob")
    config = preset_config("fast", "point-mass", horizon=40, target_name="blob", env_steps=2880, num_envs=8,
                           steps_per_iter=480, warmup_steps=960, eval_every_steps=960, initial_disc_updates=20,
                           eval_episodes=16, checkpoint_every_s=1e9, snapshot_every_evals=1)
    run = create_run(RunStore(tmp_path), config.to_json(), target)
    Trainer(run).train()
    proc = subprocess.run([sys.executable, str(BENCHMARKS / "policy_mixture.py"), str(run.path), "--mixtures", "1",
                           "2", "9", "--json"], capture_output=True, text=True, timeout=120, cwd=BENCHMARKS.parent)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    rows = json.loads(proc.stdout.strip().splitlines()[-1])["rows"]
    assert [r["mixture"] for r in rows] == [1, 2]  # 3 evaluations kept: a mixture of 9 is skipped
    last = run.metrics()[-1]
    for key in ("precision", "recall", "mass_tv", "mass_tv_floor"):
        assert rows[0][key] == pytest.approx(last[key])
    assert rows[1]["states"] == rows[0]["states"] == 16 * 40 and rows[1]["first_member_env_steps"] == 1920
    assert rows[1]["mass_tv_floor"] == pytest.approx(last["mass_tv_floor"]) and rows[1]["mass_tv"] != last["mass_tv"]
    assert "| 2 (2k-3k) |" in proc.stdout  # the members' env steps, first to last


def test_policy_mixture_refuses_a_folder_that_is_no_run(tmp_path):
    proc = subprocess.run([sys.executable, str(BENCHMARKS / "policy_mixture.py"), str(tmp_path)],
                          capture_output=True, text=True, timeout=60, cwd=BENCHMARKS.parent)
    assert proc.returncode == 2 and "not a run folder" in proc.stderr
