"""Task-level success measures for the paper's MuJoCo tasks, computed from evaluated rollouts [E, T, d], and their
registry (TASKS): each env's measures, which way each is better, and how the run list says them. Sweeps, the
studio's monitor and run list, `eval` and the API read it; nothing else lists a task's measures."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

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


def describe_push(row: dict) -> str:
    return (f"push {row['push_success']:.0%} within 0.1 m ({row['push_success_8cm']:.0%} within 0.08), "
            f"final distance {row['final_object_goal_distance']:.3f} m")


def describe_box(row: dict) -> str:
    return f"block in box {row['block_in_box']:.0%}, cells {row['box_cells_visited']:.0%}"


@dataclass(frozen=True)
class Task:
    """An env's task measures. `modes` names each (its metrics-row key; the headline first, the rest in the order
    the studio plots them) with which way is better, "max" or "min" (a sweep's metric)."""

    title: str  # of the studio's plot of the measures
    measure: Callable[[np.ndarray], dict[str, float]]
    modes: dict[str, str]
    describe: Callable[[dict], str]  # a metrics row's measures in words (the run list)

    @property
    def headline(self) -> str:
        return next(iter(self.modes))


TASKS = {
    "pusher-push": Task("push task", pusher_push, {"push_success": "max", "push_success_8cm": "max",
                                                    "final_object_goal_distance": "min"}, describe_push),
    "fetch-push": Task("box task", fetch_push, {"block_in_box": "max", "box_cells_visited": "max"}, describe_box),
}


def task_metrics(env: str, rollouts: np.ndarray) -> dict[str, float]:
    """The env's task measures of rollouts [episodes, horizon, features]; {} for envs without a task."""
    return TASKS[env].measure(rollouts) if env in TASKS else {}


def task_modes(env: str) -> dict[str, str]:
    """Each task measure of the env and which way is better ("max" / "min"); {} for envs without a task."""
    return dict(TASKS[env].modes) if env in TASKS else {}


def describe(row: dict) -> str:
    """The task measures of a metrics row in words ("" when the row has none): the run list shows this."""
    for task in TASKS.values():
        if task.headline in row:
            return task.describe(row)
    return ""
