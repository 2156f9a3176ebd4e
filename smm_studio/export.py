"""A run's policy as a model that runs without smm-studio: ONNX (onnxruntime, in any language) or TorchScript
(libtorch).

The model takes the env's raw observations [n, obs_dim] float32, as the gymnasium env returns them, and returns the
actions the env takes, [n, act_dim] in [-1, 1] (the env's action space; the env scales it to its actuators): the
observation scaling and the time input (config `observe_time`) are inside the graph. The deterministic head's
action is tanh of the policy's Gaussian mean; the stochastic head takes standard normal `noise` [n, act_dim] as a
second input and returns tanh(mean + std * noise), the policy's own sample (the one whose state marginal was
matched). The exported weights are the run's policy, the one `eval` and `predict` act with: for presets with
`policy_average_steps` (Pusher Push, Fetch Push) the weights' average; for runs with `policy_mixture` the
mixture, with a second input `member` [n] int64 that picks each row's member (draw it at each episode's start).

Beside the model, the same name with .json describes it (`export_metadata`); the same JSON is inside the model too
(ONNX metadata_props, TorchScript extra file), so a model that travels alone still says what it expects.
`smm_studio.FMax.export` is the way in (the CLI's `export` and the studio's download call it).
"""

from __future__ import annotations

import copy
import io
import json
import os
import tempfile
import warnings
from pathlib import Path

import torch
import torch.nn as nn

from smm_studio.common import VERSION, UserError
from smm_studio.envs import gym_id
from smm_studio.fmax.sac import LOG_STD_MAX, LOG_STD_MIN
from smm_studio.files import atomic_write_bytes
from smm_studio.fmax.trainer import Learner
from smm_studio.runs.checkpoint import checkpoint_paths
from smm_studio.runs.store import Run

FORMATS = {"onnx": ".onnx", "torchscript": ".pt"}
METADATA_KEY = "smm_studio"  # ONNX metadata_props key; TorchScript extra file METADATA_KEY + ".json"
ONNX_OPSET = 17
INSTALL_HINT = "pip install 'smm-studio[export]'"


