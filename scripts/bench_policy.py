"""Latency of an exported policy.pt on the CPU at batch 1 (median, p99) and throughput at batch 64.

    python scripts/bench_policy.py --policy runs/demo/bundle [--threads 1]

Without --policy, a freshly initialized policy of the default architecture is exported to a temporary folder
(same network, same cost).
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np
import torch


def default_bundle(tmp: Path) -> Path:
    from s2r.export import ExportConfig, run
    from s2r.checkpoint import init_checkpoint

    ckpt = init_checkpoint(tmp / "ckpt.pt")
    run(ExportConfig(checkpoint=ckpt, out=tmp / "bundle", reference_episodes=4))
    return tmp / "bundle"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--policy", type=Path)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--iters", type=int, default=500)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    with tempfile.TemporaryDirectory() as tmp:
        bundle = args.policy or default_bundle(Path(tmp))
        from s2r.deploy import load_policy

        p = load_policy(bundle)
        h, w, c = p.image_shape
        dim = p.meta["observation"]["state"]["dim"]
        size = sum(f.stat().st_size for f in Path(bundle).iterdir() if f.is_file())
        pt = (Path(bundle) / "policy.pt").stat().st_size
        m = p.module
        with torch.no_grad():
            img1, st1 = torch.randint(0, 256, (1, h, w, c), dtype=torch.uint8), torch.zeros(1, dim)
            for _ in range(50):
                m(img1, st1)
            ts = []
            for _ in range(args.iters):
                t = time.perf_counter()
                m(img1, st1)
                ts.append(time.perf_counter() - t)
            img64, st64 = torch.randint(0, 256, (64, h, w, c), dtype=torch.uint8), torch.zeros(64, dim)
            for _ in range(5):
                m(img64, st64)
            t = time.perf_counter()
            n = 40
            for _ in range(n):
                m(img64, st64)
            thr = 64 * n / (time.perf_counter() - t)
    ts = np.array(ts) * 1e3
    res = dict(batch1_median_ms=float(np.median(ts)), batch1_p99_ms=float(np.percentile(ts, 99)),
               batch64_frames_per_s=thr, threads=args.threads, policy_pt_bytes=pt, bundle_bytes=size)
    print(f"policy.pt batch 1: median {res['batch1_median_ms']:.2f} ms, p99 {res['batch1_p99_ms']:.2f} ms "
          f"({args.threads} thread); batch 64: {thr:.0f} frames/s; policy.pt {pt / 1e6:.2f} MB, bundle {size / 1e6:.2f} MB")
    print(json.dumps(res))


if __name__ == "__main__":
    main()
