"""Writing files so that a crash never leaves a half-written one: what the run store, checkpoints, targets, plots,
sweeps and exports all write through. A leaf of the package (numpy aside)."""

from __future__ import annotations

import io
import json
import os
import tempfile
from pathlib import Path

import numpy as np

# Read once at import: os.umask can only be read by setting it, which would race file creation in other threads
# (the studio's server threads write files too).
_UMASK = os.umask(0o022)
os.umask(_UMASK)


def npz_bytes(**arrays: np.ndarray) -> bytes:
    """An uncompressed .npz archive in memory (written to disk with atomic_write_bytes)."""
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    return buffer.getvalue()


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Temp file in the same folder, fsync, rename, fsync the folder: a crash at any point leaves either the old
    file or the new one (plus, at worst, a `.NAME.*.tmp` leftover)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        # mkstemp makes 0600 files; give the result ordinary permissions under the user's umask.
        os.fchmod(fd, 0o666 & ~_UMASK)
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    dir_fd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(dir_fd)  # makes the rename itself durable
    finally:
        os.close(dir_fd)


def atomic_write_json(path: Path, obj) -> None:
    atomic_write_bytes(path, (json.dumps(obj, indent=1) + "\n").encode())
