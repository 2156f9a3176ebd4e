"""Sample-based match metrics between a target cloud and the policy's visited states (scipy KD-trees).

A training run measures the same target at every evaluation, so `TargetIndex` builds the target's KD-tree and its
samples' own kNN radii once; each evaluation then builds one tree (the policy's) and makes three queries, each
serving several metrics.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

DISTANCE_FLOOR = 1e-12  # duplicate samples give zero kNN distances; a floor keeps their logs finite


def _kl_from_distances(rho: np.ndarray, nu: np.ndarray, d: int, n: int, m: int) -> float:
    """The Wang-Kulkarni-Verdu estimate of KL(p || q) from each p sample's k-th neighbour distance within p (rho)
    and within q (nu); n and m are the sizes of p and q."""
    ratio = np.maximum(nu, DISTANCE_FLOOR) / np.maximum(rho, DISTANCE_FLOOR)
    return float(d * np.mean(np.log(ratio)) + np.log(m / (n - 1)))


def _check_sizes(n: int, m: int, k: int) -> None:
    if n <= k or m < k:
        raise ValueError(f"kNN KL needs more than k={k} samples on each side, got {n} and {m}")


class TargetIndex:
    """A target cloud ready to be compared with many policy clouds: its KD-tree and each sample's k-th neighbour
    distance among the other samples, computed once."""

    def __init__(self, target: np.ndarray, k: int = 5):
        self.target = np.asarray(target, np.float64)
        self.k = k
        self.tree = cKDTree(self.target)
        self.self_kth = self.tree.query(self.target, k=[k + 1], workers=1)[0][:, 0]

    def metrics(self, policy: np.ndarray, radius: float) -> dict[str, float]:
        """Every metric of a policy cloud [N, d], keyed as they appear in metrics.jsonl:
        precision (fraction of policy states within `radius` of a target sample), recall (fraction of target samples
        within `radius` of a policy state), kNN KL both ways (nats) and Chamfer (mean nearest-neighbour distance,
        averaged over both directions)."""
        policy = np.asarray(policy, np.float64)
        n, m, k, d = len(policy), len(self.target), self.k, self.target.shape[1]
        _check_sizes(n, m, k)
        _check_sizes(m, n, k)
        policy_tree = cKDTree(policy)
        to_target = self.tree.query(policy, k=[1, k], workers=1)[0]  # [N, 2]: nearest and k-th target sample
        to_policy = policy_tree.query(self.target, k=[1, k], workers=1)[0]  # [M, 2]
        policy_kth = policy_tree.query(policy, k=[k + 1], workers=1)[0][:, 0]
        return {
            "precision": float(np.mean(to_target[:, 0] <= radius)),
            "recall": float(np.mean(to_policy[:, 0] <= radius)),
            "radius": radius,
            "kl_policy_target": _kl_from_distances(policy_kth, to_target[:, 1], d, n, m),
            "kl_target_policy": _kl_from_distances(self.self_kth, to_policy[:, 1], d, m, n),
            "chamfer": float(0.5 * (to_target[:, 0].mean() + to_policy[:, 0].mean())),
        }


def knn_kl(p: np.ndarray, q: np.ndarray, k: int = 5) -> float:
    """KL(p || q) by the Wang-Kulkarni-Verdu k-nearest-neighbour estimator (nats): `kl_policy_target` of
    `TargetIndex(q, k).metrics(p, ...)`, the estimate every evaluation makes."""
    return TargetIndex(q, k).metrics(p, radius=0.0)["kl_policy_target"]


def match_metrics(target: np.ndarray, policy: np.ndarray, radius: float, k: int = 5) -> dict[str, float]:
    """Every metric at once for a single comparison (see `TargetIndex.metrics`)."""
    return TargetIndex(target, k).metrics(policy, radius)
