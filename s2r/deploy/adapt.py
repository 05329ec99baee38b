"""Real camera frames -> the policy camera's view: crop to its field of view and square aspect, fix the colour
order, resize to its resolution. What follows (normalization) is the bundle's own preprocessing module."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import cv2
import numpy as np

from .decode import Decoded, compressed_size_hint, decode, raw_size


@dataclass
class CropPlan:
    x0: float
    y0: float
    x1: float
    y1: float
    reduce: int
    note: str
    mismatch: str = ""
    """a calibration for another resolution than the frames', said (its intrinsics are scaled to the frames)"""

    def as_dict(self) -> dict:
        return dict(box=[round(self.x0, 1), round(self.y0, 1), round(self.x1, 1), round(self.y1, 1)],
                    jpeg_reduce=self.reduce, note=self.note, calibration_mismatch=self.mismatch or None)


def plan_crop(width: int, height: int, image_meta: dict, intrinsics: Optional[dict]) -> CropPlan:
    """The rectangle of the real frame that the policy's camera would see."""
    size = image_meta["height"]
    mismatch = ""
    if intrinsics and intrinsics.get("fx", 0) > 0 and intrinsics.get("fy", 0) > 0:
        sx = width / intrinsics["width"] if intrinsics.get("width") else 1.0
        sy = height / intrinsics["height"] if intrinsics.get("height") else 1.0
        if (sx, sy) != (1.0, 1.0):
            mismatch = (f"the calibration is for {intrinsics['width']}x{intrinsics['height']}, the frames are "
                        f"{width}x{height}: intrinsics scaled by {sx:.3g} x {sy:.3g}"
                        + (" (another aspect ratio: check the pairing)" if abs(sx - sy) > 0.01 * max(sx, sy) else ""))
        fx, fy = intrinsics["fx"] * sx, intrinsics["fy"] * sy
        cx, cy = intrinsics["cx"] * sx, intrinsics["cy"] * sy
        hw, hh = fx * np.tan(image_meta["fov_x_rad"] / 2), fy * np.tan(image_meta["fov_y_rad"] / 2)
        note = "CameraInfo: cropped to the policy's field of view"
        k = min(1.0, cx / hw, (width - cx) / hw, cy / hh, (height - cy) / hh)
        if k < 0.999:
            hw, hh = hw * k, hh * k
            note = f"CameraInfo: the camera sees only {k:.0%} of the policy's field of view; cropped what it has"
    else:
        cx, cy = width / 2, height / 2
        hw = hh = min(width, height) / 2
        note = "no CameraInfo: centre square crop (field of view unknown)"
    crop = 2 * min(hw, hh)
    reduce = 1
    for r in (8, 4, 2):
        if crop / r >= 1.5 * size:
            reduce = r
            break
    return CropPlan(cx - hw, cy - hh, cx + hw, cy + hh, reduce, note, mismatch)


def plan_for(kind: str, msg, image_meta: dict, intrinsics: Optional[dict]) -> CropPlan:
    """plan_crop for a stream's frames, sized from one message (its header where it tells, else decoded)."""
    hint = compressed_size_hint(msg) if kind == "compressed" else raw_size(msg)
    if hint is None:
        h, w = decode(kind, msg, 1).image.shape[:2]
    else:
        w, h = hint
    return plan_crop(w, h, image_meta, intrinsics)


def policy_view(kind: str, msg, plan: CropPlan, size: int) -> tuple[Decoded, Optional[np.ndarray]]:
    """One image message decoded (reduced where the plan allows) and adapted: (Decoded, the policy's uint8 RGB
    [size, size, 3]), or (Decoded, None) for a depth frame. The one path from a camera message to the policy's
    input, for the replay and for the robot (s2r.deploy.onboard)."""
    d = decode(kind, msg, plan.reduce)
    return (d, None) if d.kind == "depth" else (d, adapt(d, plan, size))


def adapt(frame: Decoded, plan: CropPlan, size: int) -> np.ndarray:
    """uint8 RGB [size, size, 3] for the policy (mono frames are repeated over the three channels)."""
    img = frame.image
    s = frame.scale
    x0, y0 = int(round(plan.x0 * s)), int(round(plan.y0 * s))
    x1, y1 = int(round(plan.x1 * s)), int(round(plan.y1 * s))
    h, w = img.shape[:2]
    x0, y0, x1, y1 = max(0, x0), max(0, y0), min(w, max(x1, x0 + 1)), min(h, max(y1, y0 + 1))
    out = resize(img[y0:y1, x0:x1], size, size)
    if out.ndim == 2:
        out = out[..., None]
    if out.shape[2] == 1:
        out = np.repeat(out, 3, axis=2)
    return np.ascontiguousarray(out)


def resize(img: np.ndarray, width: int, height: int) -> np.ndarray:
    """cv2.resize (area) of a view as the decoders return it, copying only what OpenCV cannot read in place: a
    channel-reversed view (BGR) is resized as it lies and reversed after, a view with padded pixels (RGBA's RGB)
    is made contiguous."""
    flip = img.ndim == 3 and img.strides[-1] < 0
    src = img[..., ::-1] if flip else img
    if src.ndim == 3 and src.strides[1] != src.shape[2] * src.itemsize:
        src = np.ascontiguousarray(src)
    out = cv2.resize(src, (width, height), interpolation=cv2.INTER_AREA)
    return out[..., ::-1] if flip and out.ndim == 3 else out


def thumbnail(img: np.ndarray, longest: int = 640) -> tuple[np.ndarray, float]:
    """A copy at most ``longest`` pixels on its longer side (the figures' originals), and its scale."""
    h, w = img.shape[:2]
    k = min(1.0, longest / max(h, w))
    if k == 1.0:
        return np.array(img), 1.0
    out = resize(img, max(1, round(w * k)), max(1, round(h * k)))
    return (out[..., None] if out.ndim == 2 else out), k
