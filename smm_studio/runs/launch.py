"""Create runs and start or stop their trainer processes (the studio's and the CLI's shared path)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

from smm_studio import UserError
from smm_studio.runs.store import Run, RunStore, pid_alive, safe_name
from smm_studio.targets import Target


def create_run(store: RunStore, config: dict, target: Target, run_id: str | None = None) -> Run:
    """A new run folder holding its config and its own copy of the target; nothing is started."""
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
