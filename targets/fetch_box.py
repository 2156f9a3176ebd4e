"""Fetch Push: block uniform in a box on the table minus a disc around its start; gripper on a ring around it.

Columns (object x, y, gripper x, y), as in the paper's appendix.
"""

import numpy as np

ENV = "fetch-push"
HORIZON = 200
DEFAULT_N = 10000
DESCRIPTION = "block anywhere in a 0.35 x 0.5 box minus a 0.08 disc; gripper 4-6 cm from it (paper)"

TABLE_CENTRE = np.array([1.34196849, 0.74910081])


def generate(n: int, rng: np.random.Generator, hole_radius: float = 0.08) -> np.ndarray:
    objects = np.empty((0, 2))
    while len(objects) < n:
        draw = np.stack(
            [
                rng.uniform(TABLE_CENTRE[0] - 0.2, TABLE_CENTRE[0] + 0.15, 2 * n),
                rng.uniform(TABLE_CENTRE[1] - 0.25, TABLE_CENTRE[1] + 0.25, 2 * n),
            ],
            axis=1,
        )
        objects = np.concatenate([objects, draw[np.linalg.norm(draw - TABLE_CENTRE, axis=1) > hole_radius]])
    objects = objects[:n]
    direction = rng.normal(size=(n, 2))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    gripper = objects + direction * rng.uniform(0.04, 0.06, size=(n, 1))
    return np.concatenate([objects, gripper], axis=1)
