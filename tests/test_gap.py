"""The gap metrics and the transfer statistics against values worked out by hand (numpy only, fast)."""

import numpy as np
import pytest

from s2r.gap import frechet, kid, mmrv, pearson, spearman


def test_frechet_of_two_gaussians_with_known_moments():
    # ||(3, 4)||^2 + tr(I + 4I - 2 (I 4I)^1/2) = 25 + (2 + 8 - 8) = 27
    assert frechet(np.zeros(2), np.eye(2), np.array([3.0, 4.0]), 4 * np.eye(2)) == pytest.approx(27.0)
    # non-diagonal, same rotation for both: the 1-D formula per principal axis, (s1 - s2)^2 summed: (1-2)^2 + (3-1)^2
    r = np.array([[np.cos(0.3), -np.sin(0.3)], [np.sin(0.3), np.cos(0.3)]])
    c1, c2 = r @ np.diag([1.0, 9.0]) @ r.T, r @ np.diag([4.0, 1.0]) @ r.T
    assert frechet(np.zeros(2), c1, np.zeros(2), c2) == pytest.approx(1.0 + 4.0)
    assert frechet(np.ones(3), np.eye(3), np.ones(3), np.eye(3)) == pytest.approx(0.0, abs=1e-9)


def test_kid_is_near_zero_within_a_distribution_and_clearly_above_it_for_a_shift():
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(400, 8)), rng.normal(size=(400, 8))
    same, same_std = kid(a, b)
    shifted, _ = kid(a, b + 1.0)
    assert abs(same) < 3 * same_std + 0.01
    assert shifted > 20 * max(abs(same), same_std)
    assert np.isnan(kid(a[:1], b)[0])  # one frame: undefined


def test_pearson_spearman_and_mmrv_on_small_tables():
    assert pearson([1, 2, 3], [2, 4, 7]) == pytest.approx(5 / np.sqrt(2 * 38 / 3))  # 0.9934
    proxy, success = [0.9, 0.5, 0.7, 0.1], [0.8, 0.6, 0.4, 0.2]
    # ranks (4, 2, 3, 1) vs (4, 3, 2, 1): sum d^2 = 2, rho = 1 - 6 * 2 / (4 * 15)
    assert spearman(proxy, success) == pytest.approx(0.8)
    # the one misordered pair is (1, 2), apart by 0.2 in success: worst violations (0, .2, .2, 0) -> mean 0.1
    assert mmrv(proxy, success) == pytest.approx(0.1)
    assert mmrv(success, success) == 0.0
    # SimplerEnv's strict comparison: a proxy tie between 0.5 and 0.3 is a violation of the better one only
    assert mmrv([1.0, 1.0], [0.5, 0.3]) == pytest.approx(0.1)
    assert spearman([1, 1, 2], [1, 2, 3]) == pytest.approx(np.sqrt(3) / 2)  # ties share rank 1.5
    assert np.isnan(pearson([1, 1], [1, 2]))


def test_action_gap_is_in_sim_standard_deviations_with_a_floor():
    from s2r.gap.metrics import ACTION_STD_FLOOR, action_gap

    rng = np.random.default_rng(0)
    sim = np.stack([rng.normal(0, 0.5, 4000), np.ones(4000)], 1)  # the second dimension never moves in sim
    real = np.stack([rng.normal(0.5, 0.5, 4000), np.full(4000, 0.9)], 1)
    g = action_gap(real, sim, ["dx", "gripper"])["w1_over_sim_std"]
    assert g["dx"] == pytest.approx(1.0, abs=0.05)  # a shift of one sim std
    assert g["gripper"] == pytest.approx(0.1 / ACTION_STD_FLOOR, rel=1e-6)  # 2, not 10^5


def test_open_loop_agreement_counts_misses_by_hand():
    from s2r.gap.metrics import open_loop_agreement

    scale = np.array([0.15] * 3 + [-0.5] * 3 + [1.0])
    logged = np.zeros((4, 7))
    logged[:, -1] = [1, 1, -1, -1]
    policy = logged.copy()
    policy[1, :3] = [0.006, 0.008, 0.0]  # 1 cm off: not a miss (the tolerance is strict)
    policy[2, 0] = 0.03  # 3 cm off: a miss
    policy[3, -1] = 1.0  # opens where the log closes: a miss
    ole = open_loop_agreement(policy, logged, scale)
    assert ole["position_error_m"] == pytest.approx((0.01 + 0.03) / 4)
    assert ole["gripper_disagreement"] == pytest.approx(0.25)
    assert ole["miss_fraction"] == pytest.approx(0.5)
    # the per-dimension error is in normalized units: dx's errors 0.006 and 0.03 over 0.15, gripper's 2 over 1
    assert ole["per_dim"][0] == pytest.approx((0.04 + 0.2) / 4) and ole["per_dim"][-1] == pytest.approx(0.5)
    # the slide: frame 1 keeps the gripper open and the log closes it at frame 2; it erred 1 cm, within tolerance
    assert ole["slide_frames"] == 1
    assert ole["slide_error_m"] == pytest.approx(0.01) and ole["slide_miss_fraction"] == 0.0


