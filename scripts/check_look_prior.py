"""Post hoc, from committed tables only: is the headline's misorder within a policy noise, or a property of the look
and of the recipe the policy was trained by? For each clone of a table, the looks are ranked three ways against its
measured successes: by its own headline value as a predicted success (the phase mix of its table's share, its own
line fitted in-sample; beside it ``family_best``, the best any share ranks it in hindsight), by the mean success of
the same recipe's clones of the *other* tables on each look (the recipe's prior: no gap at all), and by its own line
plus those clones' mean residual on each look (the offset a recipe's other seeds would lend). Nothing is simulated;
writes results/look_prior_<tag>.json.

    python scripts/check_look_prior.py --tag 2026-12-24_posthoc   # [--tables NAME|PATH.json ...] [--out PATH]
"""

from __future__ import annotations

import argparse
import json
import re
import sys
import time
from pathlib import Path

import numpy as np
from scipy.stats import spearmanr

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from s2r.gap.calibration import PHASE_MIX, add_derived, mix_name  # noqa: E402
from s2r.io import write_json  # noqa: E402
from provenance import git_commit  # noqa: E402

TABLES = ("transfer_2026-12-22_w20", "transfer_2026-12-22_x21", "transfer_2026-12-23_y22", "transfer_2026-12-23_z23",
          "transfer_2026-12-24_ah", "transfer_2026-12-24_ai")
"""the 18-look tables under the per-policy headline, one summary each (2026-12-22_y22 is Y's first reading)"""


def clones(table: str) -> dict:
    """{policy: {recipe, domains, success, fit, family (each share's rho, in-sample)}} of one committed table; the
    shipped bundle (the same policy on every table) and clones with no order are left out."""
    path = Path(table) if table.endswith(".json") else ROOT / "results" / f"{table}.json"
    if not path.exists():
        print(f"check_look_prior: {path}: no such table; name one of results/transfer_*.json without its .json, "
              "or give a table's path", file=sys.stderr)
        raise SystemExit(2)
    d = json.loads(path.read_text())
    out = {}
    for policy, k in d["headline"]["mix_per_policy"].items():
        if policy == "gen3_grasp_dice" or d["headline"]["spearman_within"].get(policy) is None:
            continue
        rows = sorted((p for p in d["pairs"] if p["policy"] == policy), key=lambda p: p["domain"])
        mixes = np.array([[add_derived(dict(p["gap"]))[mix_name(j)] for p in rows] for j in PHASE_MIX])
        y = np.array([p["success_rate"] for p in rows])
        out[policy] = dict(recipe=re.sub(r"_s\d+$", "", policy), domains=[p["domain"] for p in rows], success=y,
                           fit=np.polyval(np.polyfit(mixes[k], y, 1), mixes[k]),
                           family=[-rho(m, y) for m in mixes])  # a mix is a miss: minus its rho
    return out


def rho(pred: np.ndarray, y: np.ndarray) -> float:
    return float(spearmanr(pred, y)[0])


def siblings(tables: dict, table: str, c: dict) -> list[dict]:
    """The clones of ``c``'s recipe on the other tables (on the same looks)."""
    return [s for t, other in tables.items() if t != table for s in other.values()
            if s["recipe"] == c["recipe"] and s["domains"] == c["domains"]]


def rows(tables: dict) -> list[dict]:
    out = []
    for table, cl in tables.items():
        for policy, c in cl.items():
            sib = siblings(tables, table, c)
            prior = np.mean([s["success"] for s in sib], axis=0)
            offset = np.mean([s["success"] - s["fit"] for s in sib], axis=0)
            out.append(dict(table=table, policy=policy, siblings=len(sib), score=rho(c["fit"], c["success"]),
                            prior=rho(prior, c["success"]), score_plus_offset=rho(c["fit"] + offset, c["success"]),
                            family_best=max(c["family"]), family_best_k=int(np.argmax(c["family"])),
                            offset_points={d: round(100 * float(o), 1) for d, o in zip(c["domains"], offset)}))
    return out


