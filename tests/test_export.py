"""Exported policies (smm_studio/export.py, `FMax.export`, `smm-studio export`): the ONNX and TorchScript models
act as the run's own deterministic policy on real observations of every env, carry their description, and are
written whole or not at all. The CLI's refusals are in tests/test_cli_errors.py."""

from __future__ import annotations

import copy
import json
import subprocess
import sys

import numpy as np
import pytest
import torch

from smm_studio import REPO_ROOT, FMax, UserError
from smm_studio.api import torch_state_kept
from smm_studio.cli import main
from smm_studio.envs import ENV_NAMES, make_vector_env
from smm_studio.export import METADATA_KEY
from smm_studio.fmax.trainer import Trainer
from smm_studio.metrics import match_metrics
from smm_studio.launch import create_training_run

MISSING = "{} is not installed (the `export` extra: pip install -e '.[export]')"
ATOL = 1e-5


def checkpointed_run(store, env: str, run_id: str):
    """A run of `env` (its fast preset's networks) with one checkpoint of a policy moved a little from its random
    start (its actions stay off tanh's flat ends), where the preset averages the policy an average that differs from
    the learning policy, and a batch of real observations [n, obs_dim] of that policy's stochastic rollouts."""
    run = create_training_run(store, env=env, env_steps=1000, run_id=run_id)
    with torch_state_kept():  # the trainer sets torch's thread count and seed
        trainer = Trainer(run)
    agent = trainer.agent
    generator = torch.Generator().manual_seed(1)
    for _ in range(2):  # the first averaging step copies the learning policy; the second move leaves it behind
        with torch.no_grad():
            for p in agent.sac.policy.parameters():
                p.add_(0.05 * torch.randn(p.shape, generator=generator))
        if agent.policy_average_count == 0:
            agent.update_policy_average(env_steps=1000)
    trainer.checkpoint()
    trainer.env.close()
    env_ = make_vector_env(env, 4, agent.config.horizon)
    obs = [env_.reset(seed=0)]
    for _ in range(30):
        obs.append(env_.step(agent.explore(obs[-1]))[0])
    env_.close()
    return run, np.concatenate(obs)


@pytest.fixture(scope="module")
def env_run(tmp_path_factory):
    """env -> checkpointed_run(env), made once per module."""
    store, made = tmp_path_factory.mktemp("runs"), {}

    def get(env: str):
        if env not in made:
            made[env] = checkpointed_run(store, env, env)
        return made[env]

    return get


def need_onnx():
    """onnxruntime (skipping the test without the `export` extra's packages)."""
    pytest.importorskip("onnx", reason=MISSING.format("onnx"))
    return pytest.importorskip("onnxruntime", reason=MISSING.format("onnxruntime"))


@pytest.mark.parametrize("env", ENV_NAMES)
def test_onnx_and_torchscript_act_as_the_policy_deterministic_and_stochastic(env_run, env, tmp_path):
    run, obs = env_run(env)
    agent = FMax.load(run.path)
    expected = agent.predict(obs, deterministic=True)
    assert np.median(np.abs(expected)) < 0.5  # off tanh's flat ends, where a wrong graph would still give +-1
    spec = agent.agent.spec

    path = agent.export(tmp_path / "policy.pt", format="torchscript", episodes=2)
    extra = {f"{METADATA_KEY}.json": ""}
    scripted = torch.jit.load(str(path), _extra_files=extra)
    with torch.no_grad():
        np.testing.assert_allclose(scripted(torch.from_numpy(obs)).numpy(), expected, rtol=0, atol=ATOL)
    metadata = json.loads(path.with_suffix(".json").read_text())
    assert json.loads(extra[f"{METADATA_KEY}.json"]) == metadata
    assert metadata["env"] == spec.name and metadata["format"] == "torchscript" and metadata["run_id"] == run.run_id
    assert metadata["input"]["names"] == list(spec.obs_names) and metadata["input"]["shape"] == ["batch", spec.obs_dim]
    assert metadata["output"]["names"] == list(spec.act_names) and metadata["output"]["head"] == "deterministic"
    assert metadata["input"]["time_input"] == agent.config.observe_time  # False for fetch-push's preset
    assert metadata["evaluation"]["deterministic"] and metadata["evaluation"]["episodes"] == 2

    ort = need_onnx()
    path = agent.export(tmp_path / "policy.onnx", episodes=2)
    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    (actions,) = session.run(["action"], {"obs": obs})
    np.testing.assert_allclose(actions, expected, rtol=0, atol=ATOL)
    (one,) = session.run(["action"], {"obs": obs[:1]})
    np.testing.assert_allclose(one, expected[:1], rtol=0, atol=ATOL)
    inside = json.loads(session.get_modelmeta().custom_metadata_map[METADATA_KEY])
    assert inside == json.loads(path.with_suffix(".json").read_text()) and inside["format"] == "onnx"
    assert inside["evaluation"] == metadata["evaluation"]  # same policy, same seeded episodes

    # The stochastic head with the noise predict(obs) draws from torch's generator: the policy's own samples.
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(0)
        sampled = agent.predict(obs)
        torch.manual_seed(0)
        noise = torch.randn(len(obs), spec.act_dim).numpy()
    assert np.abs(sampled - expected).max() > 0.01
    path = agent.export(tmp_path / "sampled.onnx", stochastic=True, episodes=2)
    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    (actions,) = session.run(["action"], {"obs": obs, "noise": noise})
    np.testing.assert_allclose(actions, sampled, rtol=0, atol=ATOL)
    (actions,) = session.run(["action"], {"obs": obs, "noise": np.zeros_like(noise)})
    np.testing.assert_allclose(actions, expected, rtol=0, atol=ATOL)
    stochastic = json.loads(path.with_suffix(".json").read_text())
    assert stochastic["output"]["head"] == "stochastic" and stochastic["noise"]["shape"] == ["batch", spec.act_dim]
    assert not stochastic["evaluation"]["deterministic"]
    scripted = torch.jit.load(str(agent.export(tmp_path / "sampled.pt", "torchscript", stochastic=True, episodes=2)))
    with torch.no_grad():
        np.testing.assert_allclose(scripted(torch.from_numpy(obs), torch.from_numpy(noise)).numpy(), sampled,
                                   rtol=0, atol=ATOL)

    if agent.config.policy_average_steps is not None:  # the average is what the run acts with, and what goes out
        with torch.inference_mode():
            learning = agent.agent.sac.policy.act(agent.agent.scale_obs(obs), deterministic=True).numpy()
        assert np.abs(learning - expected).max() > 0.01


