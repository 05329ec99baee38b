"""The wrist camera's mount read from a depth log: how far the camera is turned and moved from its calibration.

The Gen3 sits on the table, so the table top is the base's z = 0 plane. Each depth frame's pixels, put in the base
frame by the arm's forward kinematics (the frame's joint state) and the nominal mount (contract.CAMERA_MOUNT), lie
on that plane when the camera is where its calibration says. A small mount error (a turn omega and a move t, in the
camera's optical frame) lifts them off it linearly, so omega and t come from one least-squares fit over the log's
table pixels (the dice and the fingers left out by a narrowing band about the plane). A plane shows only the two
tilts (about the optical x and y axes) and the move along the view axis: a turn about its normal or a move along it
leaves it where it was. On simulated logs this reads a camera's turn to about 0.005 rad and its move to 1-2 mm per
six-frame episode (docs/decisions.md, 2026-12-24). numpy and s2r.contract only.
"""

from __future__ import annotations

import numpy as np

from s2r import contract

BANDS_M = (0.05, 0.03, 0.02, 0.012, 0.008)
"""the half-widths about the fitted plane that select the table's pixels, fit by fit: the dice (16-25 mm tall) and
the fingers fall out as the fit settles"""

STRIDE_PX = 2
"""every STRIDE_PX-th pixel of each depth frame is used (a 64x64 frame gives about 1,000 points)"""


def plane_rows(depth_m: np.ndarray, K: np.ndarray, tcp: np.ndarray, stride: int = STRIDE_PX) -> tuple:
    """One frame's linear rows: (A [n, 6], b [n]) with A @ (omega, t) = b for its valid pixels on the z = 0 plane,
    ``depth_m`` [H, W] metres, ``K`` its 3x3 intrinsics, ``tcp`` [7] the tcp pose from its joint state."""
    R, c = contract.camera_poses(np.asarray(tcp, np.float64)[None])
    R, c = R[0], c[0]
    v, u = np.mgrid[0:depth_m.shape[0]:stride, 0:depth_m.shape[1]:stride]
    z = np.asarray(depth_m, np.float64)[::stride, ::stride]
    ok = np.isfinite(z) & (z > 0.02)
    x = np.stack([(u - K[0, 2]) / K[0, 0] * z, (v - K[1, 2]) / K[1, 1] * z, z], -1)[ok]
    up = R.T @ np.array([0.0, 0.0, 1.0])  # the base's up in the optical frame
    # height of R (x + omega x x + t) + c above z = 0, to first order in (omega, t)
    return np.concatenate([np.cross(x, up), np.tile(up, (len(x), 1))], 1), -(x @ up + c[2])


def mount_error(frames: list[tuple]) -> dict:
    """The camera's tilts and its move along the view axis from ``frames`` [(depth [H, W] m, K, tcp [7]), ...]."""
    if not frames:
        return dict(tilt_rad=None, along_view_m=None, frames=0,
                    note="no depth frame with a joint state: the mount cannot be read")
    rows = [plane_rows(*f) for f in frames]
    A, b = np.concatenate([r[0] for r in rows])[:, [0, 1, 5]], np.concatenate([r[1] for r in rows])
    sol, used = np.zeros(3), np.zeros(len(b), bool)
    for band in BANDS_M:
        used = np.abs(A @ sol - b) < band
        if used.sum() < 50:
            return dict(tilt_rad=None, along_view_m=None, frames=len(frames),
                        note="too few pixels near the table plane: no table in view, or the table is not at the "
                             "base's height")
        sol = np.linalg.lstsq(A[used], b[used], rcond=None)[0]
    resid = float(np.sqrt(np.mean((A[used] @ sol - b[used]) ** 2)))
    return dict(tilt_rad=[float(sol[0]), float(sol[1])], along_view_m=float(sol[2]), frames=len(frames),
                points=int(used.sum()), residual_m=resid,
                note="the camera's turn about its optical x and y axes and its move along its view axis from the "
                     "calibrated mount, read from the table plane in the depth (the table top at the base's "
                     "height); a turn about the view axis or a move across it does not show in a plane")