def test_slide_frames_are_the_open_commands_before_a_close():
    from s2r.gap.metrics import open_loop_agreement, slide_frames

    # two logged episodes back to back: open open close | open close close (retries: close, open, close)
    g = np.array([1, 1, -1, 1, -1, -1, 1, -1])
    assert slide_frames(g).tolist() == [False, True, False, True, False, False, True, False]
    scale = np.array([0.15] * 3 + [-0.5] * 3 + [1.0])
    logged = np.zeros((8, 7))
    logged[:, -1] = g
    policy = logged.copy()
    policy[0, 0] = 0.05  # far off at the approach: not a slide frame
    policy[3, 1] = 0.02  # 2 cm off on a slide: a slide miss
    ole = open_loop_agreement(policy, logged, scale)
    assert ole["slide_error_m"] == pytest.approx(0.02 / 3) and ole["slide_miss_fraction"] == pytest.approx(1 / 3)
    assert ole["miss_fraction"] == pytest.approx(2 / 8)
    no_close = open_loop_agreement(policy[:2], logged[:2], scale)  # a log that never closes has no slide
    assert no_close["slide_frames"] == 0 and no_close["slide_error_m"] is None


def test_premature_closes_count_the_open_frames_before_the_slide_by_hand():
    from s2r.gap.metrics import open_loop_agreement

    scale = np.array([0.15] * 3 + [-0.5] * 3 + [1.0])
    logged = np.zeros((6, 7))
    logged[:, -1] = [1, 1, 1, 1, -1, -1]  # frame 3 is the slide: closing there is one step early, not counted
    policy = logged.copy()
    policy[1, -1] = policy[3, -1] = -1.0  # closes on air at frame 1, and at the slide
    policy[5, -1] = 1.0  # opens where the log closes: a miss, not a premature close
    views = np.repeat(policy[:, None], 2, axis=1)
    views[2, 1, -1] = -1.0  # a perturbed copy closes at frame 2
    ole = open_loop_agreement(policy, logged, scale, views=views)
    assert ole["premature_close_fraction"] == pytest.approx(1 / 3)  # frames 0-2 are open before the slide
    assert ole["tta_premature_close_fraction"] == pytest.approx(2 / 3)
    assert open_loop_agreement(policy, logged, scale)["tta_premature_close_fraction"] is None
    assert open_loop_agreement(policy[4:], logged[4:], scale)["premature_close_fraction"] is None  # never open


def test_the_misses_weighted_by_what_the_closed_loop_corrects():
    """rel_miss_fraction: 1 cm plus 20% of the commanded move (a 2 cm error on a 15 cm move is looked at again from
    nearer; on a 3 cm slide it is a miss); late_miss_fraction: the frames from the slide on (slide, close, lift);
    early_miss_fraction: the frames before it; weighted_miss_<w>: late + w * early."""
    from s2r.gap.calibration import gap_values
    from s2r.gap.metrics import open_loop_agreement

    scale = np.array([0.15] * 3 + [-0.5] * 3 + [1.0])
    logged = np.zeros((4, 7))
    logged[:, 2] = [-0.15, -0.03, 0.0, 0.08]  # descend, slide, close, lift
    logged[:, -1] = [1, 1, -1, -1]
    policy = logged.copy()
    policy[0, 0] = 0.02  # 2 cm off on the 15 cm descent: within 1 + 3 cm
    policy[1, 0] = 0.02  # 2 cm off on the 3 cm slide: beyond 1 + 0.6 cm
    ole = open_loop_agreement(policy, logged, scale)
    assert ole["miss_fraction"] == pytest.approx(2 / 4)
    assert ole["rel_miss_fraction"] == pytest.approx(1 / 4)
    assert ole["late_miss_fraction"] == pytest.approx(1 / 3)  # the slide of slide, close and lift
    assert ole["early_miss_fraction"] == pytest.approx(1.0)  # the descent, 2 cm off
    v = gap_values(dict(open_loop_error=ole))
    assert v["weighted_miss_0.0"] == pytest.approx(1 / 3) and v["weighted_miss_0.5"] == pytest.approx(1 / 3 + 0.5)
    assert v["weighted_miss_1.0"] == pytest.approx(4 / 3)
    never = open_loop_agreement(policy[:1], logged[:1], scale)  # no slide, no close: no late frames
    assert never["late_miss_fraction"] is None and never["early_miss_fraction"] == pytest.approx(1.0)
    assert gap_values(dict(open_loop_error=never))["weighted_miss_0.5"] is None