def test_a_rollout_of_the_exported_point_mass_policy_matches_eval_deterministic(tmp_path, capsys):
    ort = need_onnx()
    agent = FMax(env="point-mass", seed=0, run_dir=tmp_path / "pm", warmup_steps=960, eval_every_steps=960,
                 initial_disc_updates=5, num_envs=8, steps_per_iter=480, sac_updates_per_iter=10, eval_episodes=8)
    agent.learn(env_steps=2400, progress=False)
    assert main(["export", str(agent.run_dir), "--episodes", "8"]) == 0
    path = agent.run_dir / "export" / "policy-latest.onnx"
    assert f"wrote {path}" in capsys.readouterr().out
    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])

    episodes, seed = 8, 12345  # eval's default seed: the same episode starts
    env = make_vector_env("point-mass", episodes, agent.config.horizon)
    obs, done, states = env.reset(seed=seed), False, []
    while not done:
        obs, done = env.step(session.run(["action"], {"obs": obs})[0])
        states.append(env.features())
    exported = match_metrics(agent.target.samples, np.concatenate(states), agent.config.metric_radius)

    assert main(["eval", str(agent.run_dir), "--deterministic", "--episodes", str(episodes), "--json"]) == 0
    evaluated = json.loads(capsys.readouterr().out)
    metadata = json.loads(path.with_suffix(".json").read_text())["evaluation"]
    assert 0 < evaluated["recall"] < 1  # a partial match: a policy that acted otherwise would cover other samples
    for key in ("precision", "recall", "kl_target_policy"):
        assert exported[key] == pytest.approx(evaluated[key]) == metadata[key]


