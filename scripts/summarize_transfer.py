"""Summarize a transfer run's finished pairs (OUT/pairs/*.json) without running anything: transfer.json's verdict,
the scatter, and results/transfer_<tag>.json. For a benchmark stopped before its last pairs (it resumes later).

    python scripts/summarize_transfer.py --out runs/transfer --tag 2026-12-16
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from s2r.gap.calibration import summarize  # noqa: E402
from s2r.io import write_json  # noqa: E402
from s2r.transfer import plot_pairs  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--tag", default=time.strftime("%Y-%m-%d"))
    ap.add_argument("--png", type=Path, help="also copy the scatter here")
    args = ap.parse_args()
    pairs = [json.loads(f.read_text()) for f in sorted((args.out / "pairs").glob("*.json"))]
    res = summarize(pairs)
    plot_pairs(pairs, res, args.out / "transfer.png")
    if args.png:
        plot_pairs(pairs, res, args.png)
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                            cwd=ROOT).stdout.strip()
    h = res["headline"]
    write_json(ROOT / "results" / f"transfer_{args.tag}.json", dict(
        summarized_by="scripts/summarize_transfer.py", commit=commit, date=time.strftime("%Y-%m-%d"),
        pairs_finished=len(pairs), headline=h, metrics=res["metrics"], lodo_predictions=res["lodo_predictions"],
        pairs=[{k: p[k] for k in ("policy", "domain", "success_rate", "episodes", "gap")} for p in pairs]))
    print(f"{len(pairs)} pairs; headline {h['metric']}: Pearson r {h['pearson']:.3f}, MMRV {h['mmrv']:.3f} per "
          f"domain (SimplerEnv's), {h['mmrv_pooled']:.3f} pooled, "
          f"leave-one-domain-out within 10 points {h['lodo_within_10']:.2f}; Spearman within policy "
          f"{ {k: (round(v, 2) if v is not None else None) for k, v in h['spearman_within'].items()} }")
    for m, s in res["metrics"].items():
        f = lambda v: "n/a" if v is None else f"{v:+.3f}"  # noqa: E731  (a metric no pair has)
        print(f"  {m:<16} Pearson {f(s['pearson'])}  MMRV {f(s['mmrv'])} / {f(s['mmrv_pooled'])} pooled  "
              f"Spearman within (worst) "
              f"{s['spearman_within_max']}")


if __name__ == "__main__":
    main()
