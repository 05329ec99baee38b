"""The virtual closed loop (s2r.gap.virtual_loop): the warp, the arm's joints for a moved tcp, and the loop's
bookkeeping, on logs built here by hand."""

import numpy as np
import pytest

from s2r import contract
from s2r.gap.virtual_loop import MISS_CAP, PLANE_Z_M, episodes, solve_arm, virtual_loop, warp_translated

DOWN = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])
"""an optical frame looking straight down (x along the base's x, y against its y)"""


def _blob(k, point, centre, size=64):
    """A frame with a bright blob where ``point`` projects from a camera at ``centre`` looking down."""
    uv = k @ (DOWN.T @ (np.asarray(point) - centre))
    u, v = uv[:2] / uv[2]
    y, x = np.mgrid[0:size, 0:size]
    img = 255 * np.exp(-((x - u) ** 2 + (y - v) ** 2) / 8.0)
    return np.repeat(img[..., None], 3, 2).round().astype(np.uint8), np.array([u, v])


def _centroid(img):
    w = img[..., 0].astype(float)
    y, x = np.mgrid[0:img.shape[0], 0:img.shape[1]]
    return np.array([(x * w).sum(), (y * w).sum()]) / w.sum()


def test_the_warp_moves_a_point_of_the_plane_where_the_moved_camera_sees_it():
    """No offset: the frame as it was. A camera moved 1 cm along x and 2 cm down: the blob of a point on the
    plane lands where that point projects from the moved camera (the fingers' rows left as logged)."""
    k = contract.camera_matrix(64)
    centre, point = np.array([0.5, 0.0, 0.30]), np.array([0.51, 0.02, PLANE_Z_M])
    img, _ = _blob(k, point, centre)
    same = warp_translated(img[None], DOWN[None], centre[None], np.zeros((1, 3)), k, keep_rows=0)[0]
    assert np.abs(same.astype(int) - img).max() <= 1
    offset = np.array([0.01, 0.0, -0.02])
    moved = warp_translated(img[None], DOWN[None], centre[None], offset[None], k, keep_rows=0)[0]
    _, want = _blob(k, point, centre + offset)
    assert np.allclose(_centroid(moved), want, atol=0.3), (_centroid(moved), want)
    # 1 cm at 28 cm above the plane is f * 0.01 / 0.28 pixels: about 3.7 to the left (and the zoom of the descent)
    assert _centroid(moved)[0] < _centroid(img)[0] - 3
    kept = warp_translated(img[None], DOWN[None], centre[None], offset[None], k, keep_rows=6)[0]
    assert (kept[-6:] == img[-6:]).all() and (kept[:-6] == moved[:-6]).all()


def test_the_arm_is_solved_for_a_moved_tcp_on_the_contracts_chain():
    rng = np.random.default_rng(0)
    q = rng.uniform(-1.0, 1.0, (5, 7)) + np.array([0, 0.6, 0, 1.6, 0, 1.0, 0])
    start = contract.tcp_transforms(q)[:, :3, 3]
    target = start + rng.uniform(-0.03, 0.03, (5, 3))
    got = contract.tcp_transforms(solve_arm(q, target))[:, :3, 3]
    assert np.abs(got - target).max() < 5e-4
    assert np.allclose(contract.tcp_transforms(q[:1])[0, :3, 3], contract.tcp_pose(q[0])[:3])  # one chain


def _log(n_eps=3, steps=5, gap_s=3.0):
    """An expert's log by hand: each episode descends in ``steps`` decisions to a close pose, 0.5 s apart, a
    reset of ``gap_s`` between episodes; the states from the contract's chain, the commands the moves between them."""
    rng = np.random.default_rng(1)
    q0 = np.array([0.0, 0.6, 0.0, 1.6, 0.0, 1.0, 0.0])
    imgs, states, logged, times, t = [], [], [], [], 0.0
    for e in range(n_eps):
        top = contract.tcp_transforms(q0)[0, :3, 3] + [0.02 * e, 0.0, 0.0]
        goal = top + [0.03, -0.02, -0.12]
        path = [top + (goal - top) * j / (steps - 1) for j in range(steps)]
        q = q0
        for j, p in enumerate(path):
            q = solve_arm(q[None], p[None], iters=20)[0]
            states.append(contract.state_vector(np.r_[q, 0.04, 0.04], contract.tcp_pose(q)))
            move = path[j + 1] - p if j + 1 < steps else np.zeros(3)
            logged.append(np.r_[move, 0.0, 0.0, 0.0, -1.0 if j == steps - 1 else 1.0])
            imgs.append(rng.integers(0, 255, (64, 64, 3), dtype=np.uint8))
            times.append(int(t * 1e9))
            t += 0.5
        t += gap_s
    return np.stack(imgs), np.stack(states).astype(np.float32), np.stack(logged), np.array(times)


def test_the_loop_scores_the_grasp_where_the_policy_would_have_gone():
    """A policy that does what the expert did grasps where it did (score 0, every grasp within the pads'
    tolerance); one 2 cm off across the pads at every decision ends up beyond it; one that never closes scores 1."""
    imgs, states, logged, times = _log()
    assert episodes(times, logged) == [(0, 4), (5, 9), (10, 14)]
    pos = contract.STATE.slice("tcp_pose").start
    by_pose = {tuple(np.round(s[pos:pos + 3], 5)): a for s, a in zip(states, logged)}

    def expert(im, st):  # the logged command for the logged state: its own log's actions
        return np.stack([by_pose[tuple(np.round(s[pos:pos + 3], 5))] for s in st]).astype(np.float32)

    out = virtual_loop(expert, imgs, states, logged, times)
    assert out == dict(score=pytest.approx(0.0, abs=1e-6), success=1.0, never_closed=0.0, episodes=3)

    def across(im, st):  # the expert's decision at the nearest logged pose, its move 5 mm off across the pads
        near = [np.argmin(np.linalg.norm(states[:, pos:pos + 3] - s[pos:pos + 3], axis=1)) for s in st]
        a = logged[near].copy()
        x_axis = contract.quat_matrix(st[:, pos + 3:pos + 7])[:, :, 0]
        a[:, :3] += 0.005 * x_axis * (a[:, -1:] > 0)
        return a.astype(np.float32)

    off = virtual_loop(across, imgs, states, logged, times)
    # four moves of 5 mm before the close: 2 cm across the pads, twice the tolerance
    assert off["success"] == 0.0 and off["score"] == pytest.approx(2.0 / MISS_CAP, abs=0.05)

    def never(im, st):
        a = expert(im, st) if np.allclose(st, states[:len(st)]) else np.zeros((len(st), 7), np.float32)
        a[:, -1] = 1.0
        return a

    shut = virtual_loop(never, imgs, states, logged, times)
    assert shut["score"] == 1.0 and shut["never_closed"] == 1.0
    # an episode with a frame the log has no command for is not re-driven; no close at all: nothing to re-drive
    logged[6] = np.nan
    assert virtual_loop(expert, imgs, states, logged, times)["episodes"] == 2
    logged[:, -1] = 1.0
    assert virtual_loop(expert, imgs, states, logged, times)["score"] is None
