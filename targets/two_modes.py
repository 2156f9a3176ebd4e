"""Two Gaussian modes for the point-mass: 80% of the samples at (6, 0), 20% at (-6, 0), std 0.5 each.

The mode-seeking vs mode-covering test of the divergences (benchmarks/mode_contrast.py): the policy starts between
the modes, so either mode is reachable within a few steps.
"""

import numpy as np

ENV = "point-mass"
HORIZON = 120
DEFAULT_N = 4000
DESCRIPTION = "two Gaussian blobs (std 0.5): 80% at (6, 0), 20% at (-6, 0)"
MAJOR, MINOR, MINOR_SHARE, STD = (6.0, 0.0), (-6.0, 0.0), 0.2, 0.5


def generate(n: int, rng: np.random.Generator) -> np.ndarray:
    minor = int(round(MINOR_SHARE * n))
    centres = np.array([MAJOR] * (n - minor) + [MINOR] * minor)
    return centres + rng.normal(scale=STD, size=(n, 2))
