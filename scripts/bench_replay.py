"""End-to-end replay speed (decode, adapt, policy, metrics) on 640x480 JPEG streams, and peak memory on a
log of at least 1 GB.

    python scripts/bench_replay.py [--policy BUNDLE] [--gb 1.0] [--keep]

The log is written first (ROS 2 CompressedImage, 640x480 JPEG of textured synthetic scenes, zstd chunks), then
`s2r replay` runs on it in a child process whose peak RSS is read from the kernel.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np


def split_log(path: Path, parts: int) -> Path:
    """The benchmark log cut into ``parts`` logs of consecutive frames (a fleet's many files), in a folder."""
    from mcap.reader import make_reader
    from mcap.writer import Writer

    folder = path.parent / f"{path.stem}_x{parts}"
    folder.mkdir(exist_ok=True)
    with open(path, "rb") as f:  # streamed: the log is 1 GB
        reader = make_reader(f)
        per = -(-reader.get_summary().statistics.message_count // parts)
        out, w, cid = None, None, None
        for i, (schema, channel, m) in enumerate(reader.iter_messages()):
            if i % per == 0:
                if w is not None:
                    w.finish()
                    out.close()
                out = open(folder / f"part_{i // per}.mcap", "wb")
                w = Writer(out, compression="zstd")
                w.start(profile="ros2", library="s2r bench")
                cid = w.register_channel(channel.topic, channel.message_encoding,
                                         w.register_schema(schema.name, schema.encoding, schema.data))
            w.add_message(cid, m.log_time, m.data, m.publish_time)
        w.finish()
        out.close()
    return folder


def replay(policy: Path, mcap: Path, out: Path, extra: list[str]) -> dict:
    cmd = [sys.executable, "-m", "s2r", "replay", "--policy", str(policy), "--mcap", str(mcap), "--out", str(out),
           *extra]
    t = time.time()
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        print(r.stderr[-3000:])
        raise SystemExit(r.returncode)
    rep = json.loads((out / "report.json").read_text())
    return dict(frames=rep["frames"], frames_per_s=rep["frames_per_s"], process_wall_s=time.time() - t)


def write_log(path: Path, gb: float) -> tuple[int, int]:
    from mcap_ros2.writer import Writer

    from s2r.deploy.ros2msgs import SCHEMAS, header

    rng = np.random.default_rng(0)
    # a pool of distinct frames: textured scenes with sensor noise, JPEG quality 90 -> ~70-90 kB, what a
    # 640x480 robot camera stream weighs; moving blobs
    pool = []
    for k in range(64):
        base = cv2.resize(rng.integers(0, 255, (30, 40, 3), dtype=np.uint8), (640, 480), interpolation=cv2.INTER_CUBIC)
        img = cv2.add(base, rng.integers(0, 14, (480, 640, 3), dtype=np.uint8))
        cv2.circle(img, (100 + 7 * k, 240), 30, (30, 30, 220), -1)
        ok, jpg = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 90])
        pool.append(jpg.tobytes())
    target = int(gb * 1e9)
    n, written = 0, 0
    t0 = 1_700_000_000_000_000_000
    with open(path, "wb") as f:
        w = Writer(f, compression="zstd")
        s = w.register_msgdef("sensor_msgs/msg/CompressedImage", SCHEMAS["sensor_msgs/msg/CompressedImage"])
        while written < target:
            data = pool[n % len(pool)]
            t = t0 + n * 33_333_333
            w.write_message("/camera/color/image_raw/compressed", s,
                            {"header": header(t, "camera"), "format": "rgb8; jpeg compressed bgr8", "data": data},
                            log_time=t, publish_time=t)
            n += 1
            written += len(data)
        w.finish()
    return n, path.stat().st_size


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--policy", type=Path)
    ap.add_argument("--gb", type=float, default=1.0)
    ap.add_argument("--keep", action="store_true")
    ap.add_argument("--copy-camera", action="store_true", help="also copy the 1 GB of frames into replay.mcap")
    ap.add_argument("--ray", action="store_true", help="also: the log split into --parts files, replayed in one "
                    "process and on a local Ray cluster (--ray local), frames/s of each, cluster start-up excluded")
    ap.add_argument("--parts", type=int, default=8)
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="s2r-bench-replay-"))
    if args.policy is None:
        sys.path.insert(0, str(Path(__file__).resolve().parent))
        from bench_policy import default_bundle

        args.policy = default_bundle(tmp)
    log = tmp / "big.mcap"
    t = time.time()
    frames, size = write_log(log, args.gb)
    print(f"wrote {log} ({size / 1e9:.2f} GB, {frames} frames of 640x480 JPEG) in {time.time() - t:.0f} s")
    cmd = [sys.executable, "-m", "s2r", "replay", "--policy", str(args.policy), "--mcap", str(log),
           "--out", str(tmp / "report")] + ([] if args.copy_camera else ["--no-copy-camera"])
    t = time.time()
    r = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.time() - t
    if r.returncode != 0:
        print(r.stderr[-3000:])
        raise SystemExit(r.returncode)
    peak_kb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    rep = json.loads((tmp / "report" / "report.json").read_text())
    res = dict(frames=rep["frames"], log_gb=size / 1e9, replay_frames_per_s=rep["frames_per_s"],
               process_wall_s=wall, frames_per_s_incl_startup=rep["frames"] / wall, peak_rss_gb=peak_kb / 1e6,
               cpus=os.cpu_count(), copy_camera=args.copy_camera)
    print(f"replay: {rep['frames']} frames at {rep['frames_per_s']:.0f} frames/s end to end "
          f"({res['frames_per_s_incl_startup']:.0f} frames/s with process start-up); peak RSS "
          f"{res['peak_rss_gb']:.2f} GB on a {res['log_gb']:.2f} GB log")
    print(json.dumps(res))
    if args.ray:
        folder = split_log(log, args.parts)
        extra = [] if args.copy_camera else ["--no-copy-camera"]
        local = replay(args.policy, folder, tmp / "local", extra)
        fleet = replay(args.policy, folder, tmp / "ray", extra + ["--ray", "local"])
        print(f"{args.parts} files: one process {local['frames_per_s']:.0f} frames/s, Ray (local cluster, "
              f"{os.cpu_count()} CPUs) {fleet['frames_per_s']:.0f} frames/s = "
              f"{fleet['frames_per_s'] / local['frames_per_s']:.0%} (cluster and actor start-up excluded)")
        print(json.dumps(dict(parts=args.parts, local=local, ray=fleet)))
    if not args.keep:
        import shutil

        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
