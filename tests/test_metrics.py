import numpy as np
import pytest

from smm_studio.metrics import chamfer, knn_kl, match_metrics, precision_recall


def gaussian_kl(m1, s1, m2, s2):
    """KL(N(m1, s1^2 I) || N(m2, s2^2 I)) in 2-D."""
    d = 2
    return d * np.log(s2 / s1) + (d * s1**2 + np.sum((np.asarray(m1) - m2) ** 2)) / (2 * s2**2) - d / 2


@pytest.mark.parametrize("k", [1, 5])
def test_knn_kl_matches_closed_form_both_ways(k):
    rng = np.random.default_rng(0)
    p = rng.normal(size=(20000, 2))
    q = rng.normal(size=(20000, 2)) * 1.2 + [1.0, 0.0]
    assert knn_kl(p, q, k) == pytest.approx(gaussian_kl([0, 0], 1.0, [1, 0], 1.2), abs=0.03)
    # The estimator converges slowly where the first density has the heavier tails: a looser bound that way.
    assert knn_kl(q, p, k) == pytest.approx(gaussian_kl([1, 0], 1.2, [0, 0], 1.0), abs=0.08)


def test_knn_kl_of_a_distribution_with_itself_is_near_zero():
    rng = np.random.default_rng(1)
    assert abs(knn_kl(rng.normal(size=(5000, 3)), rng.normal(size=(5000, 3)))) < 0.05


def test_precision_and_recall_count_points_within_the_radius():
    target = np.array([[0.0, 0.0], [10.0, 0.0]])
    policy = np.array([[0.5, 0.0], [0.0, 0.9], [5.0, 5.0], [0.2, 0.2]])
    precision, recall = precision_recall(target, policy, radius=1.0)
    assert precision == pytest.approx(3 / 4)  # (5, 5) is far from both targets
    assert recall == pytest.approx(1 / 2)  # nobody visits (10, 0)


def test_chamfer_is_zero_for_identical_clouds_and_grows_with_offset():
    rng = np.random.default_rng(2)
    a = rng.normal(size=(500, 2))
    assert chamfer(a, a) == 0.0
    assert chamfer(a, a + [3.0, 0.0]) > chamfer(a, a + [1.0, 0.0]) > 0.0


def test_match_metrics_keys():
    rng = np.random.default_rng(3)
    m = match_metrics(rng.normal(size=(300, 2)), rng.normal(size=(300, 2)), radius=0.5, k=3)
    assert set(m) == {"precision", "recall", "radius", "kl_policy_target", "kl_target_policy", "chamfer"}


def test_knn_kl_refuses_too_few_samples():
    with pytest.raises(ValueError, match="more than k"):
        knn_kl(np.zeros((3, 2)), np.zeros((10, 2)), k=5)


def test_pusher_push_success_counts_final_object_positions_near_the_goal():
    from smm_studio.task_metrics import PUSHER_GOAL, pusher_push

    rollouts = np.zeros((4, 10, 5))
    rollouts[:, -1, 3:5] = PUSHER_GOAL + np.array([[0.0, 0.0], [0.05, 0.0], [0.2, 0.0], [0.0, -0.5]])
    assert pusher_push(rollouts)["push_success"] == 0.5


def test_fetch_coverage_counts_cells_of_the_box_minus_the_hole():
    from smm_studio.task_metrics import FETCH_BOX_HIGH, FETCH_BOX_LOW, fetch_push

    rng = np.random.default_rng(0)
    everywhere = rng.uniform(FETCH_BOX_LOW, FETCH_BOX_HIGH, size=(50, 400, 2))
    full = fetch_push(np.concatenate([everywhere, everywhere], axis=-1))
    assert full["box_cells_visited"] > 0.99 and full["block_in_box"] == 1.0
    outside = fetch_push(np.full((2, 5, 4), 10.0))
    assert outside == {"box_cells_visited": 0.0, "block_in_box": 0.0}
