"""Procedural textures (solid, checker, stripes, noise, gradient), image textures, and the dice atlas."""

from __future__ import annotations

from functools import lru_cache
from importlib.resources import files
from pathlib import Path

import cv2
import numpy as np

PATTERNS = ("solid", "checker", "stripes", "noise", "gradient", "image")
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp")
# through the package's resources (not the source tree), and without importing s2r.tasks (the simulator)
DICE_ATLAS = files("s2r").joinpath("tasks", "assets", "dice", "dice.png")


def procedural(kind: str, c1, c2, scale: float, angle: float, seed: int, size: int = 128,
               image_dir: str = "") -> np.ndarray:
    """An RGBA uint8 texture. ``scale`` is the number of pattern periods across the texture."""
    c1, c2 = np.asarray(c1, np.float32)[:3], np.asarray(c2, np.float32)[:3]
    yy, xx = np.mgrid[0:size, 0:size].astype(np.float32) / size
    ca, sa = np.cos(angle), np.sin(angle)
    u, v = ca * xx + sa * yy, -sa * xx + ca * yy
    if kind == "image":
        img = _image(image_dir, seed, size)
        if img is not None:
            return np.dstack([img, np.full((size, size), 255, np.uint8)])
        kind = "noise"  # no image folder given: fall back to noise
    if kind == "solid":
        t = np.zeros((size, size), np.float32)
    elif kind == "checker":
        t = ((np.floor(xx * scale) + np.floor(yy * scale)) % 2).astype(np.float32)
    elif kind == "stripes":
        t = (np.floor(u * scale * 2) % 2).astype(np.float32)
    elif kind == "gradient":
        t = (u - u.min()) / max(float(u.max() - u.min()), 1e-6)
    elif kind == "noise":
        rng = np.random.default_rng(seed)
        cells = max(2, int(scale))
        small = rng.random((cells, cells)).astype(np.float32)
        t = cv2.resize(small, (size, size), interpolation=cv2.INTER_CUBIC)
        t += 0.35 * rng.random((size, size)).astype(np.float32)  # fine grain, like cloth or wood
        t = (t - t.min()) / max(float(t.max() - t.min()), 1e-6)
    else:
        raise ValueError(f"unknown texture pattern {kind!r}; use one of {', '.join(PATTERNS)}")
    rgb = c1[None, None] * (1 - t[..., None]) + c2[None, None] * t[..., None]
    out = np.empty((size, size, 4), np.uint8)
    out[..., :3] = np.clip(rgb * 255, 0, 255).astype(np.uint8)
    out[..., 3] = 255
    return out


@lru_cache(maxsize=4)
def image_files(image_dir: str) -> tuple[str, ...]:
    if not image_dir:
        return ()
    p = Path(image_dir)
    if not p.is_dir():
        raise ValueError(f"texture.image_dir {image_dir}: not a folder; give a folder of .png/.jpg images")
    return tuple(sorted(str(f) for f in p.iterdir() if f.suffix.lower() in IMAGE_SUFFIXES))


def _image(image_dir: str, seed: int, size: int):
    files = image_files(image_dir)
    if not files:
        return None
    img = cv2.imread(files[seed % len(files)], cv2.IMREAD_COLOR)
    if img is None:
        return None
    return cv2.resize(img, (size, size), interpolation=cv2.INTER_AREA)[..., ::-1].copy()


@lru_cache(maxsize=1)
def _dice_mask() -> np.ndarray:
    """1 where the reference atlas has a pip (dark), 0 on the body."""
    ref = cv2.imread(str(DICE_ATLAS), cv2.IMREAD_GRAYSCALE)
    return ((235.0 - ref.astype(np.float32)) / 215.0).clip(0, 1)[..., None]


def dice_atlas(body, pips) -> np.ndarray:
    """The dice atlas re-coloured: body colour where the reference is white, pip colour on the pips."""
    m = _dice_mask()
    body, pips = np.asarray(body, np.float32)[:3], np.asarray(pips, np.float32)[:3]
    rgb = body[None, None] * (1 - m) + pips[None, None] * m
    out = np.empty(m.shape[:2] + (4,), np.uint8)
    out[..., :3] = np.clip(rgb * 255, 0, 255).astype(np.uint8)
    out[..., 3] = 255
    return out


def kelvin_to_rgb(kelvin: float) -> np.ndarray:
    """Approximate sRGB colour of a black body at ``kelvin`` (1000-12000 K), normalized to max 1."""
    t = np.clip(kelvin, 1000, 12000) / 100.0
    r = 1.0 if t <= 66 else 1.2929 * (t - 60) ** -0.1332
    g = (0.3901 * np.log(t) - 0.6318) if t <= 66 else 1.1299 * (t - 60) ** -0.0755
    b = 1.0 if t >= 66 else (0.0 if t <= 19 else 0.5432 * np.log(t - 10) - 1.1962)
    rgb = np.clip(np.array([r, g, b], np.float64), 0, 1)
    return rgb / rgb.max()
