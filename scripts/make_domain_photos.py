"""Write the photographs the held-out domains texture the table and floor with (randomizers/domains/photos/).

They are real camera frames from ../shared/data/mcap/spot_cameras_ros2.mcap (Boston Dynamics Spot, from the
Unlicense'd test bags of ctu-vras/ros-utils; see that folder's README): nothing the simulator rendered, nothing a
training profile contains. Each frame is decoded by s2r's own reader and decoder and cut into square crops, saved
as small JPEGs so the domains work on a fresh clone without the shared logs.

    python scripts/make_domain_photos.py [--mcap ../shared/data/mcap/spot_cameras_ros2.mcap]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from s2r.deploy.decode import decode  # noqa: E402
from s2r.deploy.reader import iter_messages  # noqa: E402

OUT = ROOT / "randomizers" / "domains" / "photos"
TOPICS = {"/spot/camera/hand_color/image": "spot_hand", "/spot/camera/frontleft/image": "spot_frontleft"}


def crops(img: np.ndarray, size: int = 256) -> list[np.ndarray]:
    """Two square crops (left and right halves' centres) of a frame, resized to size x size."""
    h, w = img.shape[:2]
    s = min(h, w // 2)
    return [cv2.resize(img[(h - s) // 2:(h + s) // 2, x:x + s], (size, size), interpolation=cv2.INTER_AREA)
            for x in ((w // 2 - s) // 2, w // 2 + (w // 2 - s) // 2)]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mcap", type=Path, default=ROOT.parent / "shared" / "data" / "mcap" / "spot_cameras_ros2.mcap")
    args = ap.parse_args()
    OUT.mkdir(parents=True, exist_ok=True)
    for m in iter_messages(args.mcap, topics=set(TOPICS)):
        if m.topic not in TOPICS or m.kind != "raw" or isinstance(m.msg, Exception):
            continue
        img = decode(m.kind, m.msg).image
        img = np.repeat(img[..., :1], 3, axis=2) if img.ndim == 2 or img.shape[2] == 1 else img[..., :3]
        for k, c in enumerate(crops(img)):
            f = OUT / f"{TOPICS[m.topic]}_{k}.jpg"
            cv2.imwrite(str(f), cv2.cvtColor(c, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 85])
            print(f.relative_to(ROOT), c.shape)


if __name__ == "__main__":
    main()
