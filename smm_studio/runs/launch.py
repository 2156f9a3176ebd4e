"""Create runs and start or stop their trainer processes (the studio's and the CLI's shared path)."""

from __future__ import annotations

import dataclasses
import os
import signal
import subprocess
import sys
from pathlib import Path

from smm_studio.common import UserError
from smm_studio.runs.store import Run, RunStore, pid_alive, safe_name
from smm_studio.targets import Target, load_target

DEFAULT_MINUTES = 5.0
"""The budget of a run given neither minutes nor env steps (CLI `train`, the studio's Start run, `FMax.learn`)."""


def training_config(target: Target | str | None = None, *, env: str | None = None, divergence: str = "rkl",
                    preset: str = "fast", seed: int = 0, minutes: float | None = None, env_steps: int | None = None,
                    overrides: dict | None = None, targets_dir: str | os.PathLike | None = None):
    """The validated TrainConfig and the Target that `create_training_run` (same arguments) would write; nothing
    is written (sweeps check every trial's values with it before starting any)."""
    from smm_studio.envs import get_spec
    from smm_studio.fmax.config import TrainConfig, preset_config
    from smm_studio.fmax.divergences import get_divergence

    if target is None:
        target = get_spec(env or "point-mass").default_target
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
    config = preset_config(preset, target.env, **(chosen | overrides))
    if config.minutes is None and config.env_steps is None:
        config.minutes = DEFAULT_MINUTES
    config.validate()
    config.check_support_covers(target.samples, target.feature_names)  # also: the group names the target has
    if config.object_start_fraction > 0 and get_spec(config.env).object_columns is None:
        raise UserError(f"object-start-fraction: {config.env} has no object to start elsewhere")
    # New runs only: a saved run that set one of them (once silently ignored) still resumes as it trained.
    for name in ("lr_final_fraction", "temperature_final_fraction"):
        if config.anneal_start is None and getattr(config, name) != getattr(TrainConfig, name):
            raise UserError(f"{name.replace('_', '-')} sets where an anneal ends: it needs anneal-start")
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
      `.npz` path; None: the env's default target (point-mass's infinity when `env` is None too). A scripted
      target is generated with `seed`.
    - `env`: None takes the target's env; otherwise it must be the target's.
    - The horizon is the target's (a scripted spiral trains at its 480 steps, not the env's 120) unless
      `overrides` sets `horizon`.
    - Budget: `minutes` or `env_steps` (or both: whichever comes first); neither means DEFAULT_MINUTES.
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


def create_run(store: RunStore, config: dict, target: Target, run_id: str | None = None) -> Run:
    """A new run folder holding `config` as given and its own copy of the target; nothing is started. Use
    create_training_run, which builds the config from a preset; this is its last step (and tests' shortcut)."""
    # `is None`, not falsiness: an empty name (from `--run-dir /` or `.`) is refused, not replaced by a new one.
    run_id = safe_name(run_id, "run name") if run_id is not None else store.new_run_id(
        config["env"], config["divergence"], config["target_name"]
    )
    run = store.run(run_id)
    if run.path.exists() and (not run.path.is_dir() or any(run.path.iterdir())):
        raise UserError(f"run folder {str(run.path)!r} already exists and is not empty; choose a new or empty folder")
    try:
        run.path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"cannot create run folder {str(run.path)!r}: {exc.strerror}") from None
    run.write_target(target)
    run.write_config(config)
    run.write_status("created", env_steps=0)
    return run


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
