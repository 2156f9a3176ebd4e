"""The support term of the reward: states farther than a radius from every target sample (jointly, or in a
feature group such as the block's position) have p_target = 0, so rkl's log-ratio would be -inf there and the
discriminator's logit alone barely falls; the reward there is set instead (Learner.rewards). KD-trees of the
target's samples answer the distance queries."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from smm_studio.common import UserError
from smm_studio.envs.groups import feature_groups
from smm_studio.fmax.config import TrainConfig

MAX_TARGET_OFF_SUPPORT = 0.01
"""The most of a target's own samples a support test may reject (check_support_covers)."""


def support_tests(config: TrainConfig, feature_names: tuple[str, ...] | list[str]) -> list[tuple[list[int], float]]:
    """The support term's tests as (feature columns, radius): the joint's, then each tested group's."""
    tests = []
    if config.support_radius is not None:
        tests.append((list(range(len(feature_names))), config.support_radius))
    if config.group_support_radius is None:
        return tests
    groups = feature_groups(feature_names)
    radii = config.group_support_radius
    if isinstance(radii, dict):
        names = {g.name for g in groups}
        unknown = sorted(set(radii) - names)
        if unknown:
            raise UserError(f"group-support-radius names no feature group {', '.join(map(repr, unknown))}; "
                            f"this env's groups: {', '.join(repr(g.name) for g in groups)}")
        return tests + [(list(g.columns), radii[g.name]) for g in groups if g.name in radii]
    return tests + [(list(g.columns), radii) for g in groups]


def support_trees(config: TrainConfig, samples, feature_names: tuple[str, ...] | list[str]) -> list:
    """The support tests as (feature columns, KD-tree of the target's samples there, radius)."""
    samples = np.asarray(samples)
    return [(columns, cKDTree(samples[:, columns]), radius)
            for columns, radius in support_tests(config, feature_names)]


def check_support_covers(config: TrainConfig, samples, feature_names: tuple[str, ...] | list[str]) -> None:
    """Each support test passes all but MAX_TARGET_OFF_SUPPORT of the target's own samples, each tested against
    the others: a radius below the samples' spacing would put the target itself off its support, and the reward
    would drive the policy away from states the target wants."""
    for columns, tree, radius in support_trees(config, samples, feature_names):
        nearest_other = tree.query(tree.data, k=2, distance_upper_bound=radius, workers=1)[0][:, 1]
        off = float(np.mean(np.isinf(nearest_other)))
        if off > MAX_TARGET_OFF_SUPPORT:
            names = ", ".join(feature_names[c] for c in columns)
            raise UserError(f"the support test of {names} at radius {radius:g} puts {off:.1%} of the target's "
                            f"own samples off the support (at most {MAX_TARGET_OFF_SUPPORT:.0%} allowed): its "
                            f"{tree.n} samples are too sparse there; give the target more samples or the test a "
                            f"larger radius (the setting support_radius=R, or group_support_radius for a group's)")


def support_excess(trees: list, features: np.ndarray) -> np.ndarray:
    """How far each state [N, d] lies outside the support: the sum over the tests `trees` (support_trees) of the
    distance past each test's radius; 0 on the support."""
    excess = np.zeros(len(features))
    for columns, tree, radius in trees:
        distance, _ = tree.query(features[:, columns], k=1, distance_upper_bound=radius, workers=1)
        off = np.isinf(distance)  # nothing within the radius; the bound keeps the common case fast
        if off.any():
            far, _ = tree.query(features[off][:, columns], k=1, workers=1)
            excess[off] += np.maximum(far - radius, 0.0)
    return excess