def test_pad_misses_resolve_the_error_on_the_gripper_axes_by_hand():
    """A pad miss: > 1 cm across the pads (tcp x) or in height (tcp z), > CLOSING_SLACK_M along the closing axis
    (tcp y), with the tcp's orientation from the frame's joint states; frames without one are not counted."""
    from s2r.contract import GRIPPER
    from s2r.gap.calibration import gap_values
    from s2r.gap.metrics import CLOSING_SLACK_M, open_loop_agreement, pad_misses

    assert CLOSING_SLACK_M == pytest.approx((GRIPPER.stroke - 0.02) / 2)  # 3.25 cm each side of a 2 cm dice
    down = np.array([0.0, 1.0, 0.0, 0.0])  # tcp pointing down: x along base x, y along -y, z along -z
    yawed = np.array([0.0, np.cos(np.pi / 4), np.sin(np.pi / 4), 0.0])  # the same, turned 90 deg about base z
    err = np.array([[0.02, 0.0, 0.0], [0.0, 0.02, 0.0], [0.0, 0.0, 0.015], [0.0, 0.04, 0.0]])
    assert pad_misses(err, np.repeat(down[None], 4, 0)).tolist() == [True, False, True, True]
    # yawed by 90 deg, base x is the closing axis: 2 cm there is closed away, 2 cm along base y is across the pads
    assert pad_misses(err[:2], np.repeat(yawed[None], 2, 0)).tolist() == [False, True]

    scale = np.array([0.15] * 3 + [-0.5] * 3 + [1.0])
    logged = np.zeros((4, 7))
    logged[:, -1] = [1, 1, -1, -1]  # approach, slide, close, lift
    policy = logged.copy()
    policy[0, 1] = 0.02  # along the closing axis: an isotropic miss, not a pad miss
    policy[1, 0] = 0.02  # across the pads on the slide: both
    policy[3, 1] = 0.02  # along the closing axis on a frame without joint states
    quat = np.repeat(down[None], 4, 0)
    quat[3] = np.nan
    ole = open_loop_agreement(policy, logged, scale, tcp_quat=quat)
    assert ole["miss_fraction"] == pytest.approx(3 / 4) and ole["late_miss_fraction"] == pytest.approx(2 / 3)
    assert ole["pad_miss_fraction"] == pytest.approx(1 / 3)  # of the 3 frames with joint states
    assert ole["late_pad_miss_fraction"] == pytest.approx(1 / 2) and ole["early_pad_miss_fraction"] == 0.0
    v = gap_values(dict(open_loop_error=ole))
    assert v["weighted_pad_miss_0.5"] == pytest.approx(0.5) and v["weighted_pad_miss_1.0"] == pytest.approx(0.5)
    # the pad excess, log2 of the error over its axis's tolerance beyond 1: 2 cm across the pads is one doubling,
    # 2 cm along the closing axis (0.62 of its slack) none
    assert ole["pad_excess"] == pytest.approx(1 / 3) and ole["late_pad_excess"] == pytest.approx(1 / 2)
    assert ole["early_pad_excess"] == 0.0 and v["weighted_pad_excess_0.5"] == pytest.approx(0.5)
    far = policy.copy()
    far[1, 0], far[2, -1] = 0.08, 1.0  # 8 cm across the pads (three doublings), and the close left open (one)
    assert open_loop_agreement(far, logged, scale, tcp_quat=quat)["late_pad_excess"] == pytest.approx((3 + 1) / 2)
    blind = open_loop_agreement(policy, logged, scale)  # no joint states at all: no pad misses, said as None
    assert blind["pad_miss_fraction"] is None
    assert gap_values(dict(open_loop_error=blind))["weighted_pad_miss_0.5"] is None


def test_the_rank_ceiling_is_what_the_binomial_noise_of_the_successes_leaves_to_rank():
    from s2r.gap.validation import rank_ceiling

    # var (ddof 1) of (0.2, 0.5, 0.8) = 0.09; noise = mean p(1-p) / (n - 1) = (0.16 + 0.25 + 0.16) / 3 / 100
    c = rank_ceiling([0.2, 0.5, 0.8], [101, 101, 101])
    assert c["reliability"] == pytest.approx(1 - 0.0019 / 0.09) and c["noise_sd"] == pytest.approx(0.0019 ** 0.5)
    assert c["median_rho"] == pytest.approx(1.0) and c["reaches"] > 0.99  # 30 points apart: never misordered
    # six domains within 7 points at 100 episodes: a spread that binomial noise (sd ~0.05) makes by itself
    flat = rank_ceiling([0.55, 0.60, 0.50, 0.58, 0.52, 0.57], [100] * 6)
    assert flat["reliability"] == 0.0 and flat["reaches"] == 0.0
    # the same rates spread twice as far apart, at 1,000 episodes each: the ceiling rises past the bar
    wide = rank_ceiling([0.45, 0.65, 0.35, 0.61, 0.39, 0.59], [1000] * 6)
    assert wide["reliability"] > 0.9 and wide["reaches"] > 0.5
    assert rank_ceiling([0.5, 0.6], [100, 100])["median_rho"] is None  # two domains: nothing to rank


