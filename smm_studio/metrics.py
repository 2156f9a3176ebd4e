"""Sample-based match metrics between a target cloud and the policy's visited states (scipy KD-trees).

A training run measures the same target at every evaluation, so `TargetIndex` builds the target's KD-tree and its
samples' own kNN radii once; each evaluation then builds one tree (the policy's) and makes three queries, each
serving several metrics.

Precision and recall at a radius say where the states are, not how much of them: the mass measure does. `mass_tv`
is the total variation between the two clouds' histograms on a grid of cells whose side is the radius (0: the same
mass in every cell, 1: no cell shared), and `mass_tv_floor` the same figure between two independent draws of the
target, one of the policy's sample size and one of the target's, resampled from the target's own samples: the TV
that sampling alone gives, which a policy cannot beat. For a target drawn as strokes, `stroke_shares` are each
stroke's share of the policy's states on the drawing (those within the radius of a target sample), a state counting
for the stroke of its nearest target sample; the drawing's own are `Target.stroke_weights()`.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

DISTANCE_FLOOR = 1e-12  # duplicate samples give zero kNN distances; a floor keeps their logs finite
FLOOR_DRAWS = 16  # pairs of target draws averaged into the mass TV's floor: its spread is ~1/4 of one draw's
FLOOR_SEED = 0  # the floor is a property of the target and the sample size, the same at every evaluation


def _kl_from_distances(rho: np.ndarray, nu: np.ndarray, d: int, n: int, m: int) -> float:
    """The Wang-Kulkarni-Verdu estimate of KL(p || q) from each p sample's k-th neighbour distance within p (rho)
    and within q (nu); n and m are the sizes of p and q."""
    ratio = np.maximum(nu, DISTANCE_FLOOR) / np.maximum(rho, DISTANCE_FLOOR)
    return float(d * np.mean(np.log(ratio)) + np.log(m / (n - 1)))


def _check_sizes(n: int, m: int, k: int) -> None:
    if n <= k or m < k:
        raise ValueError(f"kNN KL needs more than k={k} samples on each side, got {n} and {m}")


def grid_cells(points: np.ndarray, cell: float) -> np.ndarray:
    """Each point's cell [N, d] int64 on the grid of side `cell` anchored at the origin."""
    return np.floor(np.asarray(points, np.float64) / cell).astype(np.int64)


