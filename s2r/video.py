"""Episode videos: the wrist camera as the policy saw it beside a third-person view, the decision, the action and
the outcome written on the frames; mp4 (H.264) through imageio-ffmpeg, ManiSkill's own video dependency."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

BAND_LINES = 3  # seed and decision, the action, the outcome


def compose(wrist: np.ndarray, third: np.ndarray, lines: list[str], colour=(255, 255, 255)) -> np.ndarray:
    """One video frame: the wrist view scaled (nearest: its pixels stay visible) to the third-person view's
    height, side by side, over a dark band of ``BAND_LINES`` text lines (below the views: the dice is near the
    bottom of the third-person view, and every frame of a video has one size)."""
    h = third.shape[0]
    w = cv2.resize(wrist, (h * wrist.shape[1] // wrist.shape[0], h), interpolation=cv2.INTER_NEAREST)
    views = np.concatenate([w, third[..., :3]], axis=1)
    band = np.full((14 * BAND_LINES + 6, views.shape[1], 3), 24, np.uint8)
    for k, text in enumerate(lines[:BAND_LINES]):
        cv2.putText(band, text, (6, 16 + 14 * k), cv2.FONT_HERSHEY_SIMPLEX, 0.42, colour, 1, cv2.LINE_AA)
    return np.concatenate([views, band], axis=0)


def reel_frames(reel: dict, seed: int, decisions: int) -> list[np.ndarray]:
    """The frames of one episode's reel ({frames: [(decision, action, wrist, third)], success})."""
    out = []
    last = reel["frames"][-1][0] if reel["frames"] else 0
    for t, action, wrist, third in reel["frames"]:
        act = "reset" if action is None else "a=" + " ".join(f"{x:+.2f}" for x in action)
        lines = [f"seed {seed}  decision {t}/{decisions}", act]
        colour = (255, 255, 255)
        if t == last and reel.get("success") is not None:
            lines.append("SUCCESS" if reel["success"] else "FAILED")
            colour = (120, 255, 120) if reel["success"] else (255, 120, 120)
        out.append(compose(wrist, third, lines, colour))
    return out


def write_mp4(path: str | Path, frames: list[np.ndarray], fps: float) -> Path:
    """H.264 mp4, written to a temporary name and moved into place (no half-written video on a kill)."""
    import imageio.v2 as imageio

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name("." + path.stem + ".tmp.mp4")
    # x264's ultrafast preset: the encoder shares the 2 cores with the simulators; on these frames 2.0 ms a frame
    # against veryfast's 2.9 and medium's ~7, files ~2x veryfast's (~30 kB a second of video)
    with imageio.get_writer(tmp, fps=fps, codec="libx264", quality=7, macro_block_size=1, ffmpeg_log_level="error",
                            output_params=["-preset", "ultrafast"]) as w:
        for f in frames:
            w.append_data(f)
    tmp.replace(path)
    return path


def write_gif(path: str | Path, mp4: str | Path, fps: float = 10.0, width: int = 384) -> Path:
    """A looping GIF of an mp4 (the README's picture of a grasp), scaled to ``width``, written atomically."""
    import cv2
    import imageio.v2 as imageio
    from PIL import Image

    frames = []
    with imageio.get_reader(str(mp4)) as r:
        for f in r:
            h = int(round(f.shape[0] * width / f.shape[1]))
            frames.append(Image.fromarray(cv2.resize(f, (width, h), interpolation=cv2.INTER_AREA)))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name("." + path.stem + ".tmp.gif")
    frames[0].save(tmp, save_all=True, append_images=frames[1:], duration=int(1000 / fps), loop=0, optimize=True)
    tmp.replace(path)
    return path
