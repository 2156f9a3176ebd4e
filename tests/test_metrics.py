import numpy as np
import pytest

from smm_studio.metrics import TargetIndex, knn_kl, mass_tv, mass_tv_floor, match_metrics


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
    m = match_metrics(target, policy, radius=1.0, k=1)
    precision, recall = m["precision"], m["recall"]
    assert precision == pytest.approx(3 / 4)  # (5, 5) is far from both targets
    assert recall == pytest.approx(1 / 2)  # nobody visits (10, 0)


def test_chamfer_is_zero_for_identical_clouds_and_grows_with_offset():
    rng = np.random.default_rng(2)
    a = rng.normal(size=(500, 2))
    index = TargetIndex(a)
    chamfer = {shift: index.metrics(a + [shift, 0.0], radius=0.1)["chamfer"] for shift in (0.0, 1.0, 3.0)}
    assert chamfer[0.0] == 0.0
    assert chamfer[3.0] > chamfer[1.0] > 0.0


def test_a_target_index_gives_the_brute_force_metrics_at_every_evaluation():
    rng = np.random.default_rng(4)
    target = rng.normal(size=(400, 3))
    index = TargetIndex(target, k=4)
    for shift in (0.0, 0.7):  # one index, two policy clouds
        policy = rng.normal(size=(250, 3)) * 1.3 + shift
        distances = np.linalg.norm(policy[:, None] - target[None], axis=-1)  # [policy, target]
        m = index.metrics(policy, radius=0.3)
        assert m["precision"] == pytest.approx(np.mean(distances.min(1) <= 0.3))
        assert m["recall"] == pytest.approx(np.mean(distances.min(0) <= 0.3))
        assert m["chamfer"] == pytest.approx(0.5 * (distances.min(1).mean() + distances.min(0).mean()))
        within_policy = np.linalg.norm(policy[:, None] - policy[None], axis=-1)
        within_target = np.linalg.norm(target[:, None] - target[None], axis=-1)
        # 4th neighbour: index 4 within a cloud (index 0 is the point itself), index 3 in the other cloud.
        kl_pt = 3 * np.mean(np.log(np.sort(distances, 1)[:, 3] / np.sort(within_policy, 1)[:, 4])) + np.log(400 / 249)
        kl_tp = 3 * np.mean(np.log(np.sort(distances, 0)[3] / np.sort(within_target, 1)[:, 4])) + np.log(250 / 399)
        assert m["kl_policy_target"] == pytest.approx(kl_pt)
        assert m["kl_target_policy"] == pytest.approx(kl_tp)


def test_match_metrics_keys():
    rng = np.random.default_rng(3)
    m = match_metrics(rng.normal(size=(300, 2)), rng.normal(size=(300, 2)), radius=0.5, k=3)
    assert set(m) == {"precision", "recall", "radius", "kl_policy_target", "kl_target_policy", "chamfer", "mass_tv",
                      "mass_tv_floor"}


def test_knn_kl_refuses_too_few_samples():
    with pytest.raises(ValueError, match="more than k"):
        knn_kl(np.zeros((3, 2)), np.zeros((10, 2)), k=5)


