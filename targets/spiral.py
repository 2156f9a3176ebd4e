"""Spiral for the point-mass: the paper's appendix, 2 rotations, radius 16, noise 0.3, 16000 points."""

import numpy as np

ENV = "point-mass"
HORIZON = 480
DEFAULT_N = 16000
DESCRIPTION = "two-turn spiral of radius 16 with Gaussian noise 0.3 (paper)"


def generate(
    n: int, rng: np.random.Generator, rotations: float = 2.0, radius: float = 16.0, noise: float = 0.3
) -> np.ndarray:
    a = np.linspace(0.0, 2 * np.pi * rotations, num=n, endpoint=True)
    r = np.linspace(0.0, radius, num=n, endpoint=True)
    return np.stack([r * np.cos(a), r * np.sin(a)], axis=1) + rng.normal(scale=noise, size=(n, 2))
