"""The wrist camera's mount read from a depth log: how far the camera is turned and moved from its calibration.

The Gen3 sits on the table, so the table top is the base's z = 0 plane. Each depth frame's pixels, put in the base
frame by the arm's forward kinematics (the frame's joint state) and the nominal mount (contract.CAMERA_MOUNT), lie
on that plane when the camera is where its calibration says. A small mount error (a turn omega and a move t, in the
camera's optical frame) lifts them off it linearly, so omega and t come from one least-squares fit over the log's
table pixels (the dice and the fingers left out by a narrowing band about the plane). A plane shows only the two
tilts (about the optical x and y axes) and the move along the view axis: a turn about its normal or a move along it
leaves it where it was. On simulated logs this reads a camera's turn to about 0.005 rad and its move to 1-2 mm per
six-frame episode (docs/decisions.md, 2026-12-24).

The move across the view needs a point whose place on the table is known: the dice of a grasp. Where the gripper
closed on it, the tcp stands over its centre, so every earlier frame of that episode (the dice still at rest) sees
it where the tcp was as the fingers began to close (``dice_sightings``). Its pixels (lifted off the fitted plane, near where the plane's reading puts that
place) give, per frame, two rows linear in the move across the view (``across_view``). The turn about the view
would need points far from the image's centre: it stays unread. numpy and s2r.contract only.
"""

from __future__ import annotations

import numpy as np

from s2r import contract

BANDS_M = (0.05, 0.03, 0.02, 0.012, 0.008)
"""the half-widths about the fitted plane that select the table's pixels, fit by fit: the dice (16-25 mm tall) and
the fingers fall out as the fit settles"""

STRIDE_PX = 2
"""every STRIDE_PX-th pixel of each depth frame is used (a 64x64 frame gives about 1,000 points)"""


DICE_BAND_M = (0.006, 0.035)
"""heights above the fitted plane that a resting dice's visible pixels lie in (the training dice: 16-25 mm)"""

DICE_RADII_M = (0.04, 0.03, 0.02)
"""the half-widths about the dice's place that its pixels are taken from, fit by fit: a distractor (45 mm or more
from the dice in the training scenes) falls out as the reading of the move settles"""

SIGHTING_MIN_TCP_Z_M = 0.03
"""frames with the tcp lower than this are left out: the dice is then under the camera's view or between the pads"""

CLOSED_FRACTION = 0.6
"""a frame is the episode's close when its finger joints read below this share of their opening at its start"""


def episode_spans(times_ns: np.ndarray, gap_ns: int) -> list[tuple[int, int]]:
    """[(first, end), ...] of the frames' episodes: a new one wherever the clock jumps by more than ``gap_ns``."""
    t = np.asarray(times_ns, np.int64)
    if not len(t):
        return []
    starts = np.flatnonzero(np.r_[True, np.diff(t) > gap_ns])
    return [(int(a), int(b)) for a, b in zip(starts, np.r_[starts[1:], len(t)])]


def dice_sightings(times_ns: np.ndarray, states: np.ndarray, gap_ns: int) -> list[tuple[int, np.ndarray]]:
    """(frame index, the dice's place xy in the base frame) for each frame that sees a resting dice of a grasp:
    episodes split where the clock jumps by more than ``gap_ns``; in each, the first frame whose fingers read closed
    (CLOSED_FRACTION) is the grasp, the tcp's xy in the frame before it (where the fingers began to close) the place,
    and the earlier frames with the tcp above SIGHTING_MIN_TCP_Z_M see it. ``states`` [N, len(contract.STATE)] with
    the frames' joint states. The place is the grasp's, not the dice's: a grasp off the dice's centre by the
    pads' slop moves the reading by as much (about 4 mm per episode on the simulated logs, 2 mm on average)."""
    t, st = np.asarray(times_ns, np.int64), np.asarray(states, np.float64)
    fingers = [contract.STATE.index(f"qpos.{j}") for j in contract.GRIPPER_JOINTS]
    xyz = contract.STATE.slice("tcp_pose")
    out = []
    for a, b in episode_spans(t, gap_ns):
        q = np.abs(st[a:b][:, fingers]).mean(1)
        shut = np.flatnonzero(q < CLOSED_FRACTION * q[0])
        if not len(shut) or q[0] <= 0 or shut[0] == 0:
            continue
        place = st[a + shut[0] - 1, xyz.start:xyz.start + 2]
        out += [(a + k, place) for k in range(shut[0]) if st[a + k, xyz.start + 2] > SIGHTING_MIN_TCP_Z_M]
    return out


