"""Sweeps on Ray Tune end to end: a 2x2 local sweep (four run folders, the results table, a SIGKILLed trial retried
from its checkpoint), a killed driver resumed without re-running finished trials, and bad specs refused before
anything starts."""

import csv
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from smm_studio.cli import main
from smm_studio.metrics import match_score

# A few thousand env steps per trial, an evaluation every 960 and a checkpoint every half second.
TINY = """
warmup_steps = 960
eval_every_steps = 960
initial_disc_updates = 5
num_envs = 8
steps_per_iter = 480
sac_updates_per_iter = 10
checkpoint_every_s = 0.5
"""


def write_spec(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "spec.toml"
    path.write_text(textwrap.dedent(text))
    return path


def read_json(path: Path) -> dict | None:
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None


def pid_gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    with open(f"/proc/{pid}/stat") as f:
        return f.read().split(")")[-1].split()[0] == "Z"


def running_pid(run_dir: Path, min_env_steps: int = 0) -> int | None:
    """The trainer pid of a running trial that has a checkpoint past `min_env_steps`."""
    status = read_json(run_dir / "status.json") or {}
    if status.get("state") != "running" or not list((run_dir / "checkpoints").glob("ckpt_*.sha256")):
        return None
    return status["pid"] if status.get("env_steps", 0) > min_env_steps else None


@pytest.mark.slow
def test_local_2x2_sweep_writes_four_run_folders_and_retries_a_killed_trial(tmp_path, smm, wait_for):
    pytest.importorskip("ray")
    trial_steps = 14400  # long enough to be seen running past a checkpoint on a fast CPU (at 2880 one was not)
    spec = write_spec(tmp_path, f"""
        env = "point-mass"
        env_steps = {trial_steps}
        [params]
        target = ["infinity", "spiral"]
        divergence = ["rkl", "js"]
        {TINY}""")
    driver = subprocess.Popen(smm.argv("sweep", spec, "--name", "grid"),
                              cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    sweep = tmp_path / "runs" / "sweeps" / "grid"
    victim = sweep / "000-infinity-rkl"
    try:
        pid = wait_for(lambda: running_pid(victim, 0), timeout=240, what="the first trial's first checkpoint")
        os.kill(pid, signal.SIGKILL)
        out, err = driver.communicate(timeout=600)
    finally:
        driver.kill()
    assert driver.returncode == 0, err[-3000:]

    names = sorted(p.name for p in sweep.iterdir() if (p / "config.json").is_file())
    assert names == ["000-infinity-rkl", "001-infinity-js", "002-spiral-rkl", "003-spiral-js"]
    for name in names:
        run = sweep / name
        config = read_json(run / "config.json")
        assert (config["target_name"], config["divergence"]) == tuple(name.split("-")[1:])
        assert config["horizon"] == (120 if config["target_name"] == "infinity" else 480)
        assert read_json(run / "status.json")["state"] == "finished"
        steps = [json.loads(line)["env_steps"] for line in (run / "metrics.jsonl").read_text().splitlines()]
        assert steps == sorted(set(steps)) and steps[-1] >= trial_steps

    attempts = read_json(victim / "trial.json")["attempts"]
    assert len(attempts) == 2 and attempts[0]["pid"] == pid
    assert attempts[0]["resumed_from_env_steps"] is None and attempts[1]["resumed_from_env_steps"] > 0

    with open(sweep / "results.csv") as f:
        rows = list(csv.DictReader(f))
    assert sorted(r["trial"] for r in rows) == names
    by_name = {r["trial"]: r for r in rows}
    assert by_name["003-spiral-js"]["target"] == "spiral" and by_name["003-spiral-js"]["divergence"] == "js"
    assert by_name["000-infinity-rkl"]["attempts"] == "2"
    scores = [float(r["final_score"]) for r in rows]
    assert scores == sorted(scores, reverse=True)
    for row in rows:
        final = json.loads((sweep / row["trial"] / "metrics.jsonl").read_text().splitlines()[-1])
        assert float(row["final_score"]) == pytest.approx(match_score(final))  # the trainer's best-policy score
        assert int(row["env_steps"]) == final["env_steps"]
    assert (sweep / "results.md").read_text().count("\n| 0") == 4
    assert (sweep / "score.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

    shown = smm("sweep", "--show", "grid", cwd=tmp_path, timeout=600).stdout.splitlines()
    assert [line.split()[0] for line in shown[1:5]] == [r["trial"] for r in rows]
    # An ordinary run folder: eval works on it unchanged.
    metrics = json.loads(smm("eval", victim, "--episodes", "2", "--json", cwd=tmp_path, timeout=600).stdout)
    assert metrics["env_steps"] >= trial_steps


@pytest.mark.slow
def test_a_killed_driver_resumes_without_rerunning_finished_trials(tmp_path, smm, wait_for):
    pytest.importorskip("ray")
    # Trials long enough to be seen running past a checkpoint: at 3840 env steps a fast CPU finished the second
    # before its first 0.5 s checkpoint.
    spec = write_spec(tmp_path, f"""
        env = "point-mass"
        env_steps = 19200
        max_concurrent = 1
        [params]
        seed = [0, 1]
        {TINY}""")
    driver = subprocess.Popen(smm.argv("sweep", spec, "--name", "resumable"),
                              cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    sweep = tmp_path / "runs" / "sweeps" / "resumable"
    try:
        pid = wait_for(lambda: running_pid(sweep / "001-seed1", 0), timeout=240, what="the second trial's first checkpoint")
        first = sweep / "000-seed0"
        assert read_json(first / "status.json")["state"] == "finished"
        finished_metrics = (first / "metrics.jsonl").read_bytes()
        driver.send_signal(signal.SIGKILL)
        driver.wait(timeout=30)
        # The local Ray dies with its driver, and its trial with it.
        wait_for(lambda: pid_gone(pid), timeout=60, what="the trial process to end with its driver")
    finally:
        driver.kill()
    smm("sweep", "--resume", "resumable", cwd=tmp_path, timeout=600)
    assert (first / "metrics.jsonl").read_bytes() == finished_metrics
    assert len(read_json(first / "trial.json")["attempts"]) == 1
    second = read_json(sweep / "001-seed1" / "trial.json")["attempts"]
    assert len(second) == 2 and second[1]["resumed_from_env_steps"] > 0
    assert read_json(sweep / "001-seed1" / "status.json")["state"] == "finished"
    with open(sweep / "results.csv") as f:
        assert sorted(r["trial"] for r in csv.DictReader(f)) == ["000-seed0", "001-seed1"]


BAD_SPECS = {
    "unknown field": ('[params]\nlearning_rate = [1e-3, 1e-4]\n', "unknown field 'learning_rate'"),
    "wrong type": ('[params]\nnum_envs = ["many", 8]\n', "num-envs must be an integer"),
    "empty grid": ('[params]\nseed = []\n', "params.seed: grid needs a non-empty list"),
    "fails validation": ('[params]\ngamma = [0.9, 1.5]\n', "gamma must be in (0, 1)"),
    "uniform over an int": ('[params]\nnum_envs = {uniform = [4, 16]}\n', "uniform needs a float field"),
    "inverted range": ('[params]\nlr = {log_uniform = [1e-2, 1e-4]}\n', "log_uniform needs low < high"),
    "unknown divergence": ('[params]\ndivergence = ["rkl", "kl2"]\n', "kl2"),
    "target of another env": ('[params]\ntarget = ["infinity", "fetch-box"]\n', "fetch-box"),
    "unknown top-level key": ('lr = 0.1\n', "unknown key 'lr' (put TrainConfig fields under [params])"),
    "unknown metric": ('metric = "push_success"\n', "metric 'push_success'"),
    "bad budget": ('env_steps = 0\n', "env-steps must be >= 1"),
    "not TOML": ('[params\n', "invalid TOML"),
}


@pytest.mark.parametrize("case", list(BAD_SPECS))
def test_bad_specs_fail_before_anything_starts(tmp_path, monkeypatch, capsys, case):
    body, message = BAD_SPECS[case]
    spec = tmp_path / "spec.toml"
    spec.write_text(("" if "minutes" in body else "minutes = 1\n") + body)
    monkeypatch.chdir(tmp_path)
    assert main(["sweep", str(spec)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0] and err[0].startswith("smm-studio sweep: error: "), err
    assert not (tmp_path / "runs").exists()
    assert "ray" not in sys.modules or not sys.modules["ray"].is_initialized()


def test_bad_flags_fail_with_one_line(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    for argv, message in ((["--target", "infinity", "--set", "seed=1,2"], "use --seed"),
                          (["--target", "infinity", "--set", "temperature=1,-2"], "temperature must be > 0"),
                          (["--target", "nowhere"], "'nowhere' is neither"),
                          (["--show", "missing"], "no sweep at"),
                          (["--resume", "missing", "--target", "infinity"], "--resume takes a sweep name only")):
        assert main(["sweep", *argv]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and message in err[0], (argv, err)
    assert not (tmp_path / "runs" / "sweeps").exists()


def test_asha_needs_an_env_step_horizon(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    spec = write_spec(tmp_path, 'minutes = 2\nscheduler = "asha"\n[params]\nseed = [0, 1]\n')
    assert main(["sweep", str(spec)]) == 2
    assert "needs [asha] max_t" in capsys.readouterr().err


def test_without_ray_sweep_names_the_package_and_exits_2(tmp_path, smm):
    shadow = tmp_path / "shadow"
    (shadow / "ray").mkdir(parents=True)
    (shadow / "ray" / "__init__.py").write_text("raise ImportError('ray is not installed')\n")
    result = smm("sweep", "--target", "infinity", "--env-steps", "1000", cwd=tmp_path, check=False,
                 env={**os.environ, "PYTHONPATH": str(shadow)})
    assert result.returncode == 2
    assert result.stderr.strip().splitlines() == [
        "smm-studio sweep: error: sweeps need Ray Tune: pip install 'ray[tune]==2.61.0' (or pip install -e '.[sweep]')"]
    assert not (tmp_path / "runs").exists()


def test_optional_float_fields_can_be_drawn_from_a_range(tmp_path):
    """A `float | None` field (support_radius, anneal_start) is as much a float field as `float` is: the sweep spec
    reads the config's own annotations."""
    from smm_studio.sweeps.spec import load_spec_file, validate

    spec = load_spec_file(write_spec(tmp_path, """
        minutes = 1
        [params]
        anneal_start = {uniform = [0.2, 0.6]}
        support_radius = {log_uniform = [0.5, 2.0]}
        """))
    validate(spec)
    assert {k: (d.kind, d.values) for k, d in spec.params.items()} == {
        "anneal_start": ("uniform", [0.2, 0.6]), "support_radius": ("log_uniform", [0.5, 2.0])}


def test_spec_maps_onto_tune_search_space_and_asha(tmp_path):
    pytest.importorskip("ray")
    from ray.tune.schedulers import ASHAScheduler
    from ray.tune.search.sample import Categorical, Float

    from smm_studio.sweeps.spec import load_spec_file, validate
    from smm_studio.sweeps.tune_run import _param_space, _scheduler

    spec = load_spec_file(write_spec(tmp_path, """
        env_steps = 96000
        samples = 3
        scheduler = "asha"
        [asha]
        grace_period = 9600
        [params]
        seed = [0, 1]
        lr = {log_uniform = [1e-4, 1e-2]}
        reward_scale = {uniform = [0.5, 2.0]}
        temperature = {choice = [1.0, 2.0]}
        gamma = 0.95
        """))
    validate(spec)
    assert spec.trial_count() == 6 and spec.fixed["gamma"] == 0.95
    space = _param_space(spec)
    assert space["seed"] == {"grid_search": [0, 1]}
    assert isinstance(space["lr"], Float) and (space["lr"].lower, space["lr"].upper) == (1e-4, 1e-2)
    assert isinstance(space["lr"].get_sampler(), Float._LogUniform)
    assert isinstance(space["temperature"], Categorical) and space["temperature"].categories == [1.0, 2.0]
    asha = _scheduler(spec)
    assert isinstance(asha, ASHAScheduler)
    assert (asha._time_attr, asha._max_t) == ("env_steps", 96000)
    assert [rung for rung, _ in asha._brackets[0]._rungs] == [76800, 38400, 19200, 9600]  # grace period 9600


def test_an_unreachable_cluster_fails_at_once_and_leaves_nothing(tmp_path, monkeypatch, capsys):
    pytest.importorskip("ray")
    monkeypatch.chdir(tmp_path)
    start = time.monotonic()
    assert main(["sweep", "--target", "infinity", "--env-steps", "1000", "--address", "127.0.0.1:1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["smm-studio sweep: error: no Ray head answers at 127.0.0.1:1 (Connection refused); "
                   "start one with `ray start --head`"]
    assert time.monotonic() - start < 30 and not (tmp_path / "runs").exists()
