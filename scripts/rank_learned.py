"""A ranker learned across tables, tested on a table it never saw (committed pairs only; no pair runs again).

Within each policy with an order (s2r.gap.calibration.has_order), the raw gap values a replay reports (none uses the
success; LOG_SCALE ones on their log10 scale) are z-scored over that policy's looks, and a ridge regression of its
z-scored successes on them is fitted on every *other* table's policies. A block whose policy shares the held-out
one's name (the shipped bundle on every table, Table U's bundles on Table T) is left out of its training too: the
same bundle's looks would leak its order. The learned weights then rank the held-out policy's looks; the reading is
the Spearman rho of that order with its successes (+1 at best; the rank bar asks >= 0.8), beside the table's own
headline's (sign flipped to match).

    python scripts/rank_learned.py R=results/transfer_2026-12-21_t16_all.json X=results/transfer_2026-12-22_x21.json \\
        [--lam 10] [--same-recipe] [--json results/rank_learned_2026-12-22.json]

``--freeze WEIGHTS_JSON`` fits one set of weights on every block given and writes it; ``--apply WEIGHTS_JSON`` ranks
the given tables' policies with frozen weights (a table made after them: no fit at all).

``--same-recipe`` trains only on the clones of the held-out policy's recipe (its name less the ``_s<seed>``): what a
user with a table of their own recipe on several seeds could fit, not what one new policy can.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from s2r.gap.calibration import LOG_SCALE, add_derived, gap_values, has_order  # noqa: E402
from s2r.gap.validation import spearman  # noqa: E402
from s2r.io import write_json  # noqa: E402
from provenance import git_commit  # noqa: E402

FEATURES = tuple(f"log_{m}" if m in LOG_SCALE else m for m in gap_values({}) if m not in add_derived({}))
"""the raw values a replay reports (s2r.gap.calibration.gap_values less what add_derived sums from them)"""


def _z(v) -> np.ndarray:
    v = np.asarray(v, np.float64)
    sd = v.std(0)
    return (v - v.mean(0)) / np.where(sd > 0, sd, 1.0)


def recipe(policy: str) -> str:
    return re.sub(r"_s\d+$", "", policy)


def blocks(tables: dict[str, dict], feats: list[str] | None = None) -> tuple[dict, list[str]]:
    """{(table, policy): (z-scored features, z-scored success, success, headline rho)} over the policies with an
    order, on ``feats`` (default: the FEATURES every table carries)."""
    feats = feats or [f for f in FEATURES if all(f in p["gap"] for t in tables.values() for p in t["pairs"])]
    out = {}
    for label, t in tables.items():
        within = t.get("headline", {}).get("spearman_within", {})
        for pol in sorted({p["policy"] for p in t["pairs"]}):
            ps = sorted((p for p in t["pairs"] if p["policy"] == pol), key=lambda p: p["domain"])
            if not has_order(ps):
                continue
            s = np.array([p["success_rate"] for p in ps])
            x = np.array([[p["gap"][f] for f in feats] for p in ps], np.float64)
            hl = within.get(pol)
            out[label, pol] = (_z(x), _z(s), s, None if hl is None else -hl)
    return out, feats


def held_out(data: dict, lam: float, same_recipe: bool):
    """(table, policy) -> (weights fitted without that table and without that bundle, blocks fitted on), or None
    where nothing is left to fit on."""
    def weights(label: str, pol: str):
        train = [k for k in data if k[0] != label and k[1] != pol
                 and (not same_recipe or recipe(k[1]) == recipe(pol))]
        return (fit(data, train, lam), len(train)) if train else None
    return weights


def readings(data: dict, weights) -> dict:
    """{table: {policy: {"learned": rho, "headline": rho[, "blocks": n]}}}: each block ranked by the weights
    ``weights(table, policy)`` gives with the blocks they were fitted on (None for frozen ones)."""
    out: dict = {}
    for (label, pol), (x, _, s, hl) in data.items():
        got = weights(label, pol)
        if got is None:
            continue
        w, n = got
        row = dict(learned=round(spearman(x @ w, s), 3), headline=None if hl is None else round(hl, 3))
        out.setdefault(label, {})[pol] = row if n is None else dict(row, blocks=n)
    return out


def fit(data: dict, keys: list, lam: float) -> np.ndarray:
    """Ridge weights on the z-scored blocks ``keys``."""
    xs, ys = np.vstack([data[k][0] for k in keys]), np.concatenate([data[k][1] for k in keys])
    return np.linalg.solve(xs.T @ xs + lam * np.eye(xs.shape[1]), xs.T @ ys)


def _fmt(v) -> str:
    return "none" if v is None else f"{v:+.2f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("tables", nargs="+", metavar="LABEL=RESULTS_JSON")
    ap.add_argument("--lam", type=float, default=10.0, help="the ridge penalty (on z-scored features)")
    ap.add_argument("--same-recipe", action="store_true")
    ap.add_argument("--json", type=Path, help="also write the readings here")
    ap.add_argument("--freeze", type=Path, metavar="WEIGHTS_JSON", help="fit on every block given, write the weights")
    ap.add_argument("--apply", type=Path, metavar="WEIGHTS_JSON", help="rank with these frozen weights, fit nothing")
    args = ap.parse_args()
    tables = {lab: json.loads(Path(p).read_text()) for lab, p in (a.split("=", 1) for a in args.tables)}
    command = "python scripts/rank_learned.py " + " ".join(sys.argv[1:])
    frozen = json.loads(args.apply.read_text()) if args.apply else None
    data, feats = blocks(tables, frozen and frozen["features"])
    weights = (lambda *_: (np.array(frozen["weights"]), None)) if frozen else held_out(data, args.lam, args.same_recipe)
    result = readings(data, weights)
    if args.freeze:
        w = fit(data, list(data), args.lam)
        write_json(args.freeze, dict(command=command, commit=git_commit(), lam=args.lam, blocks=len(data),
                                     features=feats, weights=[round(float(v), 6) for v in w]))
    for label, rows in result.items():
        print(label, "  ".join(f"{pol} {r['learned']:+.2f} (headline {_fmt(r['headline'])})"
                               for pol, r in rows.items()))
    if args.json:
        write_json(args.json, dict(command=command, commit=git_commit(), frozen=args.apply and str(args.apply),
                                   features=feats, lam=args.lam, same_recipe=args.same_recipe, tables=result))


if __name__ == "__main__":
    main()