def test_the_held_out_predictions_rank_each_policy_by_hand():
    """held_out_ranks: Spearman rho of a policy's held-out predictions with its measured successes, by hand."""
    from s2r.gap.calibration import held_out_ranks

    measured = {"a": [0.8, 0.6, 0.4, 0.2], "b": [0.0, 0.0, 0.0, 0.0], "c": [0.9, 0.5, 0.3, 0.1]}
    # a: the last two swapped, d = (0, 0, 1, 1): rho = 1 - 6 * 2 / (4 * 15) = 0.8; b: every episode failed, no
    # order; c: two of its four refused, too few to rank
    predicted = {"a": [0.7, 0.65, 0.3, 0.35], "b": [0.1, 0.2, 0.3, 0.4], "c": [0.8, None, None, 0.2]}
    pairs = [dict(policy=k, domain=f"d{i}", success_rate=v, episodes=100) for k, vs in measured.items()
             for i, v in enumerate(vs)]
    preds = [dict(policy=k, domain=f"d{i}", measured=measured[k][i], predicted=v) for k, vs in predicted.items()
             for i, v in enumerate(vs)]
    assert held_out_ranks(pairs, preds) == {"a": pytest.approx(0.8), "b": None, "c": None}


def test_the_held_out_ceiling_is_the_loop_a_perfect_score_would_run_by_hand():
    """lodo_hit_share: each domain predicted from the least-squares line through the others; rank_ceiling's
    within_10: that loop for the true rates as the score, against binomial re-measurements."""
    from s2r.gap.validation import lodo_hit_share, rank_ceiling

    assert lodo_hit_share([0, 1, 2, 3], [[0.1, 0.3, 0.5, 0.7]]) == 1.0  # on one line: every domain predicted exactly
    # the last domain off the line by 0.2: held out, the others' line says 0.7 (miss); held out, the first is
    # predicted -0.03 -> 0 (hit, 0.10 off), the second 0.329 (hit), the third 0.614 (miss, 0.114 off)
    assert lodo_hit_share([0, 1, 2, 3], [[0.1, 0.3, 0.5, 0.9]]) == 0.5
    # a score with no spread predicts the others' mean (the verdict's no-gap baseline): 0.4 for 0.1, 0.2 for 0.5,
    # 0.3 for 0.3: one hit in three
    assert lodo_hit_share([0, 0, 0], [[0.1, 0.5, 0.3]]) == pytest.approx(1 / 3)
    # twelve domains at one true rate of 0.5, 100 episodes: the held-out rate minus the others' mean has sd
    # 0.05 * sqrt(1 + 1/11) = 0.0522, within 0.10 with probability P(|Z| <= 1.915) = 0.945
    assert 0.92 < rank_ceiling([0.5] * 12, [100] * 12)["within_10"] < 0.97
    assert rank_ceiling([0.0] * 12, [100] * 12)["within_10"] == 1.0  # nothing to miss where every episode fails
    # a perfect score on rates far apart, at 10,000 episodes: the line through the others is the truth
    assert rank_ceiling([0.1, 0.3, 0.5, 0.7, 0.9], [10000] * 5)["within_10"] > 0.99


def test_the_rank_bar_ceiling_is_the_chance_a_perfect_score_ranks_every_policy_with_an_order_at_once():
    """rank_bar_ceiling: the product of the ordered policies' ``reaches``; a policy that fails everywhere has no order
    and is left out, not counted as a certain miss."""
    from s2r.gap.calibration import rank_bar_ceiling, rank_ceilings

    rates = {"wide": [0.1, 0.3, 0.5, 0.7, 0.9, 0.2], "narrow": [0.40, 0.62, 0.50, 0.58, 0.45, 0.66],
             "floor": [0.0] * 6}
    pairs = [dict(policy=k, domain=f"d{i}", success_rate=v, episodes=100) for k, vs in rates.items()
             for i, v in enumerate(vs)]
    c = rank_ceilings(pairs)
    # "narrow" differs by more than noise (has_order) but spans 26 points: a perfect score ranks it at -0.8 in
    # only part of the re-measurements
    assert c["wide"]["reaches"] > 0.99 and 0.5 < c["narrow"]["reaches"] < 0.9 and c["floor"]["reaches"] == 0.0
    assert rank_bar_ceiling(pairs, c) == pytest.approx(c["wide"]["reaches"] * c["narrow"]["reaches"])
    floor = [p for p in pairs if p["policy"] == "floor"]
    assert rank_bar_ceiling(floor, rank_ceilings(floor)) is None  # nothing to rank anywhere


