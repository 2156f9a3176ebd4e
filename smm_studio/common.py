"""What every module of the package shares: `UserError` and where the package's data lives.

A leaf (it imports nothing of the package), so modules import these from here, not from the package root, whose
lazy `FMax` re-export depends on nearly everything (tests/test_import_graph.py keeps the graph acyclic).
"""

from __future__ import annotations

import importlib.resources
from pathlib import Path

VERSION = "0.1.0"  # smm_studio.__version__ and the wheel's (pyproject.toml reads it here)

# The source checkout (tests and tools that write into the repository use it; an installed package has none).
REPO_ROOT = Path(__file__).resolve().parent.parent


def data_dir(name: str) -> Path:
    """The folder of packaged data `name` ("assets": MJCF models; "targets": scripted generators).

    A built wheel ships the checkout's top-level folders as `smm_studio/_data/NAME` (setup.py copies them at build
    time), found here through importlib.resources; a source checkout or an editable install has them at the
    repository's top level, their single copy in git.
    """
    installed = Path(str(importlib.resources.files("smm_studio") / "_data" / name))
    if installed.is_dir():
        return installed
    checkout = REPO_ROOT / name
    if checkout.is_dir():
        return checkout
    raise UserError(f"smm-studio's {name}/ folder is missing from {installed} (a broken install: reinstall it)")


class UserError(Exception):
    """Bad input from a user: shown as a one-line message (CLI) or a notification (studio), never a traceback."""
