"""Infinity sign (lemniscate) for the point-mass: the paper's appendix, r = 12, noise 0.3, 4000 points."""

import numpy as np

ENV = "point-mass"
HORIZON = 120
DEFAULT_N = 4000
DESCRIPTION = "lemniscate of radius 12 with Gaussian noise 0.3 (paper)"


def generate(n: int, rng: np.random.Generator, radius: float = 12.0, noise: float = 0.3) -> np.ndarray:
    a = np.linspace(0.0, 2 * np.pi, num=n, endpoint=True)
    x = radius * np.sqrt(2.0) * np.cos(a) / (np.sin(a) ** 2 + 1)
    y = x * np.sin(a)
    return np.stack([x, y], axis=1) + rng.normal(scale=noise, size=(n, 2))
