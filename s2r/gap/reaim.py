"""The camera re-aimed: the open-loop scores asked again on a log's frames shifted as a whole by the offset that best
explains the policy's disagreement with the logged commands.

A wrist camera off its calibration moves the whole picture. The closed loop re-aims around it: the first grasp
slides off and the policy looks again from nearer (docs/decisions.md, 2026-12-21). The open-loop scores count the
steady error in full, and every table's misorder of a policy's looks came from the two camera looks
(2026-12-24). So the frames are moved right by du and down by dv pixels (every row, the fingers' too, edge pixels
repeated), and (du, dv) is hill-climbed from (0, 0) over the eight neighbours at steps of STEPS pixels, moving while
the policy's plain graded phase mix (its pad misses graded as the headline's, without the perturbed copies) strictly
falls. At the offset found, the headline's own components are computed on the shifted frames: the late and early
TTA-graded pad misses and the TTA premature closes (s2r.gap.metrics.open_loop_agreement).

The offset is also a reading of the camera: in the tables' logs a camera off its calibration gives 8-21 pixels at
64 on the larger axis, every other look 7 at most (5 or less for all but one pair). numpy, s2r.contract and
s2r.gap only: the policy comes in as a function, as the replay runs it.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from s2r import contract

from .calibration import REAIMED_KEYS, phase_mix
from .metrics import TTA_VIEWS, open_loop_agreement, tta_views

STEPS = (4, 2, 1)
"""the hill climb's steps in pixels, coarse to fine"""

CAMERA_OFF_PX = 8
"""a re-aim offset this large on its larger axis (pixels of a 64-pixel-wide frame) reads as a camera off its
calibration: the tables' miscalibrated cameras gave 8-21, every other look 7 at most (docs/decisions.md, 2026-12-24)"""

Act = Callable[[np.ndarray], np.ndarray]
"""(images [N, H, W, C] uint8, the log's frames shifted) -> actions [N, A] in controller units, at the frames' states"""


def shifted(imgs: np.ndarray, du: int, dv: int) -> np.ndarray:
    """[N, H, W, C] frames moved right by ``du`` and down by ``dv`` pixels, edge pixels repeated."""
    h, w = imgs.shape[1:3]
    ys, xs = np.clip(np.arange(h) - dv, 0, h - 1), np.clip(np.arange(w) - du, 0, w - 1)
    return np.ascontiguousarray(imgs[:, ys][:, :, xs])


def camera_off(r: dict | None, width: int) -> int | None:
    """The re-aim's offset on its larger axis in pixels at 64 wide where it reads as a camera off its calibration
    (CAMERA_OFF_PX or more), else None."""
    if not r or r.get("shift_px") is None:
        return None
    px = round(max(abs(x) for x in r["shift_px"]) * 64 / width)
    return px if px >= CAMERA_OFF_PX else None


def climb(criterion: Callable[[tuple], float]) -> tuple[int, int]:
    """The offset where ``criterion`` stops falling: from (0, 0), the best of the eight neighbours at each step of
    STEPS in turn, taken while it is strictly lower."""
    cur = (0, 0)
    for step in STEPS:
        while True:
            best = min(((cur[0] + a * step, cur[1] + b * step) for a in (-1, 0, 1) for b in (-1, 0, 1)),
                       key=criterion)
            if criterion(best) >= criterion(cur):
                break
            cur = best
    return cur


def components(a: np.ndarray, views: np.ndarray, logged: np.ndarray, quat: np.ndarray, scale: np.ndarray) -> list:
    """The headline's components (REAIMED_KEYS) of actions ``a`` and their perturbed copies ``views``, against
    the logged actions on the same frames; a copy that is the action itself gives the plain graded misses."""
    o = open_loop_agreement(a, logged, scale, tcp_quat=quat, views=views)
    return [o[m] for m in REAIMED_KEYS]


def reaim(act: Act, imgs: np.ndarray, states: np.ndarray, logged: np.ndarray, stamps, scale: np.ndarray,
          k: int) -> dict:
    """The log re-aimed for one policy: ``imgs`` [N, H, W, C] and ``states`` [N, S] as the replay gave them,
    ``logged`` [N, A] the action logged with each frame (NaN rows where none or where the frame had no joint state:
    left out), ``stamps`` the frames' stamps (the TTA copies' noise seeds), ``scale`` the action scale, ``k`` the
    approach share of the criterion's mix. Returns the offset (pixels, right and down), the criterion at (0, 0) and
    there, and the headline's components on the shifted frames; None values where no frame has a logged action."""
    ok = np.isfinite(logged).all(1)
    if not ok.any():
        return dict(shift_px=None, note="no frame with a logged action and a joint state: nothing to re-aim on")
    L = logged[ok]
    qw = contract.STATE.index("tcp_pose.qw")
    quat = states[ok, qw:qw + 4].astype(np.float64)
    seen: dict = {}

    def criterion(s: tuple) -> float:  # the plain graded phase mix: the action its own only copy
        if s not in seen:
            a = act(shifted(imgs, *s))[ok]
            seen[s] = phase_mix(*(0.0 if c is None else c for c in components(a, a[:, None], L, quat, scale)), k)
        return seen[s]

    best = climb(criterion)
    im = shifted(imgs, *best)
    views = tta_views(im, stamps)
    a, v = act(im), np.stack([act(views[name]) for name in TTA_VIEWS], 1)
    late, early, closes = components(a[ok], v[ok], L, quat, scale)
    return dict(shift_px=[int(best[0]), int(best[1])], evaluations=len(seen), k=int(k),
                criterion_before=seen[(0, 0)], criterion_after=seen[best],
                late_tta_graded_pad_miss=late, early_tta_graded_pad_miss=early, tta_premature_close_fraction=closes,
                note="the frames moved as a whole by shift_px (right, down) where that best explains the policy's "
                     "disagreement with the logged commands: a camera off its calibration moves the whole picture "
                     "and the closed loop re-aims around it; the components are the headline's on the moved frames")
