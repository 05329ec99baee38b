"""The camera re-aimed (s2r.gap.reaim): the shift, the climb, and the offset found for a policy whose errors come
from a picture moved as a whole, on frames built here by hand."""

import numpy as np

from s2r import contract
from s2r.gap.reaim import climb, reaim, shifted


def test_a_shift_moves_every_row_and_repeats_the_edge():
    img = np.arange(4 * 5 * 3, dtype=np.uint8).reshape(1, 4, 5, 3)
    out = shifted(img, 2, -1)
    assert out.shape == img.shape
    assert (out[0, 0, 2] == img[0, 1, 0]).all() and (out[0, 0, 4] == img[0, 1, 2]).all()
    assert (out[0, :, :2] == out[0, :, 2:3]).all()  # the left edge repeated
    assert (out[0, 3] == out[0, 2]).all()  # and the bottom one
    assert (shifted(img, 0, 0) == img).all()


def test_the_climb_finds_the_lowest_point_of_a_bowl_from_afar():
    seen = []

    def bowl(s):
        seen.append(s)
        return (s[0] - 13) ** 2 + 2 * (s[1] + 5) ** 2

    assert climb(bowl) == (13, -5)
    assert climb(lambda s: abs(s[0]) + abs(s[1])) == (0, 0)  # already at the bottom: stays


def _log(n=24, seed=0):
    """Frames of one soft blob each, states at a tcp pose, and logged actions: open approach moves, the slide,
    then closes."""
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:64, 0:64]
    centres = rng.uniform(20, 44, (n, 2))
    blob = 255 * np.exp(-((x - centres[:, :1, None]) ** 2 + (y - centres[:, 1:, None]) ** 2) / 60.0)
    imgs = np.repeat(blob[..., None], 3, 3).round().astype(np.uint8)
    q = np.zeros(7)
    states = np.stack([contract.state_vector(np.r_[q, 0.0, 0.0], contract.tcp_pose(q))] * n).astype(np.float32)
    logged = np.zeros((n, 7), np.float32)
    logged[:, :3] = rng.normal(0, 0.01, (n, 3))
    logged[:, -1] = np.where(np.arange(n) % 6 < 4, 1.0, -1.0)
    return imgs, states, logged


def _centroids(im):
    w = im[..., 0].astype(np.float64)
    y, x = np.mgrid[0:im.shape[1], 0:im.shape[2]]
    return np.stack([(x * w).sum((1, 2)), (y * w).sum((1, 2))], 1) / w.sum((1, 2))[:, None]


def test_a_policy_that_sees_the_picture_moved_is_re_aimed_by_that_move():
    """A policy whose tcp target errs in proportion to how far its picture's blob lies from where the log's frames
    moved by (6, -3) put it (by a different factor on each frame): the re-aim finds (6, -3) from (0, 0), and its
    criterion falls to 0 there."""
    imgs, states, logged = _log(n=60)
    want = _centroids(shifted(imgs, 6, -3))
    # m of tcp error per pixel, spread over two decades: some frame crosses a tolerance at any distance
    gain = np.exp(np.random.default_rng(1).uniform(np.log(3e-4), np.log(3e-2), len(imgs)))

    def act(im):
        out = logged.copy()
        out[:, :3] += (gain * np.linalg.norm(_centroids(im) - want, axis=1))[:, None]
        return out

    r = reaim(act, imgs, states, logged, np.arange(len(imgs)) * 10**8, np.ones(7, np.float32), k=2)
    assert r["shift_px"] == [6, -3], r
    assert r["criterion_before"] > 0.5 and r["criterion_after"] == 0.0
    # the headline's components on the moved frames, with the perturbed copies (whose noise moves a blob's centroid)
    assert all(0.0 <= r[m] <= 1.0 for m in ("late_tta_graded_pad_miss", "early_tta_graded_pad_miss",
                                              "tta_premature_close_fraction"))


def test_frames_without_a_logged_action_are_left_out_and_none_leaves_nothing_to_re_aim():
    imgs, states, logged = _log()
    gone = logged.copy()
    gone[:] = np.nan
    r = reaim(lambda im: logged, imgs, states, gone, np.arange(len(imgs)), np.ones(7, np.float32), k=2)
    assert r["shift_px"] is None and "nothing to re-aim" in r["note"]
    # the policy agrees with the log everywhere: nothing to move
    r = reaim(lambda im: logged.copy(), imgs, states, logged, np.arange(len(imgs)), np.ones(7, np.float32), k=2)
    # the centre, and its eight neighbours at each of the three steps
    assert r["shift_px"] == [0, 0] and r["criterion_before"] == 0.0 and r["evaluations"] == 1 + 3 * 8
