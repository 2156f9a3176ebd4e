"""smm-studio: f-MAX state-marginal matching, from a drawn target to a policy.

The Python API: `FMax` (train, evaluate, predict, save, load a run) and `FMaxReward` (a trained run's discriminator
reward for any gymnasium env). Both are imported on first use, so `import smm_studio` stays light (no torch).
"""

from __future__ import annotations

from smm_studio.common import REPO_ROOT, VERSION, UserError, data_dir

__version__ = VERSION


def __getattr__(name: str):
    if name in ("FMax", "FMaxReward"):
        from smm_studio import api

        return getattr(api, name)
    raise AttributeError(f"module 'smm_studio' has no attribute {name!r}")


__all__ = ["FMax", "FMaxReward", "REPO_ROOT", "UserError", "data_dir"]
