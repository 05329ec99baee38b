"""Peak memory of `s2r replay` over long logs: 1080p JPEG logs of growing length, each replayed in a fresh process
whose peak RSS is read from the kernel. Flat means the peak does not grow with the log.

    python scripts/bench_replay_memory.py [--policy BUNDLE] [--frames 100 1000 3000 10000] [--out results/X.json]

The frames are one 1920x1080 JPEG (~23 kB, a smooth gradient) repeated, what the memory test in
tests/test_replay.py writes; only the length changes between the logs.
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

_CHILD = ("import resource, subprocess, sys; r = subprocess.run(sys.argv[1:], capture_output=True, text=True); "
          "print(r.returncode, resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss // 1024); "
          "print(r.stdout.strip().splitlines()[-1] if r.returncode == 0 else r.stderr[-1500:])")


def write_log(path: Path, frames: int) -> None:
    from mcap_ros2.writer import Writer

    from s2r.deploy.ros2msgs import SCHEMAS, header

    yy, xx = np.indices((1080, 1920))
    img = np.dstack([xx * 255 // 1920, yy * 255 // 1080, (xx + yy) % 256]).astype(np.uint8)
    data = cv2.imencode(".jpg", img[..., ::-1])[1].tobytes()
    t0 = 1_700_000_000_000_000_000
    with open(path, "wb") as f:
        w = Writer(f)
        s = w.register_msgdef("sensor_msgs/msg/CompressedImage", SCHEMAS["sensor_msgs/msg/CompressedImage"])
        for i in range(frames):
            t = t0 + i * 33_000_000
            w.write_message("/cam/image", s, {"header": header(t, "cam"), "format": "jpeg", "data": data},
                            log_time=t, publish_time=t)
        w.finish()


def peak_rss_mb(policy: Path, log: Path, out: Path) -> tuple[int, dict]:
    """`s2r replay --no-figures` in a grandchild; its parent has no other child, so RUSAGE_CHILDREN is its peak."""
    cmd = [sys.executable, "-c", _CHILD, sys.executable, "-m", "s2r", "replay", "--policy", str(policy),
           "--mcap", str(log), "--out", str(out), "--no-figures"]
    r = subprocess.run(cmd, capture_output=True, text=True)
    rc, mb = r.stdout.split("\n", 1)[0].split()
    if rc != "0":
        raise SystemExit(f"replay of {log} failed: {r.stdout[-1500:]}")
    return int(mb), json.loads(r.stdout.split("\n", 1)[1])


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
        log = tmp / f"j{n}.mcap"
        write_log(log, n)
        t = time.time()
        mb, rep = peak_rss_mb(args.policy, log, tmp / f"o{n}")
        rows.append(dict(frames=n, peak_rss_mb=mb, frames_per_s=round(rep["frames_per_s"], 1),
                         process_wall_s=round(time.time() - t, 1)))
        print(f"{n:6d} frames: peak RSS {mb} MB, {rep['frames_per_s']:.0f} frames/s", flush=True)
        log.unlink()
    res = dict(command="python scripts/bench_replay_memory.py " + " ".join(sys.argv[1:]), policy=str(args.policy),
               runs=rows, growth_mb=rows[-1]["peak_rss_mb"] - rows[0]["peak_rss_mb"])
    print(json.dumps(res))
    if args.out:
        from s2r.io import write_json

        write_json(args.out, res)


if __name__ == "__main__":
    main()
