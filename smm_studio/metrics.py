"""Sample-based match metrics between a target cloud and the policy's visited states (scipy KD-trees)."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree


def _kth_distance(tree: cKDTree, points: np.ndarray, k: int) -> np.ndarray:
    dist, _ = tree.query(points, k=[k], workers=1)
    return dist[:, 0]


def knn_kl(p: np.ndarray, q: np.ndarray, k: int = 5) -> float:
    """KL(p || q) by the Wang-Kulkarni-Verdu k-nearest-neighbour estimator (nats)."""
    n, d = p.shape
    m = len(q)
    if n <= k or m < k:
        raise ValueError(f"kNN KL needs more than k={k} samples on each side, got {n} and {m}")
    rho = _kth_distance(cKDTree(p), p, k + 1)  # +1: the nearest point of p to itself is itself
    nu = _kth_distance(cKDTree(q), p, k)
    # Duplicates give zero distances; a floor keeps the log finite.
    floor = 1e-12
    return float(d * np.mean(np.log(np.maximum(nu, floor) / np.maximum(rho, floor))) + np.log(m / (n - 1)))


def precision_recall(target: np.ndarray, policy: np.ndarray, radius: float) -> tuple[float, float]:
    """Precision: fraction of policy states within `radius` of a target sample; recall: fraction of target samples
    within `radius` of a policy state."""
    to_target, _ = cKDTree(target).query(policy, k=1, distance_upper_bound=radius, workers=1)
    to_policy, _ = cKDTree(policy).query(target, k=1, distance_upper_bound=radius, workers=1)
    return float(np.mean(to_target <= radius)), float(np.mean(to_policy <= radius))


def chamfer(target: np.ndarray, policy: np.ndarray) -> float:
    """Mean nearest-neighbour distance, averaged over both directions."""
    to_target, _ = cKDTree(target).query(policy, k=1, workers=1)
    to_policy, _ = cKDTree(policy).query(target, k=1, workers=1)
    return float(0.5 * (to_target.mean() + to_policy.mean()))


def match_metrics(target: np.ndarray, policy: np.ndarray, radius: float, k: int = 5) -> dict[str, float]:
    """Every metric at once, keyed as they appear in metrics.jsonl."""
    precision, recall = precision_recall(target, policy, radius)
    return {
        "precision": precision,
        "recall": recall,
        "radius": radius,
        "kl_policy_target": knn_kl(policy, target, k),
        "kl_target_policy": knn_kl(target, policy, k),
        "chamfer": chamfer(target, policy),
    }
