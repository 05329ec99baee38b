"""Refit a bundle's calibration.json from a committed transfer table, without running a pair again.

    python scripts/recalibrate.py --table results/transfer_2026-12-18_t7_pretrained.json \
        --policy gen3_grasp_dice --bundle s2r/pretrained/gen3_grasp_dice [--headline phase_mix_per_policy]

The table's pairs hold every gap metric and success rate, so the verdict (s2r.gap.calibration.summarize) is the one
`s2r transfer` wrote; refitting after the calibration's code changed gives the bundle what a fresh `s2r transfer`
would, from the same pairs.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from s2r.gap.calibration import check_headline, summarize  # noqa: E402
from s2r.io import write_json  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--table", type=Path, required=True, help="a results/transfer_*.json (its pairs)")
    ap.add_argument("--policy", required=True, help="the bundle's name in the table")
    ap.add_argument("--bundle", type=Path, required=True, help="the bundle folder to write calibration.json into")
    ap.add_argument("--headline",
                    help="a headline fixed in advance, as `s2r transfer --headline` (default: the loop's)")
    a = ap.parse_args()
    pairs = json.loads(a.table.read_text())["pairs"]
    names = sorted({p["policy"] for p in pairs})
    if a.policy not in names:
        _fail(f"{a.table}: no policy {a.policy!r} in the table; pass one of {', '.join(names)}")
    try:
        check_headline(a.headline)
    except ValueError as e:
        _fail(f"--headline: {e}")
    cal = summarize(pairs, headline=a.headline)["calibrations"][a.policy]
    if cal is None:
        _fail(f"{a.table}: too few usable pairs of {a.policy!r} to fit a line on; nothing written")
    write_json(a.bundle / "calibration.json", cal)
    v = cal["validation"]
    print(f"{a.bundle / 'calibration.json'}: {cal['metric']} over {v['domains']} domains, Spearman rho "
          f"{v['spearman']}, ranks {v['ranks']}, held out within 10 points {v['lodo_within_10']}/{v['lodo_pairs']}")


def _fail(msg: str) -> None:
    print(f"recalibrate: {msg}", file=sys.stderr)
    sys.exit(2)


if __name__ == "__main__":
    main()
