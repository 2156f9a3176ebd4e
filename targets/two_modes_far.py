"""Two Gaussian modes, the minor one far: 80% of the samples at (6, 0), 20% at (-24, 0), std 0.5 each.

The harder variant of `two-modes`: a policy reaches the minor mode only after 24 or more steps (|action| <= 1 per
axis) through states the target does not contain, a fifth of its 120-step episode. Reverse KL charges those states
(its reward is the log ratio, very negative off the target); forward KL does not (its reward is the ratio, ~0 there).
"""

import numpy as np

ENV = "point-mass"
HORIZON = 120
DEFAULT_N = 4000
DESCRIPTION = "two Gaussian blobs (std 0.5): 80% at (6, 0), 20% far away at (-24, 0)"
MAJOR, MINOR, MINOR_SHARE, STD = (6.0, 0.0), (-24.0, 0.0), 0.2, 0.5


def generate(n: int, rng: np.random.Generator) -> np.ndarray:
    minor = int(round(MINOR_SHARE * n))
    centres = np.array([MAJOR] * (n - minor) + [MINOR] * minor)
    return centres + rng.normal(scale=STD, size=(n, 2))
