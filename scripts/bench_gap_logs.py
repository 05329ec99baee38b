"""The gap logs a transfer table records before its pairs, timed from nothing: one expert-driven log per domain,
as `s2r transfer` writes them (the same seeds, episodes and size), and whether each is byte for byte another
folder's (the logs of an earlier table: the same seeds must give the same frames on any machine).

    python scripts/bench_gap_logs.py --out runs/gap_logs [--against runs/transfer/logs] [--log-episodes 100]

Writes results/gap_logs_<tag>.json (command, commit, seconds per log, total minutes, sameness).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from s2r.deploy.bundle import sha256  # noqa: E402
from s2r.io import write_json  # noqa: E402
from s2r.randomizers.profiles import domain_names  # noqa: E402
from s2r.transfer import TransferConfig, gap_log  # noqa: E402
from provenance import git_commit  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--against", type=Path, help="a folder of earlier logs to compare with, byte for byte")
    ap.add_argument("--domains", nargs="+", default=domain_names())
    ap.add_argument("--log-episodes", type=int, default=100)  # bench_transfer.py's
    ap.add_argument("--size", type=int, default=64)
    ap.add_argument("--tag", default=time.strftime("%Y-%m-%d"))
    args = ap.parse_args()
    cfg = TransferConfig(policies=[], domains=args.domains, out=args.out, log_episodes=args.log_episodes)
    t0, logs = time.time(), {}
    for d in args.domains:
        t = time.time()
        log = gap_log(cfg, d, args.size)
        old = args.against / log.name if args.against else None
        logs[d] = dict(seconds=time.time() - t, bytes=log.stat().st_size,
                       same_as_against=sha256(log) == sha256(old) if old is not None and old.exists() else None)
        print(d, f"{logs[d]['seconds']:.1f} s", "same" if logs[d]["same_as_against"] else "", flush=True)
    write_json(ROOT / "results" / f"gap_logs_{args.tag}.json",
               dict(command="python scripts/bench_gap_logs.py " + " ".join(sys.argv[1:]), commit=git_commit(),
                    date=time.strftime("%Y-%m-%d"), total_min=(time.time() - t0) / 60, logs=logs))
    print(f"{len(logs)} logs in {(time.time() - t0) / 60:.1f} min")


if __name__ == "__main__":
    main()
