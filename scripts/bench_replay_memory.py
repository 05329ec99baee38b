"""Peak memory of `s2r replay` over long logs: 1080p JPEG logs of growing length, each replayed in a fresh process
whose peak RSS is read from the kernel. Flat means the peak does not grow with the log.

    python scripts/bench_replay_memory.py [--policy BUNDLE] [--frames 100 1000 3000 10000] [--out results/X.json]

The frames are one 1920x1080 JPEG (~23 kB, a smooth gradient) repeated; only the length changes between the logs.
`peak_rss_mb` and `write_images` are also the memory test's (tests/test_replay.py).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
T0 = 1_700_000_000_000_000_000

_CHILD = ("import resource, subprocess, sys; r = subprocess.run(sys.argv[1:], capture_output=True, text=True); "
          "print(r.returncode, resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss // 1024); "
          "print(r.stderr[-1500:], file=sys.stderr)")


def peak_rss_mb(policy: Path, log: Path, out: Path) -> int:
    """`s2r replay --no-figures` in a fresh process, its peak RSS (MB) read from the kernel by a parent that has no
    other child."""
    r = subprocess.run([sys.executable, "-c", _CHILD, sys.executable, "-m", "s2r", "replay", "--policy", str(policy),
                        "--mcap", str(log), "--out", str(out), "--no-figures"],
                       capture_output=True, text=True, cwd=ROOT, timeout=600)
    rc, mb = r.stdout.split()
    if rc != "0":
        raise RuntimeError(f"s2r replay of {log} failed: {r.stderr}")
    return int(mb)


def write_images(path: Path, n: int, h: int, w: int, fmt: str) -> Path:
    """n frames of h x w: raw rgb8, or one JPEG repeated (what a camera's CompressedImage stream weighs)."""
    from mcap_ros2.writer import Writer

    from s2r.deploy.ros2msgs import SCHEMAS, header

    yy, xx = np.indices((h, w))
    img = np.dstack([(xx * 255 // w), (yy * 255 // h), ((xx + yy) % 256)]).astype(np.uint8)
    with open(path, "wb") as f:
        wr = Writer(f)
        if fmt == "jpeg":
            s = wr.register_msgdef("sensor_msgs/msg/CompressedImage", SCHEMAS["sensor_msgs/msg/CompressedImage"])
            data = cv2.imencode(".jpg", img[..., ::-1])[1].tobytes()
        else:
            s = wr.register_msgdef("sensor_msgs/msg/Image", SCHEMAS["sensor_msgs/msg/Image"])
        for i in range(n):
            t = T0 + i * 33_000_000
            msg = ({"header": header(t, "cam"), "format": "jpeg", "data": data} if fmt == "jpeg" else
                   {"header": header(t, "cam"), "height": h, "width": w, "encoding": "rgb8", "is_bigendian": 0,
                    "step": w * 3, "data": np.roll(img, i, axis=1).tobytes()})
            wr.write_message("/cam/image", s, msg, log_time=t, publish_time=t)
        wr.finish()
    return path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--policy", type=Path)
    ap.add_argument("--frames", type=int, nargs="+", default=[100, 1000, 3000, 10000])
    ap.add_argument("--out", type=Path, help="also write the figures here (JSON)")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="s2r-bench-memory-"))
    if args.policy is None:
        sys.path.insert(0, str(Path(__file__).resolve().parent))
        from bench_policy import default_bundle

        args.policy = default_bundle(tmp)
    rows = []
    for n in args.frames:
        log = write_images(tmp / f"j{n}.mcap", n, 1080, 1920, "jpeg")
        t = time.time()
        mb = peak_rss_mb(args.policy, log, tmp / f"o{n}")
        fps = json.loads((tmp / f"o{n}" / "report.json").read_text())["frames_per_s"]
        rows.append(dict(frames=n, peak_rss_mb=mb, frames_per_s=round(fps, 1), process_wall_s=round(time.time() - t, 1)))
        print(f"{n:6d} frames: peak RSS {mb} MB, {fps:.0f} frames/s", flush=True)
        log.unlink()
    res = dict(command="python scripts/bench_replay_memory.py " + " ".join(sys.argv[1:]), policy=str(args.policy),
               runs=rows, growth_mb=rows[-1]["peak_rss_mb"] - rows[0]["peak_rss_mb"])
    print(json.dumps(res))
    if args.out:
        from s2r.io import write_json

        write_json(args.out, res)


if __name__ == "__main__":
    main()