def test_test_time_augmentation_views_and_misses_by_hand():
    """tta_views: a dimmed copy (x0.8, rounded) and a noisy one seeded by each frame's stamp, so a frame gets the
    same noise in any batch; tta_frame_stats: a view misses where its tcp target moves by more than 1 cm or its
    gripper decision flips; the robust pad misses count a frame where the action on it or on any copy misses the
    logged one, weighted late + w * early as the plain ones."""
    from s2r.gap.calibration import gap_values
    from s2r.gap.metrics import TTA_NOISE, tta_frame_stats, tta_summary, tta_views

    imgs = np.full((3, 8, 8, 3), 100, np.uint8)
    imgs[1] = 255
    v = tta_views(imgs, [10, 20, 30])
    assert v["dim"][0].max() == 80 and v["dim"][1].min() == 204
    alone = tta_views(imgs[2:], [30])["noise"][0]
    assert np.array_equal(alone, v["noise"][2]) and not np.array_equal(v["noise"][0], v["noise"][2])
    assert abs(float(v["noise"][0].astype(float).std()) - TTA_NOISE) < 2.0 and v["noise"][1].max() == 255
    base = np.zeros((3, 7))
    base[:, -1] = 1
    noise, dim = base.copy(), base.copy()
    noise[0, 0] = 0.02  # 2 cm: a miss
    noise[1, 1] = 0.005  # 5 mm: no miss
    dim[2, -1] = -1  # the gripper decision flips: a miss
    shift, miss = tta_frame_stats(base, np.stack([noise, dim], 1))  # views in TTA_VIEWS order
    assert np.allclose(shift[:, 0], [0.02, 0.005, 0.0]) and np.allclose(shift[:, 1], 0.0)
    assert miss.tolist() == [[True, False], [False, False], [False, True]]
    s = tta_summary(shift, miss)
    assert s["miss_fraction"] == pytest.approx(2 / 6)
    assert s["per_view"]["noise"]["miss_fraction"] == pytest.approx(1 / 3)
    assert s["shift_m"] == pytest.approx(0.025 / 6)
    assert gap_values(dict(tta=s))["tta_miss_fraction"] == pytest.approx(1 / 3)
    from s2r.gap.metrics import open_loop_agreement

    scale = np.array([0.15] * 3 + [-0.5] * 3 + [1.0])
    logged = np.zeros((4, 7))
    logged[:, 2] = [-0.15, -0.05, 0.0, 0.08]  # approach, slide, close, lift
    logged[:, -1] = [1, 1, -1, -1]
    quat = np.tile([1.0, 0, 0, 0], (4, 1))  # the tcp's axes are the base's: x across the pads
    policy = logged.copy()
    views = np.stack([logged, logged], 1)
    views[1, 0, 0] = 0.02  # the slide's noisy copy 2 cm across the pads: a robust miss
    views[0, 1, 1] = 0.02  # the approach's dim copy 2 cm along the closing axis: inside its slack, no miss
    views[3, 1, -1] = 1  # the lift's dim copy opens the gripper: a robust miss
    ole = open_loop_agreement(policy, logged, scale, tcp_quat=quat, views=views)
    assert ole["pad_miss_fraction"] == 0.0 and ole["tta_pad_miss_fraction"] == pytest.approx(2 / 4)
    assert ole["late_tta_pad_miss_fraction"] == pytest.approx(2 / 3) and ole["early_tta_pad_miss_fraction"] == 0.0
    # graded: the slide's copy 2 cm across the pads is 2x the tolerance (not beyond it): half a miss; the lift's flip
    # a whole one
    assert ole["late_tta_graded_pad_miss"] == pytest.approx((0.5 + 1.0) / 3)
    assert ole["early_tta_graded_pad_miss"] == 0.0
    g = gap_values(dict(open_loop_error=ole, tta=s))
    assert g["weighted_tta_pad_miss_0.5"] == pytest.approx(2 / 3) and g["weighted_pad_miss_0.5"] == 0.0
    assert g["weighted_tta_graded_pad_miss_1.0"] == pytest.approx(0.5)
    assert open_loop_agreement(policy, logged, scale, tcp_quat=quat)["tta_pad_miss_fraction"] is None
    assert gap_values(dict(open_loop_error=dict(late_pad_miss_fraction=0.4, early_pad_miss_fraction=0.6)))[
        "weighted_tta_pad_miss_0.5"] is None  # a replay with --no-tta