def _points(depth_m: np.ndarray, K: np.ndarray, stride: int = 1) -> np.ndarray:
    """Every ``stride``-th pixel with a valid depth, back-projected: [n, 3] in the optical frame (m)."""
    v, u = np.mgrid[0:depth_m.shape[0]:stride, 0:depth_m.shape[1]:stride]
    z = np.asarray(depth_m, np.float64)[::stride, ::stride]
    ok = np.isfinite(z) & (z > 0.02)
    return np.stack([(u - K[0, 2]) / K[0, 0] * z, (v - K[1, 2]) / K[1, 1] * z, z], -1)[ok]


def across_view(frames: list[tuple], sightings: list[tuple[int, np.ndarray]], plane: np.ndarray) -> dict:
    """The camera's move across its view (optical x, y; m) from the dice's pixels in the ``sightings`` of
    ``frames`` [(depth m, K, tcp [7]), ...], given the plane's reading ``plane`` (omega x, omega y, move along)."""
    w, t = np.array([plane[0], plane[1], 0.0]), np.array([0.0, 0.0, plane[2]])
    seen = []
    for k, place in sightings:
        depth, K, tcp = frames[k]
        R, c = contract.camera_poses(np.asarray(tcp, np.float64)[None])
        seen.append((R[0], c[0], _points(depth, K), np.asarray(place, np.float64)))
    used = 0
    for radius in DICE_RADII_M:
        A, b = [], []
        for R, c, x, place in seen:
            xb = (x + np.cross(w, x) + t) @ R.T + c
            near = (xb[:, 2] > DICE_BAND_M[0]) & (xb[:, 2] < DICE_BAND_M[1]) \
                & (np.hypot(*(xb[:, :2] - place).T) < radius)
            if near.sum() < 3:
                continue
            m = x[near].mean(0)
            # the dice's centre, R (m + omega x m + t) + c, at its place: linear in (t_x, t_y) with omega known
            A.append(R[:2, :2])
            b.append(place - (R @ (m + np.cross(w, m) + np.array([0.0, 0.0, t[2]])) + c)[:2])
        if not A:
            return dict(across_view_m=None, sightings=len(seen),
                        across_note="no dice pixels where the grasps put it: the move across the view is unread")
        A, b = np.concatenate(A), np.concatenate(b)
        t[:2] = np.linalg.lstsq(A, b, rcond=None)[0]
        used = len(A) // 2
    resid = float(np.sqrt(np.mean((A @ t[:2] - b) ** 2)))
    return dict(across_view_m=[float(t[0]), float(t[1])], sightings=used, across_residual_m=resid)


def spread(frames: list[tuple], sightings: list[tuple[int, np.ndarray]], times_ns: np.ndarray, gap_ns: int) -> dict:
    """How sure the log's reading is: each episode (frames split where the clock jumps by more than ``gap_ns``) read
    alone, and the readings' standard deviation and standard error (sd / sqrt(episodes)) per number, in the order
    tilt x, tilt y, along the view, across x, across y (None where fewer than two episodes read it)."""
    rows = [reading(mount_error(frames[a:b], [(k - a, p) for k, p in sightings if a <= k < b]), np.nan)
            for a, b in episode_spans(times_ns, gap_ns)]
    x = np.array([r for r in rows if r is not None], np.float64).reshape(-1, 5)
    n = np.isfinite(x).sum(0)
    sd = [float(np.nanstd(x[:, j], ddof=1)) if n[j] > 1 else None for j in range(5)]
    return dict(episodes_read=int(len(x)), sd=sd,
                se=[None if v is None else float(v / np.sqrt(n[j])) for j, v in enumerate(sd)],
                order=["tilt_x_rad", "tilt_y_rad", "along_view_m", "across_x_m", "across_y_m"])


