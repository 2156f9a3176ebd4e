"""Pusher Push, guided: the paper's target plus a push leg in which tip and object move together from the object's
start to the goal (like an older variant of the released code's generator, which had 40 such points).

Columns (tip x, y, z, object x, y); 140 points per imagined episode: 50 approach, 40 push, 50 at the goal.
"""

import importlib.util
from pathlib import Path

import numpy as np

_spec = importlib.util.spec_from_file_location("smm_targets_pusher_push_base", Path(__file__).with_name("pusher_push.py"))
_paper = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_paper)

ENV = "pusher-push"
HORIZON = 200
DEFAULT_N = 28000  # 200 imagined episodes, as the paper's target
DESCRIPTION = "approach the object, push it along with the tip to the goal, dwell there: 200 imagined episodes"
PUSH_POINTS = 40


def generate(n: int, rng: np.random.Generator) -> np.ndarray:
    return _paper.generate(n, rng, push_points=PUSH_POINTS)
