"""The virtual closed loop: a log an expert drove, driven again by the policy, from the log alone.

The open-loop scores judge the policy at the expert's poses, where a policy that errs never is: a camera off its
calibration moves it elsewhere, and the looks from there decide its grasp (docs/decisions.md, 2026-12-23). Here each
logged episode is re-driven. The tcp's offset from the expert's path collects the policy's action errors (its move
less the expert's, the floor applied); each step's logged frame is warped to the view from the offset pose, and the
state moved with it; the loop ends where the policy closes the gripper, scored against where the expert closed.

The warp takes every pixel to lie on the plane of the dice's top and the camera to keep its logged orientation (the
offset is a translation): an approximation that holds for offsets of centimetres, and a frame holds nothing beyond
its logged edge (those pixels repeat the edge). So the loop orders a policy's looks; its successes are not a level
to quote (a third to a half of the closed loop's: no retries after a close on air).

numpy and s2r.contract only: the policy comes in as a function (``act``), as the replay runs it.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from s2r import contract

from .metrics import MISS_TOLERANCE_M, pad_error_ratio

PLANE_Z_M = contract.TABLE_Z + contract.DICE_EDGE_M
"""the warp's plane: the default dice's top face, where the pixels a grasp is decided by lie"""
FINGER_ROWS = 6
"""the image's bottom rows, where the fingers show: they move with the camera, so they are left as logged"""
HORIZON = 10
"""decisions a virtual episode may take, its close included (the task allows 12, the lift included)"""
MISS_CAP = 3.0
"""a grasp's miss ratio counts up to this (and a loop that never closes counts this): beyond it, a miss is a miss"""
EPISODE_GAP_NS = 2_000_000_000
"""frames further apart than this belong to different episodes (a reset lies between them)"""

ARM = slice(0, len(contract.ARM_JOINTS))
TCP = contract.STATE.slice("tcp_pose")
TCP_XYZ = slice(TCP.start, TCP.start + 3)

Act = Callable[[np.ndarray, np.ndarray], np.ndarray]
"""(images [N, H, W, C] uint8, states [N, S] float32) -> actions [N, A] in controller units"""


def episodes(times: np.ndarray, logged: np.ndarray) -> list[tuple[int, int]]:
    """(first frame, close frame) of each episode whose logged command closes the gripper, with a command logged on
    every frame up to that close: frames split where the clock jumps by more than EPISODE_GAP_NS; the close frame is
    the first that commands the gripper shut."""
    t, cmd = np.asarray(times, np.int64), np.asarray(logged, np.float64)
    starts = np.flatnonzero(np.r_[True, np.diff(t) > EPISODE_GAP_NS])
    out = []
    for a, b in zip(starts, np.r_[starts[1:], len(t)]):
        g = cmd[a:b, -1]
        shut = np.flatnonzero(np.isfinite(g) & (g < 0))
        if len(shut) and np.isfinite(cmd[a:a + shut[0] + 1]).all():
            out.append((int(a), int(a + shut[0])))
    return out


def warp_translated(imgs: np.ndarray, rot: np.ndarray, centre: np.ndarray, offset: np.ndarray, k: np.ndarray,
                    plane_z: float = PLANE_Z_M, keep_rows: int = FINGER_ROWS) -> np.ndarray:
    """[N, H, W, C] frames seen from cameras (``rot`` base <- optical [N, 3, 3], ``centre`` [N, 3]) -> as the same
    cameras moved by ``offset`` [N, 3] (base frame) would see them, every pixel taken to lie on the plane z =
    ``plane_z``; bilinear, edges repeated, the bottom ``keep_rows`` as logged."""
    n, h, w = imgs.shape[:3]
    v, u = np.mgrid[0:h, 0:w]
    rays = np.stack([u.ravel(), v.ravel(), np.ones(h * w)], 1) @ np.linalg.inv(k).T  # optical, z = 1
    world = np.einsum("nij,pj->npi", rot, rays)
    height = plane_z - (centre + offset)[:, 2:3]
    s = height / np.where(np.abs(world[..., 2]) < 1e-9, -1e-9, world[..., 2])
    s = np.where(s > 0, s, 1e3)  # a ray that never meets the plane looks far away
    # the moved camera's plane point in the logged camera's frame: s * ray + R^T offset
    q = s[..., None] * rays[None] + np.einsum("nji,nj->ni", rot, offset)[:, None, :]
    uv = q @ k.T
    x = (uv[..., 0] / np.maximum(uv[..., 2], 1e-9)).clip(0, w - 1).reshape(n, h, w)
    y = (uv[..., 1] / np.maximum(uv[..., 2], 1e-9)).clip(0, h - 1).reshape(n, h, w)
    x0, y0 = np.floor(x).astype(int).clip(0, w - 2), np.floor(y).astype(int).clip(0, h - 2)
    fx, fy = (x - x0)[..., None], (y - y0)[..., None]
    i = np.arange(n)[:, None, None]
    im = imgs.astype(np.float32)
    out = ((im[i, y0, x0] * (1 - fx) + im[i, y0, x0 + 1] * fx) * (1 - fy)
           + (im[i, y0 + 1, x0] * (1 - fx) + im[i, y0 + 1, x0 + 1] * fx) * fy)
    if keep_rows:
        out[:, h - keep_rows:] = im[:, h - keep_rows:]
    return out.round().clip(0, 255).astype(np.uint8)