def _phase_pairs(policy: str, success, late, early, close=0.0) -> list[dict]:
    """One policy's pairs over domains d0.. with the three parts of the phase mix in their gap (and the metrics
    derived from them, as summarize adds them)."""
    from s2r.gap.calibration import add_derived

    return [dict(policy=policy, domain=f"d{i}", success_rate=s, episodes=100, gap=add_derived(dict(
                 late_tta_graded_pad_miss=lt, early_tta_graded_pad_miss=e, tta_premature_close_fraction=close)))
            for i, (s, lt, e) in enumerate(zip(success, late, early))]


def test_the_phase_mix_by_hand_and_each_policys_share_chosen_by_its_own_order():
    """phase_mix_k = ((7 - k) late + k early) / 5 + 2 close (k = 2 is graded_0.4_close_2.0); choose_mix: the k whose
    mix ranks the policy's domains best, ties to the nearer 2, and 2 where the successes have no order."""
    from s2r.gap.calibration import PER_POLICY, add_derived, check_headline, choose_mix

    g = add_derived(dict(late_tta_graded_pad_miss=0.5, early_tta_graded_pad_miss=0.3, tta_premature_close_fraction=0.1))
    assert g["phase_mix_2"] == pytest.approx(0.5 + 0.4 * 0.3 + 0.2) == pytest.approx(g["graded_0.4_close_2.0"])
    assert g["phase_mix_0"] == pytest.approx(1.4 * 0.5 + 0.2) and g["phase_mix_7"] == pytest.approx(1.4 * 0.3 + 0.2)
    success = [0.9, 0.7, 0.5, 0.3, 0.1]
    # the approach orders the domains and the late phase runs against it: only k = 7 (early alone) ranks at -1;
    # for k <= 6 the first two domains swap, (7 - k) * (0.1 - 0.9) + k * 0.1 < 0
    approach = _phase_pairs("a", success, late=[0.9, 0.1, 0.8, 0.2, 0.5], early=[0.1, 0.2, 0.3, 0.4, 0.5])
    assert choose_mix(approach) == 7
    # both phases in the same order: every k ranks at -1, so the tie goes to the common share
    assert choose_mix(_phase_pairs("b", success, late=[0.1, 0.2, 0.3, 0.4, 0.5], early=[0.2, 0.3, 0.4, 0.5, 0.6])) == 2
    # every episode failed everywhere: no order, the common share
    assert choose_mix(_phase_pairs("c", [0.0] * 5, late=[0.5, 0.1, 0.4, 0.2, 0.3], early=[0.1] * 5)) == 2
    check_headline(PER_POLICY)  # a headline fixed in advance like any metric
    with pytest.raises(ValueError, match="phase_mix_per_policy"):
        check_headline("phase_mix_per_polcy")


def test_the_per_policy_headline_matches_each_mix_to_the_common_scale_and_calibrates_on_it():
    """summarize(headline=PER_POLICY): each policy's share is the one most of its folds pick; its PER_POLICY value is
    its mix mapped affinely onto the common mix's mean and sd over its own pairs (so its order is the mix's and its
    level the common one's); its calibration is fitted on its mix, which a replay computes from a log's gap."""
    from s2r.gap.calibration import PER_POLICY, predicted_success, summarize

    success = [0.9, 0.8, 0.6, 0.5, 0.3, 0.2]
    pairs = (_phase_pairs("early", success, late=[0.9, 0.1, 0.8, 0.2, 0.7, 0.3], early=[0.1, 0.2, 0.3, 0.4, 0.5, 0.6])
             + _phase_pairs("late", [s - 0.1 for s in success], late=[0.2, 0.3, 0.4, 0.5, 0.6, 0.7],
                            early=[0.3, 0.35, 0.3, 0.35, 0.3, 0.35]))
    res = summarize(pairs, headline=PER_POLICY)
    h = res["headline"]
    assert h["metric"] == PER_POLICY and h["fixed_in_advance"]
    assert h["mix_per_policy"] == {"early": 7, "late": 2}
    assert h["spearman_within"] == {"early": pytest.approx(-1.0), "late": pytest.approx(-1.0)}
    early = [p for p in res["pairs"] if p["policy"] == "early"]
    matched = np.array([p["gap"][PER_POLICY] for p in early])
    common = np.array([p["gap"]["phase_mix_2"] for p in early])
    # the early phase's values, on the common mix's mean and sd: 0.1..0.6 in steps of 0.1 -> z-scores of a ramp
    ramp = (np.arange(6) - 2.5) / np.arange(6).std()
    assert matched == pytest.approx(common.mean() + common.std() * ramp)
    late = [p for p in res["pairs"] if p["policy"] == "late"]
    assert [p["gap"][PER_POLICY] for p in late] == pytest.approx([p["gap"]["phase_mix_2"] for p in late])
    cal = res["calibrations"]["early"]
    assert cal["metric"] == "phase_mix_7" and cal["pooled"]["metric"] == "phase_mix_7"
    assert res["pooled_calibration"]["metric"] == "phase_mix_2"
    assert cal["validation"]["spearman"] == pytest.approx(-1.0) and cal["validation"]["ranks"]
    # a log's gap section, as a replay reports it: the calibration reads its own mix from it
    out = predicted_success(cal, {"open_loop_error": dict(late_tta_graded_pad_miss=0.5, early_tta_graded_pad_miss=0.35,
                                                          tta_premature_close_fraction=0.0)})
    x = 7 * 0.35 / 5
    assert out["predicted_success"] == pytest.approx(cal["intercept"] + cal["slope"] * x)


