"""How far each policy's looks can be ranked, and by what, on committed tables (no pair runs again): within each
policy with an order (s2r.gap.calibration.has_order), the Spearman rho of its successes over the looks with

- another policy's *measured* successes on the same looks (the looks' shared order: an oracle no log gives),
- another bundle's headline-family score on the same looks (another policy's errors as the lens),
- the mean z-score of every other bundle's (a consensus of lenses), and
- its own common mix (PHASE_MIX_COMMON) plus a label-free term at weight 0.5 on z-scores.

    python scripts/rank_lenses.py results/transfer_2026-12-22_v19.json results/transfer_2026-12-22_w20.json \\
        [--json results/rank_lenses_2026-12-22.json]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from s2r.gap.calibration import PHASE_MIX_COMMON, add_derived, has_order, mix_name  # noqa: E402
from s2r.gap.validation import spearman  # noqa: E402
from s2r.io import write_json  # noqa: E402
from provenance import git_commit  # noqa: E402

EXTRA_TERMS = ("log_frechet", "kid", "ood", "tta_miss_fraction")
"""the label-free terms tried beside the mix"""


def _z(v) -> np.ndarray:
    v = np.asarray(v, np.float64)
    return (v - v.mean()) / (v.std() + 1e-12)


def lenses(pairs: list[dict]) -> dict:
    """{policy: {reading: rho}} for one table's pairs (policies without an order left out)."""
    looks = sorted({p["domain"] for p in pairs})
    by = {(p["policy"], p["domain"]): p for p in pairs}
    gap = {k: add_derived(dict(p["gap"])) for k, p in by.items()}  # the mixes, for pairs written before them
    pols = sorted({p["policy"] for p in pairs})
    success = {q: [by[q, d]["success_rate"] for d in looks] for q in pols}
    score = {q: _z([gap[q, d][mix_name(PHASE_MIX_COMMON)] for d in looks]) for q in pols}
    out = {}
    for pol in pols:
        if not has_order([by[pol, d] for d in looks]):
            continue
        s, others = success[pol], [q for q in pols if q != pol]
        row = {f"measured_{q}": spearman(success[q], s) for q in others if has_order([by[q, d] for d in looks])}
        row |= {f"lens_{q}": spearman(score[q], s) for q in others}
        row["consensus_of_others"] = spearman(np.mean([score[q] for q in others], axis=0), s)
        row["own"] = spearman(score[pol], s)
        for m in EXTRA_TERMS:
            extra = _z([gap[pol, d][m] for d in looks])
            row[f"own_plus_{m}"] = spearman(score[pol] + 0.5 * extra, s)
        out[pol] = {k: round(float(v), 3) for k, v in row.items()}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("tables", type=Path, nargs="+", metavar="RESULTS_JSON")
    ap.add_argument("--json", type=Path, help="also write the readings here")
    args = ap.parse_args()
    result = {}
    for t in args.tables:
        result[t.name] = lenses(json.loads(t.read_text())["pairs"])
        print(t.name)
        for pol, row in result[t.name].items():
            print(f"  {pol:20s} " + "  ".join(f"{k} {v:+.2f}" for k, v in row.items()))
    if args.json:
        write_json(args.json, dict(command="python scripts/rank_lenses.py " + " ".join(map(str, args.tables)),
                                   commit=git_commit(),
                                   mix=mix_name(PHASE_MIX_COMMON), label_free_weight=0.5, tables=result))


if __name__ == "__main__":
    main()
