"""Summarize a transfer run's finished pairs (OUT/pairs/*.json) without running anything: transfer.json's verdict,
the scatter (OUT/transfer_<tag>.png), and results/transfer_<tag>.json. For a benchmark stopped before its last
pairs (it resumes later), or another reading of finished ones.

    python scripts/summarize_transfer.py --out runs/transfer --tag 2026-12-16
    python scripts/summarize_transfer.py --out runs/y --headline phase_mix_per_policy --without-domains nudged_camera shifted_camera --tag Y_no_camera
    python scripts/summarize_transfer.py --out runs/t16 --with-table results/transfer_2026-12-21_t15_heldout.json \
        --held-out-policies NEW1 NEW2 --tag 2026-12-21_t16_all   # a committed table's pairs joined, new ones held out

``--with-table`` joins a committed table's pairs (those of a (policy, domain) OUT has not measured itself): a table
made on another machine whose gap logs were the same (the same domains and log seeds) grows by the new policies
without rerunning the old ones, whose bundles may be gone.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from s2r.gap.calibration import held_out_policies, summarize  # noqa: E402
from s2r.io import write_json  # noqa: E402
from s2r.transfer import plot_pairs, verdict_lines  # noqa: E402
from provenance import git_commit  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--tag", default=time.strftime("%Y-%m-%d"))
    ap.add_argument("--png", type=Path, help="also copy the scatter here")
    ap.add_argument("--with-table", type=Path, nargs="*", default=[], metavar="RESULTS_JSON")
    ap.add_argument("--held-out-policies", nargs="*", default=[], metavar="NAME")
    ap.add_argument("--headline", metavar="METRIC", help="a headline fixed in advance (s2r transfer --headline)")
    ap.add_argument("--without-domains", nargs="*", default=[], metavar="NAME",
                    help="leave these domains' pairs out (a reading of the table without them)")
    args = ap.parse_args()
    pairs = [json.loads(f.read_text()) for f in sorted((args.out / "pairs").glob("*.json"))]
    pairs = [p for p in pairs if p["domain"] not in args.without_domains]
    own = len(pairs)
    for table in args.with_table:
        have = {(p["policy"], p["domain"]) for p in pairs}
        pairs += [p for p in json.loads(table.read_text())["pairs"] if (p["policy"], p["domain"]) not in have]
    res = summarize(pairs, headline=args.headline)
    # named for the tag: OUT/transfer.png stays the scatter of the verdict in OUT/transfer.json, which a fixed
    # headline or a joined table would change
    plot_pairs(pairs, res, args.out / f"transfer_{args.tag}.png")
    if args.png:
        plot_pairs(pairs, res, args.png)
    commit = git_commit()
    held = held_out_policies(pairs, args.held_out_policies, headline=args.headline) if args.held_out_policies else None
    write_json(ROOT / "results" / f"transfer_{args.tag}.json", dict(
        summarized_by="scripts/summarize_transfer.py " + " ".join(sys.argv[1:]), commit=commit,
        date=time.strftime("%Y-%m-%d"), with_tables=[str(t) for t in args.with_table], held_out_policies=held,
        rank_ceilings=res["rank_ceilings"], pairs_finished=len(pairs), headline=res["headline"], metrics=res["metrics"],
        lodo_predictions=res["lodo_predictions"], joined_pairs=len(pairs) - own,
        # the joined tables' pairs are in their own files: only OUT's are written again
        pairs=[{k: p[k] for k in ("policy", "domain", "success_rate", "episodes", "gap")} for p in pairs[:own]]))
    print("\n".join(verdict_lines(res)))
    if held:
        from bench_transfer import held_out_lines

        print("\n" + "\n".join(held_out_lines(held)))


if __name__ == "__main__":
    main()