def test_the_reaimed_headline_ranks_on_the_moved_frames_components_and_a_replay_reads_them():
    """summarize(headline=REAIMED): the PER_POLICY loop on the re-aimed components (a replay's ``gap.reaim``), so a
    look whose plain misses are a camera's steady offset, which the re-aim takes away, ranks where its success is;
    the calibration is fitted on the re-aimed mix, and a replay's gap gives its value from the ``reaim`` section."""
    from s2r.gap.calibration import REAIMED, REAIMED_KEYS, add_derived, gap_values, predicted_success, summarize

    success = [0.9, 0.8, 0.6, 0.5, 0.3, 0.2]
    # the best look's camera is off: its plain misses are high
    pairs = _phase_pairs("p", success, late=[0.55, 0.2, 0.3, 0.4, 0.5, 0.6], early=[0.1] * 6)
    for p, late in zip(pairs, [0.05, 0.2, 0.3, 0.4, 0.5, 0.6]):  # re-aimed, it is the best again
        base = {m: p["gap"][m] for m in REAIMED_KEYS}
        p["gap"] = add_derived(dict(base, reaimed_late_tta_graded_pad_miss=late, reaimed_early_tta_graded_pad_miss=0.1,
                                    reaimed_tta_premature_close_fraction=0.0))
    plain = summarize([dict(p, gap=dict(p["gap"])) for p in pairs], headline="phase_mix_per_policy")
    assert plain["headline"]["spearman_within"]["p"] > -0.9
    res = summarize(pairs, headline=REAIMED)
    h, cal = res["headline"], res["calibrations"]["p"]
    assert h["metric"] == REAIMED and h["spearman_within"]["p"] == pytest.approx(-1.0)
    assert cal["metric"].startswith("reaimed_phase_mix_")
    k = int(cal["metric"].rsplit("_", 1)[1])
    gap = {"open_loop_error": dict(late_tta_graded_pad_miss=0.9, early_tta_graded_pad_miss=0.9,
                                   tta_premature_close_fraction=0.0),
           "reaim": dict(shift_px=[14, -2], late_tta_graded_pad_miss=0.2, early_tta_graded_pad_miss=0.1,
                         tta_premature_close_fraction=0.0)}
    assert gap_values(gap)[cal["metric"]] == pytest.approx(((7 - k) * 0.2 + k * 0.1) / 5)
    out = predicted_success(cal, gap)
    assert out["predicted_success"] == pytest.approx(cal["intercept"] + cal["slope"] * ((7 - k) * 0.2 + k * 0.1) / 5)