def plane_rows(depth_m: np.ndarray, K: np.ndarray, tcp: np.ndarray, stride: int = STRIDE_PX) -> tuple:
    """One frame's linear rows: (A [n, 6], b [n]) with A @ (omega, t) = b for its valid pixels on the z = 0 plane,
    ``depth_m`` [H, W] metres, ``K`` its 3x3 intrinsics, ``tcp`` [7] the tcp pose from its joint state."""
    R, c = contract.camera_poses(np.asarray(tcp, np.float64)[None])
    R, c = R[0], c[0]
    x = _points(depth_m, K, stride)
    up = R.T @ np.array([0.0, 0.0, 1.0])  # the base's up in the optical frame
    # height of R (x + omega x x + t) + c above z = 0, to first order in (omega, t)
    return np.concatenate([np.cross(x, up), np.tile(up, (len(x), 1))], 1), -(x @ up + c[2])


def mount_error(frames: list[tuple], sightings: list[tuple[int, np.ndarray]] | None = None) -> dict:
    """The camera's tilts and its move along the view axis from ``frames`` [(depth [H, W] m, K, tcp [7]), ...],
    and its move across the view where ``sightings`` (dice_sightings: frame index, the dice's place) are given."""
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
    out = dict(tilt_rad=[float(sol[0]), float(sol[1])], along_view_m=float(sol[2]), frames=len(frames),
               points=int(used.sum()), residual_m=resid,
               note="the camera's turn about its optical x and y axes and its move along its view axis from the "
                    "calibrated mount, read from the table plane in the depth (the table top at the base's "
                    "height); a turn about the view axis or a move across it does not show in a plane")
    if not sightings:
        return out | dict(across_view_m=None, across_note="no grasp with earlier frames of its dice (the fingers' "
                                                          "joint states closing): the move across the view is unread")
    across = across_view(frames, sightings, sol)
    if across["across_view_m"] is None:
        return out | across
    return out | across | dict(note=out["note"] + "; the move across the view (optical x, y) from the dice where "
                                                  "the grasps closed on it")


READ = ("tilt x", "tilt y", "along the view", "across x", "across y")
"""the numbers of a mount reading, in order (mount_error's tilt_rad, along_view_m, across_view_m)"""


def reading(m: dict, unread=None) -> list | None:
    """A mount_error result as its numbers in READ's order, ``unread`` where the move across was not read; None
    where the plane was not read either."""
    if m.get("tilt_rad") is None:
        return None
    return [*m["tilt_rad"], m["along_view_m"], *(m.get("across_view_m") or [unread, unread])]


def training_bounds(camera_mount: dict) -> list[tuple[float, float]]:
    """policy.json's ``camera_mount`` (the offsets the policy was trained on, s2r.export.camera_mount_json) as the
    [lo, hi] of each number a reading has (READ): offset_rpy's x and y, offset_xyz's z, x and y."""
    xyz, rpy = camera_mount["offset_xyz_m"], camera_mount["offset_rpy_rad"]
    return [tuple(rpy[0]), tuple(rpy[1]), tuple(xyz[2]), tuple(xyz[0]), tuple(xyz[1])]


def outside_training(reading, bounds: list[tuple[float, float]]) -> list[str]:
    """Which numbers of a mount reading (tilt x, tilt y, along[, across x, across y]) lie outside the training
    ``bounds`` (training_bounds): empty where the camera reads as a mount training drew. An unread number (None) is
    not judged."""
    return [n for n, v, (lo, hi) in zip(READ, reading, bounds) if v is not None and not lo <= float(v) <= hi]