def _cell_ids(cells: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(each row's cell id [N], each cell's count) for integer cells [N, d]; ids number the distinct cells."""
    lo, span = cells.min(0), cells.max(0) - cells.min(0) + 1
    if np.prod(span.astype(float)) < 2.0**62:  # one int64 key per cell: a 1-D unique is 100x faster than axis=0
        keys = np.ravel_multi_index(tuple((cells - lo).T), tuple(span))
        _, ids, counts = np.unique(keys, return_inverse=True, return_counts=True)
    else:
        _, ids, counts = np.unique(cells, axis=0, return_inverse=True, return_counts=True)
    return ids.reshape(-1), counts


def _tv_of_counts(a: np.ndarray, b: np.ndarray) -> float:
    """Total variation between two histograms given as counts over the same cells."""
    return float(0.5 * np.abs(a / a.sum() - b / b.sum()).sum())


def mass_tv(p: np.ndarray, q: np.ndarray, cell: float) -> float:
    """Total variation between clouds p [N, d] and q [M, d] on the grid of side `cell`: half the sum over cells of
    the difference of their shares of the points (0: equal mass in every cell, 1: no cell shared)."""
    ids, counts = _cell_ids(np.concatenate([grid_cells(p, cell), grid_cells(q, cell)]))
    bins = len(counts)
    return _tv_of_counts(np.bincount(ids[:len(p)], minlength=bins), np.bincount(ids[len(p):], minlength=bins))


def mass_tv_floor(q: np.ndarray, cell: float, n: int, draws: int = FLOOR_DRAWS, seed: int = FLOOR_SEED) -> float:
    """The mass TV between two independent draws of the target q [M, d], of n and of M points, resampled (with
    replacement) from q itself; the mean over `draws` pairs. What `mass_tv(policy, q)` would be for a policy whose
    n states were drawn from the target. Resampling q's own cells misses the target's mass in cells q left
    empty, so where many cells hold few samples it reads a little low (a 3-D Gaussian at cells of a fifth of its
    std: 0.135 against 0.153 from fresh draws; the drawings of benchmarks/user_drawings.py: within 0.003)."""
    counts = _cell_ids(grid_cells(q, cell))[1]
    shares, rng = counts / counts.sum(), np.random.default_rng(seed)
    return float(np.mean([_tv_of_counts(rng.multinomial(n, shares), rng.multinomial(len(q), shares))
                          for _ in range(draws)]))


def stroke_shares(nearest_labels: np.ndarray, on_drawing: np.ndarray, strokes: int) -> np.ndarray:
    """Each stroke's share [strokes] of the policy states on the drawing, from each state's nearest target sample's
    stroke and whether the state is on the drawing; zeros when none is."""
    counts = np.bincount(nearest_labels[on_drawing], minlength=strokes)
    return counts / max(int(counts.sum()), 1)


class TargetIndex:
    """A target cloud ready to be compared with many policy clouds: its KD-tree and each sample's k-th neighbour
    distance among the other samples, computed once; the mass TV's floor once per policy sample size.
    `stroke_labels` [M] int and `stroke_names` (a drawn target's, see `smm_studio.targets.Target`) add
    each stroke's share of the policy's states to the metrics."""

    def __init__(self, target: np.ndarray, k: int = 5, stroke_labels: np.ndarray | None = None,
                 stroke_names: tuple[str, ...] | None = None):
        self.target = np.asarray(target, np.float64)
        self.k = k
        self.tree = cKDTree(self.target)
        self.self_kth = self.tree.query(self.target, k=[k + 1], workers=1)[0][:, 0]
        if (stroke_labels is None) != (stroke_names is None):
            raise ValueError("stroke labels and stroke names come together")
        self.stroke_labels, self.stroke_names = stroke_labels, stroke_names
        self._floors: dict[tuple[int, float], float] = {}

    def mass_floor(self, n: int, radius: float) -> float:
        """`mass_tv_floor` of the target for n policy states, cached: evaluations of a run share n."""
        if (n, radius) not in self._floors:
            self._floors[(n, radius)] = mass_tv_floor(self.target, radius, n)
        return self._floors[(n, radius)]

    def metrics(self, policy: np.ndarray, radius: float) -> dict:
        """Every metric of a policy cloud [N, d], keyed as they appear in metrics.jsonl:
        precision (fraction of policy states within `radius` of a target sample), recall (fraction of target samples
        within `radius` of a policy state), kNN KL both ways (nats), Chamfer (mean nearest-neighbour distance,
        averaged over both directions), the mass TV on cells of side `radius` with its floor (module docstring),
        and for a target with stroke labels `stroke_shares` {stroke name: share}."""
        policy = np.asarray(policy, np.float64)
        n, m, k, d = len(policy), len(self.target), self.k, self.target.shape[1]
        if not radius > 0:
            raise ValueError(f"the metric radius must be positive (it is the mass grid's cell), got {radius}")
        _check_sizes(n, m, k)
        _check_sizes(m, n, k)
        policy_tree = cKDTree(policy)
        to_target, nearest = self.tree.query(policy, k=[1, k], workers=1)  # [N, 2]: nearest and k-th target sample
        to_policy = policy_tree.query(self.target, k=[1, k], workers=1)[0]  # [M, 2]
        policy_kth = policy_tree.query(policy, k=[k + 1], workers=1)[0][:, 0]
        on_target = to_target[:, 0] <= radius
        out = {
            "precision": float(np.mean(on_target)),
            "recall": float(np.mean(to_policy[:, 0] <= radius)),
            "radius": radius,
            "kl_policy_target": _kl_from_distances(policy_kth, to_target[:, 1], d, n, m),
            "kl_target_policy": _kl_from_distances(self.self_kth, to_policy[:, 1], d, m, n),
            "chamfer": float(0.5 * (to_target[:, 0].mean() + to_policy[:, 0].mean())),
            "mass_tv": mass_tv(policy, self.target, radius),
            "mass_tv_floor": self.mass_floor(n, radius),
        }
        if self.stroke_labels is not None:
            out["stroke_shares"] = self._shares(nearest[:, 0], on_target)
        return out

    def stroke_shares(self, policy: np.ndarray, radius: float) -> dict[str, float]:
        """Only `metrics(policy, radius)["stroke_shares"]`, for a target with stroke labels."""
        if self.stroke_labels is None:
            raise ValueError("this target has no stroke labels")
        distance, nearest = self.tree.query(np.asarray(policy, np.float64), k=1, workers=1)
        return self._shares(nearest, distance <= radius)

    def _shares(self, nearest: np.ndarray, on_target: np.ndarray) -> dict[str, float]:
        shares = stroke_shares(self.stroke_labels[nearest], on_target, len(self.stroke_names))
        return {name: float(s) for name, s in zip(self.stroke_names, shares)}


def knn_kl(p: np.ndarray, q: np.ndarray, k: int = 5) -> float:
    """KL(p || q) by the Wang-Kulkarni-Verdu k-nearest-neighbour estimator (nats): `kl_policy_target` of
    `TargetIndex(q, k).metrics(p, ...)`, the estimate every evaluation makes (it does not depend on the radius)."""
    return TargetIndex(q, k).metrics(p, radius=1.0)["kl_policy_target"]


def match_metrics(target: np.ndarray, policy: np.ndarray, radius: float, k: int = 5,
                  stroke_labels: np.ndarray | None = None, stroke_names: tuple[str, ...] | None = None) -> dict:
    """Every metric at once for a single comparison (see `TargetIndex.metrics`)."""
    return TargetIndex(target, k, stroke_labels, stroke_names).metrics(policy, radius)


def match_score(row: dict) -> float:
    """How well an evaluation (a metrics row) matched, higher is better: minus the kNN KL divergences both ways, so
    the mass of the policy's marginal counts, not only where it reaches. Precision and recall at a radius see
    support alone: a Pusher Push policy that ends at the goal in a quarter of its episodes covers the goal's dwell
    samples as well as one that always does (push success follows this score more closely than min(precision,
    recall) over two 30-minute runs: docs/history/pusher-push.md). The one match score: a sweep's "score" and
    its plot, and what ranks a run's evaluations for its best policy after the task's own figure where the env has
    one (envs.evaluation_rank)."""
    return -(row["kl_target_policy"] + row["kl_policy_target"])
