"""Making a run: the one path from the CLI, the studio, `smm_studio.FMax` and sweeps to a run folder and a
trainer process. Orchestration above `fmax` (the config, its checks, the trainer) and `runs` (storage only)."""

from __future__ import annotations

import dataclasses
import os
import signal
import subprocess
import sys
from pathlib import Path

from smm_studio.common import UserError
from smm_studio.envs import get_spec
from smm_studio.fmax.config import TrainConfig, with_budget
from smm_studio.fmax.presets import preset_config
from smm_studio.fmax.support import check_support_covers
from smm_studio.runs.store import Run, RunStore, create_run, pid_alive
from smm_studio.targets import Target, load_target


MECHANISM_SETTINGS = {
    "lr_final_fraction": ("anneal_start", "where an anneal ends"),
    "temperature_final_fraction": ("anneal_start", "where an anneal ends"),
    "disc_updates_late_from": ("disc_updates_late", "when disc-updates-late starts"),
    "disc_accuracy_cap_from": ("disc_accuracy_cap", "when disc-accuracy-cap starts"),
    "policy_mixture_from": ("policy_mixture", "when policy-mixture starts"),
}
"""Each setting that only shapes a mechanism: (the mechanism's own field, off when None; what the setting sets)."""


def training_config(target: Target | str | None = None, *, env: str | None = None, divergence: str = "rkl",
                    preset: str = "fast", seed: int = 0, minutes: float | None = None, env_steps: int | None = None,
                    overrides: dict | None = None, targets_dir: str | os.PathLike | None = None):
    """The validated TrainConfig and the Target that `create_training_run` (same arguments) would write; nothing
    is written (sweeps check every trial's values with it before starting any). The one check of a new run."""
    from smm_studio.fmax.divergences import get_divergence  # torch: only where a run is made

    if target is None:
        target = get_spec(env or TrainConfig.env).default_target
    if isinstance(target, Target):
        if env is not None and target.env != env:
            raise UserError(f"target {target.name!r} is for env {target.env!r}, not {env!r}")
        target_name = target.name
    else:
        target_name = str(target)
        target = load_target(target_name, env=env, seed=seed, targets_dir=targets_dir)
    overrides = dict(overrides or {})
    fields = {f.name for f in dataclasses.fields(TrainConfig)}
    for key in overrides:
        if key not in fields:
            raise UserError(f"unknown config field {key!r}")
        if key in ("env", "preset"):
            raise UserError(f"{key} is not an override: choose it with --{key} (the {key} argument)")
    chosen = dict(target_name=target_name, divergence=divergence, horizon=target.horizon, seed=seed,
                  minutes=minutes, env_steps=env_steps)
    config = with_budget(preset_config(preset, target.env, **(chosen | overrides)))
    config.validate()
    check_support_covers(config, target.samples, target.feature_names)  # also: the group names the target has
    if config.object_start_fraction > 0 and get_spec(config.env).object_columns is None:
        raise UserError(f"object-start-fraction: {config.env} has no object to start elsewhere")
    # A setting the user moved off its default where its mechanism is off would do nothing. Only what the user
    # set: a preset's stays inert where the user turns its mechanism off. New runs only: a saved run that set one
    # (once silently ignored) still resumes as it trained.
    for name, (mechanism, sets) in MECHANISM_SETTINGS.items():
        moved = name in overrides and overrides[name] != getattr(TrainConfig, name)
        if moved and getattr(config, mechanism) is None:
            raise UserError(f"{name.replace('_', '-')} sets {sets}: it needs {mechanism.replace('_', '-')}, "
                            "which this run leaves off")
    get_divergence(config.divergence)  # whether it came from `divergence` or `overrides`
    return config, target


def create_training_run(store: RunStore | str | os.PathLike, target: Target | str | None = None, *,
                        env: str | None = None, divergence: str = "rkl", preset: str = "fast", seed: int = 0,
                        minutes: float | None = None, env_steps: int | None = None,
                        overrides: dict | None = None, run_id: str | None = None,
                        targets_dir: str | os.PathLike | None = None) -> Run:
    """Make a new training run: the one place that turns a user's choices into a run folder.

    Every new run is made here (`smm-studio train`, the studio's Start run, `smm_studio.FMax`, sweeps), so all of
    them agree on the preset, the horizon and the default budget:
    - `target`: a Target, a scripted target's name (packaged, or in `targets_dir` / $SMM_STUDIO_TARGETS_DIR) or a
      `.npz` path; None: the env's default target (when `env` is None too, TrainConfig.env's). A scripted
      target is generated with `seed`.
    - `env`: None takes the target's env; otherwise it must be the target's.
    - The horizon is the target's (a scripted spiral trains at its 480 steps, not the env's 120) unless
      `overrides` sets `horizon`.
    - Budget: `minutes` or `env_steps` (or both: whichever comes first); neither means the `minutes` or
      `env_steps` of `overrides`, else DEFAULT_MINUTES (fmax.config.with_budget, the rule of every budget).
    - `overrides`: any other TrainConfig fields on top of the preset (type-checked; `env` and `preset` are
      arguments of their own).
    - `run_id`: the folder name inside `store` (default: time, env, target and divergence).

    Nothing is started: train it with `Trainer(run).train()` in this process or `start_training(run)` in its own.
    Bad input raises UserError before anything is written.
    """
    config, target = training_config(target, env=env, divergence=divergence, preset=preset, seed=seed,
                                     minutes=minutes, env_steps=env_steps, overrides=overrides,
                                     targets_dir=targets_dir)
    if not isinstance(store, RunStore):
        store = RunStore(store)
    return create_run(store, config.to_json(), target, run_id=run_id)


def start_training(run: Run, resume: bool = False) -> subprocess.Popen:
    """Run the trainer for `run` in its own process (output to RUN/train.log); returns at once."""
    cmd = [sys.executable, "-m", "smm_studio", "train", "--run-dir", str(run.path), "--no-progress"]
    if resume:
        cmd.append("--resume")
    # The child keeps its own copy of the log's descriptor, so ours is closed at once.
    with open(Path(run.path) / "train.log", "ab") as log:
        # A new session: Ctrl-C in the studio's terminal does not kill runs; they are stopped explicitly.
        return subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, start_new_session=True,
                                env={**os.environ, "PYTHONUNBUFFERED": "1"})


def stop_training(run: Run) -> bool:
    """Ask a running trainer to checkpoint and stop (SIGTERM). Returns False when no live process was found."""
    pid = run.status().get("pid")
    if not pid_alive(pid):
        return False
    os.kill(pid, signal.SIGTERM)
    return True
