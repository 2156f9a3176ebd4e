"""Pusher Push: per imagined episode, the tip travels to the object, then tip and object dwell at the goal.

Columns (tip x, y, z, object x, y); 100 points per episode (50 approach, 50 at the goal), as in the paper's appendix.
"""

import numpy as np

ENV = "pusher-push"
HORIZON = 200
DEFAULT_N = 20000
DESCRIPTION = "approach the object, then push it to the goal (0.45, -0.05): 200 imagined episodes (paper)"

OBJECT_Z = -0.275
TIP_START = np.array([0.821, -0.5999, -0.000126])
GOAL = np.array([0.45, -0.05, OBJECT_Z])
POINTS_PER_LEG = 50


def object_start_offsets(count: int, rng: np.random.Generator) -> np.ndarray:
    """Object start offsets from the goal: dx ~ U(-0.2, 0.2), dy ~ U(-0.3, 0), norm > 0.17 (rejection sampling)."""
    offsets = np.empty((0, 2))
    while len(offsets) < count:
        draw = np.stack([rng.uniform(-0.2, 0.2, 2 * count), rng.uniform(-0.3, 0.0, 2 * count)], axis=1)
        offsets = np.concatenate([offsets, draw[np.linalg.norm(draw, axis=1) > 0.17]])
    return offsets[:count]


def generate(n: int, rng: np.random.Generator, goal_noise: float = 0.02, push_points: int = 0) -> np.ndarray:
    """Per imagined episode: POINTS_PER_LEG points of the tip going to the still object, then `push_points` with
    tip and object moving together from the object's start to the goal (the guided variant), then POINTS_PER_LEG
    with both at the goal plus shared N(0, goal_noise^2) noise in x, y."""
    per_episode = 2 * POINTS_PER_LEG + push_points
    episodes = max(1, -(-n // per_episode))
    object_start = np.concatenate(
        [GOAL[:2] + object_start_offsets(episodes, rng), np.full((episodes, 1), OBJECT_Z)], axis=1
    )
    w = np.linspace(0.0, 1.0, POINTS_PER_LEG)[None, :, None]
    approach_tip = w * object_start[:, None, :] + (1 - w) * TIP_START  # [E, 50, 3]
    approach_obj = np.broadcast_to(object_start[:, None, :2], approach_tip.shape[:2] + (2,))
    # The push leg starts one step past the object's start (the approach leg ends there) and ends at the goal.
    v = np.linspace(0.0, 1.0, push_points + 1)[None, 1:, None]
    push = v * GOAL + (1 - v) * object_start[:, None, :]  # [E, push_points, 3]
    dwell = np.broadcast_to(GOAL, (episodes, POINTS_PER_LEG, 3)).copy()
    dwell[..., :2] += rng.normal(scale=goal_noise, size=(episodes, POINTS_PER_LEG, 2))
    legs = [np.concatenate([approach_tip, approach_obj], axis=2), np.concatenate([push, push[..., :2]], axis=2),
            np.concatenate([dwell, dwell[..., :2]], axis=2)]
    return np.concatenate(legs, axis=1).reshape(-1, 5)[:n]