class ExportedPolicy(nn.Module):
    """An agent's policy from raw env observations to env actions, in one module (copied: later training of the
    agent does not change it)."""

    def __init__(self, agent: Learner):
        super().__init__()
        policy = agent.policy
        self.trunk = copy.deepcopy(policy.trunk)
        self.head = copy.deepcopy(policy.head)
        self.act_dim = policy.act_dim
        self.log_std_min, self.log_std_max = LOG_STD_MIN, LOG_STD_MAX  # attributes: TorchScript reads no globals
        keep = torch.ones(agent.spec.obs_dim)
        if not agent.config.observe_time:
            keep[-1] = 0.0  # as Learner.scale_obs zeroes the time entry
        self.register_buffer("obs_scale", agent.obs_scale.clone())
        self.register_buffer("obs_keep", keep)
        self.requires_grad_(False).eval()

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        x = obs / self.obs_scale * self.obs_keep
        return torch.tanh(self.head(self.trunk(x))[..., : self.act_dim])

    def sample(self, out: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
        """tanh(mean + exp(log_std) * noise) from the head's output [n, 2 * act_dim], as `Policy.act` draws it."""
        log_std = out[..., self.act_dim :].clamp(self.log_std_min, self.log_std_max)
        return torch.tanh(out[..., : self.act_dim] + log_std.exp() * noise)


class StochasticExportedPolicy(ExportedPolicy):
    """The policy's sampling with the randomness as an input: tanh(mean + exp(log_std) * noise) for noise ~ N(0, 1),
    as `Policy.act` draws it (zeros give the deterministic action)."""

    def forward(self, obs: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
        x = obs / self.obs_scale * self.obs_keep
        return self.sample(self.head(self.trunk(x)), noise)


class ExportedMixture(ExportedPolicy):
    """A run's policy mixture (config.policy_mixture): a second input `member` [n] int64 picks each row's member;
    draw it uniformly from 0..members-1 at each episode's start and keep it for the episode."""

    def __init__(self, agent: Learner):
        super().__init__(agent)
        members = agent.mixture.members
        self.trunk = copy.deepcopy(agent.mixture.trunk)
        self.head = copy.deepcopy(agent.mixture.head)
        for layer in [*self.trunk, self.head]:  # only the members there are
            layer.weight, layer.bias = layer.weight[:members].clone(), layer.bias[:members].clone()

    def mixture_out(self, obs: torch.Tensor, member: torch.Tensor) -> torch.Tensor:
        x = obs / self.obs_scale * self.obs_keep
        for layer in self.trunk:
            x = layer(x, member).relu()
        return self.head(x, member)

    def forward(self, obs: torch.Tensor, member: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.mixture_out(obs, member)[..., : self.act_dim])


class StochasticExportedMixture(ExportedMixture):
    """The mixture's sampling: inputs obs, member and noise, as StochasticExportedPolicy's with ExportedMixture's
    member."""

    def forward(self, obs: torch.Tensor, member: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
        return self.sample(self.mixture_out(obs, member), noise)


def exported_module(agent: Learner, stochastic: bool = False) -> ExportedPolicy:
    if agent.mixture is not None and agent.mixture.members:
        return StochasticExportedMixture(agent) if stochastic else ExportedMixture(agent)
    return StochasticExportedPolicy(agent) if stochastic else ExportedPolicy(agent)


def input_names(module: ExportedPolicy) -> list[str]:
    """The model's inputs in order."""
    return ["obs", *(["member"] if isinstance(module, ExportedMixture) else []),
            *(["noise"] if isinstance(module, (StochasticExportedPolicy, StochasticExportedMixture)) else [])]


def check_format(format: str) -> None:
    if format not in FORMATS:
        raise UserError(f"unknown export format {format!r}; choose one of: {', '.join(FORMATS)}")


def output_path(run: Run, policy: str, format: str, path: str | os.PathLike | None, stochastic: bool = False) -> Path:
    """Where the model goes: `path` (its suffix must be the format's), or RUN/export/policy-POLICY.SUFFIX
    (policy-POLICY-stochastic.SUFFIX for the stochastic head). Refuses a path that cannot be written before anything
    is computed."""
    check_format(format)
    suffix = FORMATS[format]
    name = f"policy-{policy}{'-stochastic' if stochastic else ''}{suffix}"
    path = run.path / "export" / name if path is None else Path(path)
    if path.suffix != suffix:
        raise UserError(f"the {format} model's file name must end in {suffix}, got {path.name!r}")
    if path.is_dir():
        raise UserError(f"cannot write {str(path)!r}: it is a folder")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tempfile.TemporaryFile(dir=path.parent).close()
    except FileExistsError as exc:  # mkdir met a file where a folder was to be
        raise UserError(f"cannot write {str(path)!r}: {str(exc.filename)!r} is a file, not a folder") from None
    except OSError as exc:
        raise UserError(f"cannot write {str(path)!r}: {exc.strerror or exc}") from None
    return path


def check_exportable(run: Run) -> None:
    if not checkpoint_paths(run.checkpoints_dir):
        raise UserError(f"run {str(run.path)!r} has no checkpoint yet: train it before exporting its policy")


def export_metadata(agent: Learner, run: Run, policy: str, format: str, evaluation: dict | None,
                    stochastic: bool = False) -> dict:
    """What a user of the model needs: the env, the input and output layouts and bounds, the run and the exported
    policy's own evaluation."""
    spec, config = agent.spec, agent.config
    noise = {"noise": {
        "name": "noise", "shape": ["batch", spec.act_dim], "dtype": "float32",
        "about": "independent standard normal draws, new ones every step (zeros give the deterministic action)",
    }} if stochastic else {}
    members = agent.mixture.members if agent.mixture is not None else 0
    member = {"member": {
        "name": "member", "shape": ["batch"], "dtype": "int64", "members": members,
        "about": f"which of the mixture's {members} policies acts in the row's episode: draw it uniformly from "
                 f"0..{members - 1} at each episode's start and keep it to the episode's end",
    }} if members else {}
    return {
        "smm_studio_version": VERSION,
        "format": format,
        "run_id": run.run_id,
        "policy": policy,
        "env": config.env,
        "gym_id": gym_id(config.env),
        "horizon": config.horizon,
        "target": config.target_name,
        "divergence": config.divergence,
        "preset": config.preset,
        "seed": config.seed,
        "env_steps": int(agent.counters["env_steps"]),
        "policy_average_steps": config.policy_average_steps,
        "policy_mixture": config.policy_mixture,
        "input": {
            "name": "obs", "shape": ["batch", spec.obs_dim], "dtype": "float32", "names": list(spec.obs_names),
            "scale": list(spec.obs_scale or (1.0,) * spec.obs_dim), "time_input": config.observe_time,
            "about": f"the raw observation as the gymnasium env returns it; make the env with horizon="
                     f"{config.horizon}, since t/T is the last entry. The model divides by scale"
                     + ("" if config.observe_time else " and zeroes t/T (this run trained without time)"),
        },
        **member,
        **noise,
        "output": {
            "name": "action", "shape": ["batch", spec.act_dim], "dtype": "float32", "names": list(spec.act_names),
            "low": [-1.0] * spec.act_dim, "high": [1.0] * spec.act_dim,
            "head": "stochastic" if stochastic else "deterministic",
            "about": ("tanh(mean + std * noise), the policy's own sample, as predict(obs) and eval" if stochastic else
                      "tanh of the policy's Gaussian mean, as predict(obs, deterministic=True) and eval "
                      "--deterministic") + ": the action the env takes as it is",
        },
        "features": {"names": list(spec.feature_names), "low": list(spec.feature_low),
                     "high": list(spec.feature_high)},
        "evaluation": evaluation,
    }


def model_bytes(module: ExportedPolicy, format: str, metadata: dict) -> bytes:
    """The serialised model of `format`, `metadata` inside it."""
    check_format(format)
    text = json.dumps(metadata)
    buffer = io.BytesIO()
    if format == "torchscript":
        with warnings.catch_warnings():
            # torch >= 2.10 deprecates TorchScript in favour of torch.export; libtorch still loads these files.
            warnings.simplefilter("ignore", DeprecationWarning)
            torch.jit.save(torch.jit.script(module), buffer, _extra_files={f"{METADATA_KEY}.json": text})
        return buffer.getvalue()
    try:
        import onnx
    except ImportError:
        raise UserError(f"ONNX export needs the onnx package: {INSTALL_HINT}") from None
    with warnings.catch_warnings():
        # The TorchScript-based exporter: the default one (dynamo) needs onnxscript too, and an MLP gains nothing
        # from it. It is deprecated from torch 2.9 on, not removed (pyproject pins torch <= 2.13).
        warnings.simplefilter("ignore", DeprecationWarning)
        examples = {"obs": torch.zeros(1, len(module.obs_scale)), "member": torch.zeros(1, dtype=torch.long),
                    "noise": torch.zeros(1, module.act_dim)}
        inputs = {name: examples[name] for name in input_names(module)}
        torch.onnx.export(module, tuple(inputs.values()), buffer, dynamo=False, input_names=list(inputs),
                          output_names=["action"], opset_version=ONNX_OPSET,
                          dynamic_axes={name: {0: "batch"} for name in [*inputs, "action"]})
    model = onnx.load_model_from_string(buffer.getvalue())
    onnx.helper.set_model_props(model, {METADATA_KEY: text})
    more = {"member": "member [batch] (int64)", "noise": f"noise [batch, {module.act_dim}]"}
    others = " and ".join(more[name] for name in input_names(module)[1:])
    model.doc_string = (f"smm-studio policy of run {metadata['run_id']} ({metadata['env']}): raw observations "
                        f"[batch, {len(module.obs_scale)}]{f' with {others}' if others else ''} to actions in "
                        f"[-1, 1]; metadata_props '{METADATA_KEY}' describes it")
    onnx.checker.check_model(model)
    return model.SerializeToString()


def write_export(path: Path, model: bytes, metadata: dict) -> Path:
    """The model at `path` and its metadata at path.json, each written to a temp file and renamed; when the second
    write fails the first file goes too, so no model is left beside another model's metadata."""
    meta_path = path.with_suffix(".json")
    try:
        atomic_write_bytes(path, model)
        try:
            atomic_write_bytes(meta_path, (json.dumps(metadata, indent=1) + "\n").encode())
        except BaseException:
            path.unlink(missing_ok=True)
            meta_path.unlink(missing_ok=True)
            raise
    except OSError as exc:
        raise UserError(f"cannot write {str(path)!r}: {exc.strerror or exc}") from None
    return path