def test_example_runs_the_exported_policy_without_torch(env_run, tmp_path):
    need_onnx()
    run, _ = env_run("pusher-draw")
    path = FMax.load(run.path).export(tmp_path / "draw.onnx", stochastic=True, episodes=2)
    result = subprocess.run([sys.executable, REPO_ROOT / "examples" / "run_exported_policy.py", path,
                             "--episodes", "2"], capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert "pusher-draw policy of run pusher-draw (latest, 0 env steps, rkl on pusher-sin-trace, stochastic)" \
        in result.stdout
    assert "precision" in result.stdout and "recall" in result.stdout  # the scripted target, remade from its seed
    assert result.stdout.strip().endswith("torch imported: False")


def test_a_failed_write_leaves_nothing_behind(env_run, tmp_path, monkeypatch):
    run, _ = env_run("point-mass")
    agent = FMax.load(run.path)
    out = tmp_path / "out"
    out.mkdir()
    (out / "policy.pt").write_bytes(b"an older export")

    import smm_studio.export as export

    real = export.atomic_write_bytes

    def fail_on_metadata(path, data):
        if path.suffix == ".json":
            raise OSError(28, "No space left on device")
        real(path, data)

    monkeypatch.setattr(export, "atomic_write_bytes", fail_on_metadata)
    with pytest.raises(UserError, match="No space left on device"):
        agent.export(out / "policy.pt", format="torchscript", episodes=2)
    assert list(out.iterdir()) == []  # no model beside a missing or stale description, no temp file


def test_api_refusals(env_run, tmp_path, monkeypatch):
    run, _ = env_run("point-mass")
    agent = FMax.load(run.path)
    with pytest.raises(UserError, match="unknown export format 'tflite'; choose one of: onnx, torchscript"):
        agent.export(tmp_path / "p.tflite", format="tflite")
    with pytest.raises(UserError, match="must end in .pt, got 'p.onnx'"):
        agent.export(tmp_path / "p.onnx", format="torchscript")
    with pytest.raises(UserError, match="episodes must be an integer >= 1, got 0"):
        agent.export(episodes=0)
    monkeypatch.setitem(sys.modules, "onnx", None)  # as if the export extra were not installed
    with pytest.raises(UserError, match=r"ONNX export needs the onnx package: pip install 'smm-studio\[export\]'"):
        agent.export(tmp_path / "p.onnx", episodes=2)
    assert list(tmp_path.iterdir()) == []
    fresh = FMax(env="point-mass", run_dir=tmp_path / "fresh")
    with pytest.raises(UserError, match="has no checkpoint yet"):
        fresh.export()
    assert not (tmp_path / "fresh" / "export").exists() and list(tmp_path.iterdir()) == [tmp_path / "fresh"]


def test_cli_refusals_exit_2(env_run, tmp_path, capsys):
    run, _ = env_run("point-mass")
    assert main(["export", str(tmp_path / "nowhere")]) == 2
    assert capsys.readouterr().err.strip() == f"smm-studio export: error: {str(tmp_path / 'nowhere')!r} is not a run " \
                                              f"folder (no config.json)"
    with pytest.raises(SystemExit) as exited:
        main(["export", str(run.path), "--format", "tflite"])
    assert exited.value.code == 2 and "invalid choice: 'tflite'" in capsys.readouterr().err


def test_a_policy_mixture_exports_with_a_member_input_that_picks_each_rows_policy(tmp_path):
    ort = need_onnx()
    agent = FMax(env="point-mass", seed=0, run_dir=tmp_path / "pm", warmup_steps=960, eval_every_steps=480,
                 initial_disc_updates=5, num_envs=8, steps_per_iter=480, sac_updates_per_iter=10, eval_episodes=8,
                 policy_mixture=3)
    agent.learn(env_steps=2880, progress=False)
    generator = torch.Generator().manual_seed(0)
    for _ in range(3):  # three members apart, whatever the evaluations kept
        member = copy.deepcopy(agent.agent.policy)
        with torch.no_grad():
            for p in member.parameters():
                p.add_(0.1 * torch.randn(p.shape, generator=generator))
        agent.agent.mixture.add(member)
    obs = np.random.default_rng(0).normal(0, 5, (64, 3)).astype(np.float32)
    obs[:, 2] = 0.0  # every row starts an episode: predict draws its member
    expected = agent.predict(obs, deterministic=True)
    member = agent.agent.mixture.row_members.numpy().copy()
    assert set(member) == {0, 1, 2}
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(0)
        sampled = agent.predict(obs * [1, 1, 0] + [0, 0, 0.5])  # mid-episode: the same members
        torch.manual_seed(0)
        noise = torch.randn(len(obs), 2).numpy()
    assert np.array_equal(agent.agent.mixture.row_members.numpy(), member)

    path = agent.export(tmp_path / "mix.onnx", episodes=2)
    metadata = json.loads(path.with_suffix(".json").read_text())
    assert metadata["member"]["members"] == 3 and metadata["policy_mixture"] == 3
    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    (actions,) = session.run(["action"], {"obs": obs, "member": member})
    np.testing.assert_allclose(actions, expected, rtol=0, atol=ATOL)
    (other,) = session.run(["action"], {"obs": obs, "member": (member + 1) % 3})
    assert np.abs(other - expected).max() > 0.01  # the member input does pick the policy

    path = agent.export(tmp_path / "mix.pt", "torchscript", stochastic=True, episodes=2)
    scripted = torch.jit.load(str(path))
    mid = (obs * [1, 1, 0] + [0, 0, 0.5]).astype(np.float32)
    with torch.no_grad():
        actions = scripted(torch.from_numpy(mid), torch.from_numpy(member), torch.from_numpy(noise)).numpy()
    np.testing.assert_allclose(actions, sampled, rtol=0, atol=ATOL)
