"""Checkpoints written atomically with a content hash, verified on load; the newest good one wins.

checkpoints/ckpt_<env_steps>.pt holds one torch-saved dict (tensors and plain Python only, so it loads with
weights_only=True); ckpt_<env_steps>.sha256 is written after it, so a checkpoint without a matching hash (a crash
mid-write, a truncated or corrupted file) is skipped in favour of the previous one.
"""

from __future__ import annotations

import hashlib
import io
import sys
from pathlib import Path

import torch

from smm_studio.targets import atomic_write_bytes

KEEP = 2


def save_checkpoint(directory: Path, env_steps: int, state: dict) -> Path:
    buffer = io.BytesIO()
    torch.save(state, buffer)
    data = buffer.getvalue()
    path = directory / f"ckpt_{env_steps:012d}.pt"
    atomic_write_bytes(path, data)
    atomic_write_bytes(path.with_suffix(".sha256"), hashlib.sha256(data).hexdigest().encode())
    for old in checkpoint_paths(directory)[:-KEEP]:
        old.unlink(missing_ok=True)
        old.with_suffix(".sha256").unlink(missing_ok=True)
    return path


def checkpoint_paths(directory: Path) -> list[Path]:
    """Checkpoint files, oldest first."""
    return sorted(directory.glob("ckpt_*.pt")) if directory.is_dir() else []


def _verified(path: Path) -> dict | None:
    try:
        data = path.read_bytes()
        expected = path.with_suffix(".sha256").read_text().strip()
    except OSError:
        return None
    if hashlib.sha256(data).hexdigest() != expected:
        return None
    try:
        return torch.load(io.BytesIO(data), weights_only=True)
    except Exception:  # a hash match but unloadable file means a format problem; treat it as corrupt too
        return None


def load_latest_checkpoint(directory: Path) -> tuple[Path, dict] | None:
    """The newest checkpoint that verifies, skipping (and reporting on stderr) any that do not."""
    for path in reversed(checkpoint_paths(directory)):
        state = _verified(path)
        if state is not None:
            return path, state
        print(f"warning: checkpoint {path.name} is incomplete or corrupted; trying an older one", file=sys.stderr)
    return None
