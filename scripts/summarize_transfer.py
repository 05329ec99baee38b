"""Summarize a transfer run's finished pairs (OUT/pairs/*.json) without running anything: transfer.json's verdict,
the scatter, and results/transfer_<tag>.json. For a benchmark stopped before its last pairs (it resumes later).

    python scripts/summarize_transfer.py --out runs/transfer --tag 2026-12-16
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from s2r.gap.calibration import summarize  # noqa: E402
from s2r.io import write_json  # noqa: E402
from s2r.transfer import plot_pairs, verdict_lines  # noqa: E402
from provenance import git_commit  # noqa: E402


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
    commit = git_commit()
    write_json(ROOT / "results" / f"transfer_{args.tag}.json", dict(
        summarized_by="scripts/summarize_transfer.py", commit=commit, date=time.strftime("%Y-%m-%d"),
        pairs_finished=len(pairs), headline=res["headline"], metrics=res["metrics"],
        lodo_predictions=res["lodo_predictions"],
        pairs=[{k: p[k] for k in ("policy", "domain", "success_rate", "episodes", "gap")} for p in pairs]))
    print("\n".join(verdict_lines(res)))


if __name__ == "__main__":
    main()