def solve_arm(arm_q: np.ndarray, targets: np.ndarray, iters: int = 8) -> np.ndarray:
    """[N, 7] arm joint angles moved so that the tcp lies at ``targets`` [N, 3]: damped least squares on the
    contract's chain, position only, from the logged angles (the orientation drifts by a degree or two)."""
    q = np.asarray(arm_q, np.float64).copy()
    eps = 1e-4
    for _ in range(iters):
        p = contract.tcp_transforms(q)[:, :3, 3]
        e = targets - p
        if np.abs(e).max() < 2e-4:
            break
        jac = np.stack([(contract.tcp_transforms(q + eps * d)[:, :3, 3] - p) / eps for d in np.eye(q.shape[1])], 2)
        jjt = jac @ jac.transpose(0, 2, 1) + 1e-4 * np.eye(3)
        q += np.einsum("nji,nj->ni", jac, np.linalg.solve(jjt, e[..., None])[..., 0])
    return q


def _view(imgs, states, frames, offset, k, plane_z):
    """The policy's input at these frames from the offset poses: the warped frames and the moved states."""
    st = states[frames].astype(np.float64)
    st[:, TCP_XYZ] += offset
    moved = np.abs(offset).max(1) > 1e-4
    if moved.any():
        st[moved, ARM] = solve_arm(st[moved, ARM], st[moved, TCP_XYZ])
    rot, centre = contract.camera_poses(states[frames, TCP])
    return warp_translated(imgs[frames], rot, centre, offset, k, plane_z), st.astype(np.float32)


def virtual_loop(act: Act, imgs: np.ndarray, states: np.ndarray, logged: np.ndarray, times: np.ndarray,
                 plane_z: float = PLANE_Z_M, tolerance_m: float = MISS_TOLERANCE_M) -> dict:
    """The log's episodes re-driven by ``act``: per episode the grasp's miss ratio on the pads' axes
    (pad_error_ratio against the expert's close pose, capped at MISS_CAP; MISS_CAP where it never closes).
    ``imgs`` [N, H, W, C] as the policy takes them, ``states`` [N, S] the logged ones, ``logged`` [N, A] the commanded
    actions (NaN where none), ``times`` [N] ns. Returns the score (the mean ratio over MISS_CAP: 0 every grasp where
    the expert's was, 1 none near it), the shares that close within the pads' tolerance and that never close."""
    eps = episodes(times, logged)
    if not eps:
        return dict(score=None, note="no episode of the log closes the gripper: nothing to re-drive")
    start, close = np.array(eps).T
    k = contract.camera_matrix(imgs.shape[1])
    offset, ratio = np.zeros((len(eps), 3)), np.full(len(eps), np.nan)
    for j in range(HORIZON):
        live = np.flatnonzero(np.isnan(ratio))
        if not len(live):
            break
        fr = np.minimum(start[live] + j, close[live])
        view, st = _view(imgs, states, fr, offset[live], k, plane_z)
        a = act(view, st)
        shut = a[:, -1] < 0
        err = st[:, TCP_XYZ] - states[close[live], TCP_XYZ]
        r = pad_error_ratio(err, states[close[live], TCP.start + 3:TCP.stop], tolerance_m)
        ratio[live[shut]] = np.minimum(r[shut], MISS_CAP)
        if j == HORIZON - 1:
            ratio[live[~shut]] = MISS_CAP
        # the expert's move at its close frame is none: the policy's own move there is all offset
        expert = np.where((fr < close[live])[:, None], logged[fr, :3], 0.0)
        offset[live] += np.where(shut[:, None], 0.0, a[:, :3] - expert)
        nxt = states[np.minimum(fr + 1, close[live]), TCP.start + 2] + offset[live, 2]
        offset[live, 2] += np.maximum(contract.FLOOR_Z - nxt, 0.0)
    return dict(score=float(ratio.mean() / MISS_CAP), success=float((ratio <= 1).mean()),
                never_closed=float((ratio >= MISS_CAP).mean()), episodes=len(eps))


__all__ = ["EPISODE_GAP_NS", "FINGER_ROWS", "HORIZON", "MISS_CAP", "PLANE_Z_M", "episodes", "solve_arm",
           "virtual_loop", "warp_translated"]
