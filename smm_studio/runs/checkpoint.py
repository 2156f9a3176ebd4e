"""Checkpoints written atomically with a content hash, verified on load; the newest good one wins.

checkpoints/ckpt_<env_steps>.pt holds one torch-saved dict (tensors and plain Python only, so it loads with
weights_only=True); ckpt_<env_steps>.sha256 is written after it, so a checkpoint without a matching hash (a crash
mid-write, a truncated or corrupted file) is skipped in favour of the previous one. best_policy.pt (+ .sha256) holds
the policy of the evaluation that matched the target best so far, written the same way.
"""

from __future__ import annotations

import hashlib
import io
import sys
from pathlib import Path

import torch

from smm_studio.common import UserError
from smm_studio.files import atomic_write_bytes

KEEP = 2
BEST_POLICY = "best_policy.pt"


def _hash_path(path: Path) -> Path:
    return path.with_suffix(".sha256")


def _write_hashed(path: Path, state: dict) -> None:
    """The torch-saved state, then its hash: each file replaced atomically, the hash last."""
    buffer = io.BytesIO()
    torch.save(state, buffer)
    data = buffer.getvalue()
    atomic_write_bytes(path, data)
    atomic_write_bytes(_hash_path(path), hashlib.sha256(data).hexdigest().encode())


def save_checkpoint(directory: Path, env_steps: int, state: dict) -> Path:
    directory.mkdir(parents=True, exist_ok=True)
    for leftover in directory.glob(".*.tmp"):  # temp files of writes that a crash interrupted
        leftover.unlink(missing_ok=True)
    path = directory / f"ckpt_{env_steps:012d}.pt"
    _write_hashed(path, state)
    _prune(directory, path)
    return path


def save_best_policy(directory: Path, state: dict) -> Path:
    """Replace the run's best policy (until the new hash is in place the old file fails verification: a crash
    there leaves no best policy rather than a wrong one)."""
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / BEST_POLICY
    _write_hashed(path, state)
    return path


def load_best_policy(directory: Path) -> dict | None:
    """The best policy's state, or None when the run has none yet; raises when the file is damaged."""
    path = directory / BEST_POLICY
    if not path.exists():
        return None
    state = _verified(path)
    if state is None:
        raise UserError(f"{str(path)!r} is incomplete or corrupted; use the latest checkpoint (--policy latest)")
    return state


def _prune(directory: Path, newest: Path) -> None:
    """Keep `newest` and the KEEP - 1 hashed checkpoints before it. One with more env steps than `newest` can only
    be a damaged one that a resume skipped; it goes too, or the next resume would try it first again, and a stale
    unhashed file must not take the place of a good older one."""
    older = [p for p in checkpoint_paths(directory) if p.name < newest.name and _hash_path(p).is_file()]
    keep = {newest, *older[len(older) - (KEEP - 1):]}
    for path in checkpoint_paths(directory):
        if path not in keep:
            path.unlink(missing_ok=True)
            _hash_path(path).unlink(missing_ok=True)


def checkpoint_paths(directory: Path) -> list[Path]:
    """Checkpoint files, oldest first."""
    return sorted(directory.glob("ckpt_*.pt")) if directory.is_dir() else []


def _verified(path: Path) -> dict | None:
    try:
        data = path.read_bytes()
        expected = _hash_path(path).read_text().strip()
    except (OSError, UnicodeDecodeError):
        return None
    if hashlib.sha256(data).hexdigest() != expected:
        return None
    try:
        # weights_only: tensors and plain containers only, so a crafted file cannot run code when loaded.
        state = torch.load(io.BytesIO(data), weights_only=True)
    except Exception:  # a hash match but unloadable file means a format problem; treat it as corrupt too
        return None
    return state if isinstance(state, dict) else None


def load_latest_checkpoint(directory: Path) -> tuple[Path, dict] | None:
    """The newest checkpoint that verifies (None when there is none at all). Damaged ones are skipped with a warning
    on stderr; when every one is damaged this raises rather than let a resume silently start over."""
    skipped = []
    for path in reversed(checkpoint_paths(directory)):
        state = _verified(path)
        if state is not None:
            if skipped:
                print(f"warning: skipped incomplete or corrupted checkpoint(s) {', '.join(skipped)}; "
                      f"using {path.name}", file=sys.stderr)
            return path, state
        skipped.append(path.name)
    if skipped:
        raise UserError(f"every checkpoint in {str(directory)!r} is incomplete or corrupted ({', '.join(skipped)}); "
                        f"delete them to start the run over")
    return None