def single_siblings(tables: dict) -> dict:
    """The same two rankings from one sibling at a time (every ordered pair of a recipe's clones on two tables): what
    one measured clone of a recipe says about another; and the share of the pairs' looks within 10 points with
    and without its residual."""
    prior, offset, hit, own = [], [], [], []
    for t, cl in tables.items():
        for c in cl.values():
            for s in siblings(tables, t, c):
                pred = c["fit"] + s["success"] - s["fit"]
                prior.append(rho(s["success"], c["success"]))
                offset.append(rho(pred, c["success"]))
                hit.append(np.mean(np.abs(pred - c["success"]) <= 0.1))
                own.append(np.mean(np.abs(c["fit"] - c["success"]) <= 0.1))
    prior, offset = np.array(prior), np.array(offset)
    return dict(pairs=len(prior), prior_at_bar=float(np.mean(prior >= 0.8)), prior_median=float(np.median(prior)),
                offset_at_bar=float(np.mean(offset >= 0.8)), offset_median=float(np.median(offset)),
                within_10_with_offset=float(np.mean(hit)), within_10_own_line=float(np.mean(own)))


def recipe_offsets(tables: dict) -> dict:
    """{recipe: {domain: [mean, sd] of its clones' residuals in points}}: where the headline errs the same way on
    every seed."""
    out = {}
    for recipe in sorted({c["recipe"] for cl in tables.values() for c in cl.values()}):
        cs = [c for cl in tables.values() for c in cl.values() if c["recipe"] == recipe]
        r = 100 * np.array([c["success"] - c["fit"] for c in cs])
        sd = r.std(0, ddof=1) if len(cs) > 1 else np.full(r.shape[1], np.nan)
        out[recipe] = dict(clones=len(cs), points={d: [round(float(m), 1), round(float(s), 1)]
                                                   for d, m, s in zip(cs[0]["domains"], r.mean(0), sd)})
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tables", nargs="*", default=list(TABLES),
                    help="committed tables by name (results/NAME.json), or paths to tables ending in .json")
    ap.add_argument("--tag", default=time.strftime("%Y-%m-%d") + "_posthoc")
    ap.add_argument("--out", type=Path, help="write the results here (default: results/look_prior_<tag>.json)")
    args = ap.parse_args()
    tables = {Path(t).stem: clones(t) for t in args.tables}
    res = rows(tables)
    print("table                     policy              rho of each ranking with the measured successes "
          "(the bar: >= +0.8)")
    print("                                              score   recipe prior   score + offset   best share")
    for r in res:
        print(f"{r['table'].removeprefix('transfer_'):<25} {r['policy']:<19} {r['score']:+.2f}   "
              f"{r['prior']:+.2f}          {r['score_plus_offset']:+.2f}            {r['family_best']:+.2f}")
    at_bar = {k: sum(r[k] >= 0.8 for r in res) for k in ("score", "prior", "score_plus_offset")}
    print(f"at the bar (>= 0.8) of {len(res)}: {at_bar}")
    one = single_siblings(tables)
    print(f"one sibling at a time ({one['pairs']} pairs of clones): its successes at the bar for "
          f"{one['prior_at_bar']:.0%} (median {one['prior_median']:+.2f}), the headline plus its residuals for "
          f"{one['offset_at_bar']:.0%} (median {one['offset_median']:+.2f}); within 10 points (in-sample lines) "
          f"{one['within_10_with_offset']:.1%} with its residuals, {one['within_10_own_line']:.1%} without")
    write_json(args.out or ROOT / "results" / f"look_prior_{args.tag}.json", dict(
        command="python scripts/check_look_prior.py " + " ".join(sys.argv[1:]), commit=git_commit(),
        date=time.strftime("%Y-%m-%d"), tables=args.tables, at_bar=at_bar, single_sibling=one, rows=res,
        recipe_offsets=recipe_offsets(tables)))


if __name__ == "__main__":
    main()
