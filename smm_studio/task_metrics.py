"""Task-level success measures for the paper's MuJoCo tasks, computed from evaluated rollouts [E, T, d]."""

from __future__ import annotations

import numpy as np

PUSHER_GOAL = np.array([0.45, -0.05])
FETCH_TABLE_CENTRE = np.array([1.34196849, 0.74910081])
FETCH_BOX_LOW = FETCH_TABLE_CENTRE + [-0.2, -0.25]
FETCH_BOX_HIGH = FETCH_TABLE_CENTRE + [0.15, 0.25]
FETCH_HOLE_RADIUS = 0.08
FETCH_CELL = 0.02


PUSH_SUCCESS_RADIUS = 0.1  # this project's goal
RELEASED_SUCCESS_RADIUS = 0.08  # the released code's success test


def pusher_push(rollouts: np.ndarray) -> dict[str, float]:
    """Fractions of episodes ending with the object (features 3:5) within 0.1 and 0.08 of the goal, and the median
    final object-goal distance."""
    final_distance = np.linalg.norm(rollouts[:, -1, 3:5] - PUSHER_GOAL, axis=1)
    return {"push_success": float(np.mean(final_distance <= PUSH_SUCCESS_RADIUS)),
            "push_success_8cm": float(np.mean(final_distance <= RELEASED_SUCCESS_RADIUS)),
            "final_object_goal_distance": float(np.median(final_distance))}


def fetch_push(rollouts: np.ndarray) -> dict[str, float]:
    """Coverage of the target box by the block (features 0:2): visited 2 cm cells of the target's support, and the
    fraction of block states inside the box."""
    block = rollouts[..., :2].reshape(-1, 2)
    shape = np.ceil((FETCH_BOX_HIGH - FETCH_BOX_LOW) / FETCH_CELL).astype(int)
    centres = FETCH_BOX_LOW + (np.stack(np.meshgrid(np.arange(shape[0]), np.arange(shape[1]), indexing="ij"), -1)
                               + 0.5) * FETCH_CELL
    support = np.linalg.norm(centres - FETCH_TABLE_CENTRE, axis=-1) > FETCH_HOLE_RADIUS
    inside = np.all((block >= FETCH_BOX_LOW) & (block < FETCH_BOX_HIGH), axis=1)
    cells = ((block[inside] - FETCH_BOX_LOW) // FETCH_CELL).astype(int)
    visited = np.zeros(shape, bool)
    visited[cells[:, 0], cells[:, 1]] = True
    return {"box_cells_visited": float((visited & support).sum() / support.sum()),
            "block_in_box": float(inside.mean())}


TASK_METRICS = {"pusher-push": pusher_push, "fetch-push": fetch_push}


def task_metrics(env: str, rollouts: np.ndarray) -> dict[str, float]:
    """The env's task measures of rollouts [episodes, horizon, features]; {} for envs without an object."""
    return TASK_METRICS[env](rollouts) if env in TASK_METRICS else {}


def describe(row: dict) -> str:
    """The task measures of a metrics row in words ("" when the row has none): the run list shows this."""
    if "push_success" in row:
        return (f"push {row['push_success']:.0%} within 0.1 m ({row['push_success_8cm']:.0%} within 0.08), "
                f"final distance {row['final_object_goal_distance']:.3f} m")
    if "block_in_box" in row:
        return f"block in box {row['block_in_box']:.0%}, cells {row['box_cells_visited']:.0%}"
    return ""
