"""Small line and histogram plots drawn with OpenCV: the replay's figures in milliseconds.

matplotlib cost the replay of a 73-frame log over three seconds (its import, then laying out 14 axes of ticks and
text), more than decoding and running the policy on every frame; these panels say the same with no layout pass.
"""

from __future__ import annotations

import cv2
import numpy as np

COLORS = [(31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189), (140, 86, 75),
          (227, 119, 194)]  # RGB
FONT = cv2.FONT_HERSHEY_SIMPLEX


def text(img: np.ndarray, s: str, xy: tuple[int, int], scale: float = 0.4, color=(0, 0, 0)) -> None:
    cv2.putText(img, s, (int(xy[0]), int(xy[1])), FONT, scale, color, 1, cv2.LINE_AA)


def _fmt(v: float) -> str:
    return f"{v:.3g}"


class Panel:
    """A plotting area at (x, y) of size (w, h) on an RGB canvas, with data limits and labelled ticks."""

    def __init__(self, img: np.ndarray, x: int, y: int, w: int, h: int, xlim, ylim, title: str = ""):
        self.img, self.x, self.y, self.w, self.h = img, x, y, w, h
        self.xlim = (float(xlim[0]), float(xlim[1]) if xlim[1] > xlim[0] else float(xlim[0]) + 1.0)
        self.ylim = (float(ylim[0]), float(ylim[1]) if ylim[1] > ylim[0] else float(ylim[0]) + 1.0)
        cv2.rectangle(img, (x, y), (x + w, y + h), (0, 0, 0), 1)
        for v in (self.ylim[0], (self.ylim[0] + self.ylim[1]) / 2, self.ylim[1]):
            py = self.py(v)
            cv2.line(img, (x - 3, py), (x, py), (0, 0, 0), 1)
            text(img, _fmt(v), (x - 38, py + 4), 0.33)
        for v in (self.xlim[0], self.xlim[1]):
            text(img, _fmt(v), (self.px(v) - 8, y + h + 13), 0.33)
        if title:
            text(img, title, (x + 4, y - 5), 0.4)

    def px(self, v) -> np.ndarray:
        return (self.x + (np.asarray(v, float) - self.xlim[0]) / (self.xlim[1] - self.xlim[0]) * self.w).astype(int)

    def py(self, v) -> np.ndarray:
        v = np.clip(np.asarray(v, float), *self.ylim)
        return (self.y + self.h - (v - self.ylim[0]) / (self.ylim[1] - self.ylim[0]) * self.h).astype(int)

    def line(self, xs, ys, color, dashed: bool = False) -> None:
        pts = np.stack([self.px(xs), self.py(ys)], 1).reshape(-1, 1, 2).astype(np.int32)
        if dashed:
            for k in range(0, len(pts) - 1, 2):
                cv2.line(self.img, tuple(pts[k, 0]), tuple(pts[k + 1, 0]), color, 1, cv2.LINE_AA)
        else:
            cv2.polylines(self.img, [pts], False, color, 1, cv2.LINE_AA)
        if len(pts) < 50:
            for p in pts[:, 0]:
                cv2.circle(self.img, tuple(p), 2, color, -1, cv2.LINE_AA)

    def bars(self, edges: np.ndarray, heights: np.ndarray, color, alpha: float = 0.5) -> None:
        layer = self.img.copy()
        for x0, x1, hgt in zip(edges[:-1], edges[1:], heights):
            cv2.rectangle(layer, (int(self.px(x0)), int(self.py(hgt))), (int(self.px(x1)), int(self.py(0))), color, -1)
        cv2.addWeighted(layer, alpha, self.img, 1 - alpha, 0, dst=self.img)


def canvas(w: int, h: int) -> np.ndarray:
    return np.full((h, w, 3), 255, np.uint8)


def legend(img: np.ndarray, items: list[tuple[str, tuple]], x: int, y: int) -> None:
    for k, (label, color) in enumerate(items):
        cv2.rectangle(img, (x, y + 14 * k - 8), (x + 10, y + 14 * k), color, -1)
        text(img, label, (x + 14, y + 14 * k), 0.35)
