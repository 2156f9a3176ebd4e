"""smm-studio: f-MAX state-marginal matching, from a drawn target to a policy.

The Python API: `FMax` (train, evaluate, predict, save, load a run) and `FMaxReward` (a trained run's discriminator
reward for any gymnasium env). Both are imported on first use, so `import smm_studio` stays light (no torch).
"""

from __future__ import annotations

import importlib.resources
from pathlib import Path

__version__ = "0.1.0"

# The source checkout (tests and tools that write into the repository use it; an installed package has none).
REPO_ROOT = Path(__file__).resolve().parent.parent


def data_dir(name: str) -> Path:
    """The folder of packaged data `name` ("assets": MJCF models; "targets": scripted generators).

    A built wheel ships the checkout's top-level folders as `smm_studio/_data/NAME` (setup.py copies them at build
    time), found here through importlib.resources; a source checkout or an editable install has them at the
    repository's top level, their single copy in git.
    """
    installed = Path(str(importlib.resources.files(__name__) / "_data" / name))
    if installed.is_dir():
        return installed
    checkout = REPO_ROOT / name
    if checkout.is_dir():
        return checkout
    raise UserError(f"smm-studio's {name}/ folder is missing from {installed} (a broken install: reinstall it)")


class UserError(Exception):
    """Bad input from a user: shown as a one-line message (CLI) or a notification (studio), never a traceback."""


def __getattr__(name: str):
    if name in ("FMax", "FMaxReward"):
        from smm_studio import api

        return getattr(api, name)
    raise AttributeError(f"module 'smm_studio' has no attribute {name!r}")


__all__ = ["FMax", "FMaxReward", "UserError", "data_dir"]
