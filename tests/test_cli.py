"""The CLI's happy path end to end: train a tiny run, evaluate it, read what eval wrote."""

import json
import subprocess
import sys

import numpy as np
import pytest

from smm_studio.metrics import match_score

TINY = ["--set", "warmup_steps=960", "--set", "eval_every_steps=960", "--set", "initial_disc_updates=5",
        "--set", "num_envs=8", "--set", "steps_per_iter=480", "--set", "sac_updates_per_iter=10"]


@pytest.mark.slow
def test_train_then_eval_writes_states_metrics_and_plot(tmp_path, smm):
    run_dir = tmp_path / "run"
    smm("train", "--env", "point-mass", "--target", "infinity", "--divergence", "js", "--seed", "1",
        "--env-steps", "2880", "--run-dir", run_dir, "--no-progress", *TINY)
    rows = [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]
    assert rows[-1]["env_steps"] >= 2880
    config = json.loads((run_dir / "config.json").read_text())
    assert (config["divergence"], config["seed"], config["horizon"], config["num_envs"]) == ("js", 1, 120, 8)

    result = smm("eval", run_dir, "--episodes", "7", "--json")
    metrics = json.loads(result.stdout.strip().splitlines()[-1])
    assert {"precision", "recall", "chamfer", "kl_policy_target", "kl_target_policy"} <= set(metrics)
    assert metrics["deterministic"] is False
    with np.load(run_dir / "eval" / "states.npz", allow_pickle=False) as states:
        assert states["features"].shape == (7 * 120, 2)
    assert (run_dir / "eval" / "marginal.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

    deterministic = json.loads(smm("eval", run_dir, "--episodes", "3", "--deterministic", "--radius", "2.5",
                                   "--json").stdout)
    assert deterministic["deterministic"] is True and deterministic["episodes"] == 3
    assert deterministic["radius"] == 2.5 and metrics["radius"] == 1.0
    again = json.loads(smm("eval", run_dir, "--episodes", "3", "--deterministic", "--radius", "2.5", "--json").stdout)
    assert again == deterministic  # same default seed, same rollouts

    # --draws: independent draws at seeds SEED, SEED + 1, ...; each metric is their mean.
    drawn = json.loads(smm("eval", run_dir, "--episodes", "3", "--draws", "3", "--seed", "5", "--json").stdout)
    with np.load(run_dir / "eval" / "states.npz", allow_pickle=False) as states:
        assert states["features"].shape == (3 * 3 * 120, 2)
    singles = [json.loads(smm("eval", run_dir, "--episodes", "3", "--seed", str(seed), "--json").stdout)
               for seed in (5, 6, 7)]
    assert drawn["draws"] == 3 and [d.pop("seed") for d in drawn["per_draw"]] == [5, 6, 7]
    assert drawn["per_draw"] == [{k: v for k, v in single.items() if k != "policy"} for single in singles]
    assert len({single["chamfer"] for single in singles}) == 3  # the draws differ
    for key in ("precision", "recall", "chamfer", "kl_policy_target", "kl_target_policy"):
        assert drawn[key] == pytest.approx(np.mean([single[key] for single in singles]))
    assert drawn["radius"] == 1.0 and drawn["episodes"] == 3
    text = smm("eval", run_dir, "--episodes", "3", "--draws", "2", "--seed", "5").stdout
    assert f"(draws: {singles[0]['chamfer']:.4f}, {singles[1]['chamfer']:.4f})" in text

    best = json.loads(smm("eval", run_dir, "--episodes", "3", "--policy", "best", "--json").stdout)
    scores = {r["env_steps"]: match_score(r) for r in rows}
    assert best["policy"] == "best" and metrics["policy"] == "latest"
    assert scores[best["env_steps"]] == max(scores.values())


@pytest.mark.slow
def test_eval_reports_the_mass_and_each_strokes_share_of_a_drawn_target(tmp_path, smm):
    from smm_studio.sketch import Blob, SketchSpec, sample_sketch
    from smm_studio.targets import Target

    spec = SketchSpec("point-mass", samples=2000, strokes=[Blob((-3, 0, 0), 0.5, weight=3.0, id="major"),
                                                           Blob((3, 0, 0), 0.5, weight=1.0, id="minor")])
    drawn = sample_sketch(spec, ("x", "y"), np.random.default_rng(0))
    Target(drawn.samples, ("x", "y"), "point-mass", 120, sketch=spec.to_json(), stroke_names=drawn.stroke_names,
           stroke_labels=drawn.stroke_labels).save(tmp_path / "blobs.npz")
    run_dir = tmp_path / "run"
    smm("train", "--target", tmp_path / "blobs.npz", "--env-steps", "960", "--run-dir", run_dir, "--no-progress",
        *TINY)
    row = json.loads((run_dir / "metrics.jsonl").read_text().splitlines()[-1])
    assert 0 <= row["mass_tv_floor"] < row["mass_tv"] <= 1  # an untrained policy: far from the drawing's mass

    metrics = json.loads(smm("eval", run_dir, "--episodes", "4", "--draws", "2", "--json").stdout)
    assert metrics["stroke_weights"] == {"major": 0.75, "minor": 0.25}
    shares = [draw["stroke_shares"] for draw in metrics["per_draw"]]
    for name in ("major", "minor"):
        assert metrics["stroke_shares"][name] == pytest.approx(np.mean([s[name] for s in shares]))
    assert sum(metrics["stroke_shares"].values()) in (0.0, pytest.approx(1.0))  # none on the drawing, or all
    text = smm("eval", run_dir, "--episodes", "4").stdout
    assert "mass_tv_floor:" in text and "stroke shares: the policy's on the drawing / the drawing's" in text
    assert " major: " in text and "/ 0.7500" in text


@pytest.mark.slow
def test_train_warns_of_a_target_partly_out_of_reach_and_refuses_one_wholly_there(tmp_path, smm):
    pytest.importorskip("mujoco")
    from smm_studio.targets import Target

    names = ("tip_x", "tip_y", "tip_z")
    near, far = np.tile([0.5, -0.6, 0.0], (60, 1)), np.tile([0.85, -0.6, 0.0], (40, 1))  # 0.5 and 0.85 m out
    Target(np.r_[near, far], names, "pusher-draw", 500).save(tmp_path / "partly.npz")
    result = smm("train", "--target", tmp_path / "partly.npz", "--env-steps", "160", "--run-dir", tmp_path / "run",
                 "--no-progress", "--set", "horizon=20", "--set", "num_envs=4", "--set", "warmup_steps=80",
                 "--set", "steps_per_iter=80", "--set", "eval_every_steps=160", "--set", "eval_episodes=2",
                 "--set", "initial_disc_updates=1", "--set", "sac_updates_per_iter=1")
    assert "warning: 40% of the target lies out of pusher-draw's reach: 40% farther than the arm's reach" \
        in result.stderr
    # 0.85 m out is 2.8 cm past the reach: within the 5 cm match radius, so a state can still match it
    assert "; all of it within the 0.05 match radius of the reach, where states still match it" in result.stderr
    np.savez(tmp_path / "far.npz", samples=far, feature_names=np.array(names), env=np.array("pusher-draw"))
    refused = smm("train", "--target", tmp_path / "far.npz", "--run-dir", tmp_path / "run2", check=False)
    assert refused.returncode == 2 and "the whole target lies out of env pusher-draw's reach" in refused.stderr
    assert not (tmp_path / "run2").exists()


@pytest.mark.slow
def test_resume_extends_a_finished_run(tmp_path, smm):
    run_dir = tmp_path / "run"
    smm("train", "--target", "infinity", "--env-steps", "1920", "--run-dir", run_dir, "--no-progress", *TINY)
    # Without a budget a resumed run finishes its own: spent already, an error that changes nothing.
    before = {p: p.read_bytes() for p in run_dir.rglob("*") if p.is_file()}
    spent = smm("train", "--run-dir", run_dir, "--resume", "--no-progress", check=False)
    assert spent.returncode == 2 and len(spent.stderr.splitlines()) == 1, spent.stderr
    assert "has already spent its budget (1920 env steps)" in spent.stderr and "trained 1920 env steps" in spent.stderr
    assert "give minutes or env steps to train it on" in spent.stderr
    assert {p: p.read_bytes() for p in run_dir.rglob("*") if p.is_file()} == before

    # --env-steps with --resume is that much more, as FMax.learn's: 1920 on 1920 makes a budget of 3840.
    smm("train", "--run-dir", run_dir, "--resume", "--env-steps", "1920", "--no-progress")
    steps = [json.loads(line)["env_steps"] for line in (run_dir / "metrics.jsonl").read_text().splitlines()]
    assert steps == sorted(set(steps)) and steps[-1] >= 3840
    assert json.loads((run_dir / "config.json").read_text())["env_steps"] == 3840


def test_resume_help_says_what_the_budget_means_there(smm):
    help_text = " ".join(smm("train", "--help").stdout.split())
    assert "--minutes or --env-steps train that much MORE from there" in help_text
    assert "a run that has spent it is an error (exit 2)" in help_text


def test_help_lists_exactly_the_commands(smm):
    usage = smm("--help").stdout.splitlines()[0]  # "usage: smm-studio [-h] {train,eval,...} ..."
    commands = usage[usage.index("{") + 1:usage.index("}")].split(",")
    assert sorted(commands) == ["eval", "export", "render", "runs", "serve", "sweep", "targets", "train"]


def test_train_help_names_the_kernel_switch(smm):
    assert "SMM_STUDIO_KERNELS=0" in smm("train", "--help").stdout


def test_a_training_process_starts_without_importing_torch_dynamo(tmp_path):
    # torch.optim imports torch._dynamo on first use (~2 s of every run's start); the trainer never needs it.
    script = ("import sys; from smm_studio.cli import main; "
              f"code = main(['train', '--target', 'infinity', '--env-steps', '1920', '--run-dir', {str(tmp_path)!r}, "
              f"'--no-progress', *{TINY!r}]); "
              "assert code == 0; print('torch._dynamo' in sys.modules)")
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "False"
    assert json.loads((tmp_path / "status.json").read_text())["state"] == "finished"


@pytest.mark.parametrize("speedup,says", [(3.0, True), (0.5, False)])
def test_train_says_when_auto_precision_took_bfloat16(tmp_path, speedup, says):
    """The start-up timing decides (stubbed here on both sides of the threshold), and the user is told."""
    script = ("import smm_studio.fmax.sac_fast as sac_fast; from smm_studio.cli import main; "
              f"sac_fast.bfloat16_speedup = lambda: {speedup}; "
              f"code = main(['train', '--target', 'infinity', '--env-steps', '960', '--run-dir', {str(tmp_path)!r}, "
              f"'--no-progress', '--set', 'hidden=[128, 128]', *{TINY!r}]); assert code == 0")
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    assert ("wide hidden layers run in bfloat16" in result.stderr) is says, result.stderr
    # The run records what "auto" came to, for whoever reads its figures later.
    status = json.loads((tmp_path / "status.json").read_text())
    assert status["sac_wide_matmuls"] == ("bfloat16" if says else "float32")