def _push_rollout(object_end: np.ndarray, steps: int = 200) -> np.ndarray:
    """One hand-built Pusher Push episode [steps, 5]: the tip reaches the object at (0.5, -0.3), then pushes it in
    a straight line to `object_end` (the tip just behind it)."""
    object_start = np.array([0.5, -0.3])
    rollout = np.zeros((steps, 5))
    w = np.linspace(0, 1, steps // 2)[:, None]
    rollout[: steps // 2, :3] = (1 - w) * np.array([0.821, -0.6, 0.0]) + w * [*object_start, -0.275]
    rollout[: steps // 2, 3:5] = object_start
    obj = (1 - w) * object_start + w * object_end
    rollout[steps // 2 :, 3:5] = obj
    rollout[steps // 2 :, :2] = obj - 0.03 * (object_end - object_start) / np.linalg.norm(object_end - object_start)
    rollout[steps // 2 :, 2] = -0.275
    return rollout


def test_pusher_push_success_of_hand_built_pushes():
    from smm_studio.envs.pusher import GOAL_XY, push_measures

    goal = np.array(GOAL_XY)
    at_goal = _push_rollout(goal)
    short = _push_rollout(goal + [0.0, -0.09])  # within 0.1 but not the released code's 0.08
    halfway = _push_rollout((goal + [0.5, -0.3]) / 2)
    assert push_measures(at_goal[None]) == {"push_success": 1.0, "push_success_8cm": 1.0,
                                            "final_object_goal_distance": pytest.approx(0.0, abs=1e-12)}
    assert push_measures(halfway[None]) == {"push_success": 0.0, "push_success_8cm": 0.0,
                                            "final_object_goal_distance": pytest.approx(np.hypot(0.05, 0.25) / 2)}
    both = push_measures(np.stack([at_goal, short, halfway, halfway]))
    assert both["push_success"] == 0.5 and both["push_success_8cm"] == 0.25
    # Only where the object ends counts: passing the goal and leaving it again is not a push.
    overshoot = _push_rollout(goal + [-0.05, 0.25])
    assert np.min(np.linalg.norm(overshoot[:, 3:5] - goal, axis=1)) < 0.01
    assert push_measures(overshoot[None])["push_success"] == 0.0


def test_fetch_block_inside_and_outside_the_box():
    from smm_studio.envs.fetch import BOX_CELL, BOX_LOW, TABLE_CENTER, box_measures

    episode = np.zeros((1, 200, 4))
    # 150 states on a line inside the box through 15 cells (outside the hole), then 50 states off the table edge.
    inside = BOX_LOW + BOX_CELL * (np.array([0.5, 0.5]) + np.c_[np.repeat(np.arange(15), 10), np.zeros(150)])
    episode[0, :150, :2] = inside
    episode[0, 150:, :2] = np.array(TABLE_CENTER) + [0.5, 0.0]
    episode[..., 2:] = episode[..., :2] + [0.05, 0.0]
    m = box_measures(episode)
    assert m["block_in_box"] == 0.75
    support_cells = 18 * 25 - np.pi * 0.08**2 / BOX_CELL**2  # the box's cells less the hole's area in cells
    assert m["box_cells_visited"] == pytest.approx(15 / support_cells, rel=0.03)


def test_fetch_coverage_counts_cells_of_the_box_minus_the_hole():
    from smm_studio.envs.fetch import BOX_HIGH, BOX_LOW, box_measures

    rng = np.random.default_rng(0)
    everywhere = rng.uniform(BOX_LOW, BOX_HIGH, size=(50, 400, 2))
    full = box_measures(np.concatenate([everywhere, everywhere], axis=-1))
    assert full["box_cells_visited"] > 0.99 and full["block_in_box"] == 1.0
    outside = box_measures(np.full((2, 5, 4), 10.0))
    assert outside == {"box_cells_visited": 0.0, "block_in_box": 0.0}


def test_mass_tv_is_zero_for_equal_mass_and_one_for_disjoint_clouds():
    rng = np.random.default_rng(5)
    a = rng.uniform(0, 10, size=(2000, 2))
    assert mass_tv(a, a, 1.0) == 0.0
    assert mass_tv(a, a[rng.permutation(2000)][:1000], 1.0) < 0.2  # a subsample: cells in the same proportions
    assert mass_tv(a, a + [20.0, 0.0], 1.0) == 1.0  # shifted by more than the cloud's width: no cell shared


def test_mass_tv_of_a_known_split_and_a_reweighting():
    left, right = np.full((1, 2), 0.5), np.full((1, 2), 3.5)  # the centres of cells (0, 0) and (3, 3)
    cloud = lambda n_left, n_right: np.concatenate([np.repeat(left, n_left, 0), np.repeat(right, n_right, 0)])
    assert mass_tv(cloud(100, 0), cloud(50, 50), 1.0) == pytest.approx(0.5)  # half the mass moved
    assert mass_tv(cloud(75, 25), cloud(500, 500), 1.0) == pytest.approx(0.25)  # 75/25 against 50/50, any sizes
    assert mass_tv(cloud(75, 25), cloud(75, 25) + 0.4, 1.0) == 0.0  # moved within its cells
    assert mass_tv(cloud(75, 25), cloud(75, 25) + 0.6, 1.0) == 1.0  # moved into the next cells


def test_mass_tv_floor_is_the_tv_of_fresh_draws_and_falls_with_the_sample_size():
    rng = np.random.default_rng(6)
    draw = lambda n: np.c_[rng.uniform(-10, 10, n), rng.normal(size=n)]  # a band, cells of side 1
    target = draw(4000)
    floor = mass_tv_floor(target, 1.0, 3000)
    fresh = np.mean([mass_tv(draw(3000), target, 1.0) for _ in range(8)])
    assert floor == pytest.approx(fresh, rel=0.1)
    assert mass_tv_floor(target, 1.0, 300) > 2 * floor


def test_the_index_reports_the_mass_tv_and_its_floor():
    rng = np.random.default_rng(7)
    target = rng.normal(size=(3000, 2))
    index = TargetIndex(target)
    policy = rng.normal(size=(2000, 2)) + [0.5, 0.0]
    m = index.metrics(policy, radius=0.5)
    assert m["mass_tv"] == mass_tv(policy, target, 0.5)
    assert m["mass_tv_floor"] == mass_tv_floor(target, 0.5, 2000)
    assert m["mass_tv"] > 2 * m["mass_tv_floor"]  # half a std off: well above sampling noise
    assert "stroke_shares" not in m


def test_stroke_shares_count_the_states_on_the_drawing_by_their_nearest_stroke():
    target = np.array([[0.0, 0.0], [0.2, 0.0], [10.0, 0.0]])
    labels = np.array([0, 0, 1])
    policy = np.r_[np.zeros((30, 2)), np.full((10, 2), [10.1, 0.0]), np.full((10, 2), 5.0)]
    m = match_metrics(target, policy, radius=1.0, k=1, stroke_labels=labels, stroke_names=("left", "right"))
    assert m["stroke_shares"] == {"left": pytest.approx(0.75), "right": pytest.approx(0.25)}
    assert m["precision"] == pytest.approx(0.8)  # the 10 states at (5, 5) are on no stroke, so in no share
    off = match_metrics(target, np.full((10, 2), 5.0), radius=1.0, k=1, stroke_labels=labels,
                        stroke_names=("left", "right"))
    assert off["stroke_shares"] == {"left": 0.0, "right": 0.0}
    index = TargetIndex(target, k=1, stroke_labels=labels, stroke_names=("left", "right"))
    assert index.stroke_shares(policy, 1.0) == m["stroke_shares"]
    with pytest.raises(ValueError, match="together"):
        TargetIndex(target, stroke_labels=labels)


def test_the_radius_must_be_positive():
    with pytest.raises(ValueError, match="radius"):
        match_metrics(np.zeros((10, 2)), np.zeros((10, 2)), radius=0.0)