def test_the_blend_headline_averages_the_mix_and_the_virtual_loop_within_each_policy():
    """summarize(headline=BLEND): per policy, its mix and the virtual loop z-scored over its pairs and averaged, on
    the common mix's scale; where each alone misorders one pair of looks and the other does not, the blend orders
    them all. Its calibration keeps the constants, with which a replay's log gap gives the same value."""
    from s2r.gap.calibration import BLEND, blend_value, gap_values, predicted_success, summarize

    success = [0.9, 0.8, 0.6, 0.5, 0.3, 0.2]
    pairs = _phase_pairs("p", success, late=[0.10, 0.30, 0.20, 0.40, 0.50, 0.60], early=[0.0] * 6)
    loop = [0.2, 0.3, 0.4, 0.5, 0.65, 0.6]  # the mix swaps the 2nd and 3rd looks, the loop the 5th and 6th
    for p, v in zip(pairs, loop):
        p["gap"]["virtual_loop"] = v
    res = summarize(pairs, headline=BLEND)
    h = res["headline"]
    assert h["metric"] == BLEND and h["fixed_in_advance"] and h["mix_per_policy"] == {"p": 2}
    assert res["metrics"]["phase_mix_2"]["spearman_within"]["p"] > -1.0
    assert res["metrics"]["virtual_loop"]["spearman_within"]["p"] > -1.0
    assert h["spearman_within"]["p"] == pytest.approx(-1.0)
    mix = np.array([p["gap"]["phase_mix_2"] for p in res["pairs"]])
    z = ((mix - mix.mean()) / mix.std() + (np.array(loop) - np.mean(loop)) / np.std(loop)) / 2
    want = mix.mean() + mix.std() * z / z.std()
    assert [p["gap"][BLEND] for p in res["pairs"]] == pytest.approx(want)
    cal = res["calibrations"]["p"]
    assert cal["metric"] == BLEND and cal["blend"]["k"] == 2
    gap = {"open_loop_error": dict(late_tta_graded_pad_miss=0.35, early_tta_graded_pad_miss=0.0,
                                   tta_premature_close_fraction=0.0), "virtual_loop": {"score": 0.45}}
    x = blend_value(gap_values(gap), cal["blend"])
    out = predicted_success(cal, gap)
    assert out["predicted_success"] == pytest.approx(np.clip(cal["intercept"] + cal["slope"] * x, 0, 1))
    # a log the loop could not re-drive has no blend: the calibration's fallback or a note, never a number from half
    assert blend_value(gap_values({"open_loop_error": gap["open_loop_error"]}), cal["blend"]) is None


def test_the_composite_puts_a_flagged_looks_matched_success_on_its_policys_own_line_by_hand():
    from s2r.gap.calibration import PER_POLICY, metric_scores
    from s2r.gap.composite import COMPOSITE, composite

    def pair(pol, dom, x, s):
        return dict(policy=pol, domain=dom, success_rate=s, episodes=100, gap={PER_POLICY: x})

    # policy a: on its three unflagged looks success = 0.9 - 0.2 x exactly; the flagged d4 measured 0.80, its offline
    # value 3.0 would place it last, the matched camera's 0.75 puts it at x = (0.75 - 0.9) / -0.2 = 0.75
    a = [pair("a", "d1", 0.0, 0.9), pair("a", "d2", 1.0, 0.7), pair("a", "d3", 2.0, 0.5), pair("a", "d4", 3.0, 0.8)]
    b = [pair("b", "d1", 0.0, 0.6), pair("b", "d2", 1.0, 0.4), pair("b", "d3", 2.0, 0.2), pair("b", "d4", 3.0, 0.1)]
    preds = [dict(policy=p["policy"], domain=p["domain"], metric=PER_POLICY, measured=p["success_rate"],
                  predicted=p["success_rate"] + 0.05, within_10=True, note=None) for p in a + b]
    preds[3] = dict(preds[3], predicted=0.3, within_10=False)  # the offline line's miss on the flagged look
    out = composite(a + b, preds, {("a", "d4"): 0.75, ("b", "d4"): 0.28})
    v = {(r["policy"], r["domain"]): r["value"] for r in out["values"]}
    assert v[("a", "d4")] == pytest.approx(0.75) and v[("a", "d1")] == 0.0
    assert v[("b", "d4")] == pytest.approx((0.28 - 0.6) / -0.2)  # b's line: 0.6 - 0.2 x
    # values 0, 1, 2, 0.75 against 0.9, 0.7, 0.5, 0.8: in order; the headline's 0, 1, 2, 3: rho 1 - 6 * 14 / 60
    assert out["spearman_within"]["a"] == pytest.approx(-1.0)
    assert metric_scores(a + b, PER_POLICY)["spearman_within"]["a"] == pytest.approx(-0.4)
    assert out["flagged"] == ["d4"] and out["lodo_within_10"] == pytest.approx(7 / 8)  # b's 0.28 is 18 points off
    m = {(q["policy"], q["domain"]): q for q in out["predictions"]}
    assert m[("a", "d4")]["predicted"] == 0.75 and m[("a", "d4")]["within_10"]
    assert m[("a", "d4")]["metric"] == "matched_camera" and not m[("b", "d4")]["within_10"]
    assert a[3]["gap"][PER_POLICY] == 3.0 and COMPOSITE not in a[3]["gap"]  # the table's pairs are left as they were
    # a policy with no order (every look 1 of 100) keeps its headline values; its matched success still predicts
    c = [pair("c", d, x, 0.01) for d, x in (("d1", 1.0), ("d2", 1.2), ("d3", 1.1), ("d4", 1.3))]
    out = composite(a + b + c, preds, {("a", "d4"): 0.75, ("b", "d4"): 0.28, ("c", "d4"): 0.0})
    assert {r["domain"]: r["value"] for r in out["values"] if r["policy"] == "c"}["d4"] == 1.3

