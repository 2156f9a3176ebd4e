"""smm-studio: f-MAX state-marginal matching, from a drawn target to a policy."""

from pathlib import Path

__version__ = "0.1.0"

# Data folders live beside the package in the repository (MuJoCo Menagerie style).
REPO_ROOT = Path(__file__).resolve().parent.parent
ASSETS_DIR = REPO_ROOT / "assets"
TARGET_SCRIPTS_DIR = REPO_ROOT / "targets"


class UserError(Exception):
    """Bad input from a user: shown as a one-line message (CLI) or a notification (studio), never a traceback."""
