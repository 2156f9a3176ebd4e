"""Pusher Draw: a sinusoid traced on an imaginary cylinder around the arm (paper's appendix, 8000 points)."""

import numpy as np

ENV = "pusher-draw"
HORIZON = 500
DEFAULT_N = 8000
DESCRIPTION = "z = 0.3 sin(2(a + pi)) on a ring of radius 0.7-0.8 around (0, -0.6) (paper)"


def generate(n: int, rng: np.random.Generator, amplitude: float = 0.3) -> np.ndarray:
    centre = np.array([0.0, -0.6])
    a = np.linspace(-np.pi, np.pi, num=n, endpoint=False)
    r = rng.uniform(0.7, 0.8, size=n)
    z = amplitude * np.sin(2 * (a + np.pi))
    return np.stack([r * np.cos(a) + centre[0], r * np.sin(a) + centre[1], z], axis=1)
