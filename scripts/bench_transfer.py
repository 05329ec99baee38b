"""The transfer benchmark: does the gap report predict success? Policies x held-out domains through `s2r transfer`.

    python scripts/make_transfer_policies.py --recipe-run runs/learning/critic_recipe_s0   # the bundles, once
    python scripts/bench_transfer.py --bundles runs/transfer_policies/bundles/* [--episodes 100]
    python scripts/bench_transfer.py --bundles ... --held-out-policies NEW1 NEW2  # the headline on new policies
    python scripts/bench_transfer.py --bundles ... --headline METRIC   # a headline fixed on earlier tables, tested here
    python scripts/bench_transfer.py --bundles ... --matched-camera    # and the composite with the matched camera

Resumable pair by pair (s2r transfer keeps each finished pair in OUT/pairs/). At the end it prints the table and the
headline metric's figures (pooled Pearson r, Spearman rho within each policy, MMRV, the leave-one-domain-out
predictions within 10 points) and writes results/transfer_<tag>.json (command, commit, figures, every pair).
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

from s2r.gap.calibration import RANKS_RHO, held_out_policies  # noqa: E402
from s2r.io import write_json  # noqa: E402
from s2r.randomizers.profiles import domain_names  # noqa: E402
from s2r.transfer import verdict_lines  # noqa: E402
from provenance import git_commit  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bundles", type=Path, nargs="+", required=True)
    ap.add_argument("--domains", nargs="+", default=domain_names())
    ap.add_argument("--episodes", type=int, default=100)
    # 100 expert episodes (~615 frames, ~100 of them slide frames) a domain: s2r transfer's 8 leave the gap
    # metrics too noisy, and the first 40 of these ranked worse than all 100 (docs/decisions.md, 2026-12-17 evening)
    ap.add_argument("--log-episodes", type=int, default=100)
    ap.add_argument("--out", type=Path, default=ROOT / "runs" / "transfer")
    ap.add_argument("--tag", default=time.strftime("%Y-%m-%d"))
    # policies the headline is also scored on as if new: chosen and calibrated without them, then ranked on them
    ap.add_argument("--held-out-policies", nargs="*", default=[], metavar="NAME")
    # a headline fixed in advance, on earlier tables (s2r transfer --headline): the table then tests that choice
    ap.add_argument("--headline", metavar="METRIC")
    # the composite verdict beside the headline: looks whose depth reads the camera outside full's mounts predicted by
    # the matched camera (s2r transfer --matched-camera)
    ap.add_argument("--matched-camera", action="store_true")
    args = ap.parse_args()
    cmd = ["transfer", "--policies", *map(str, args.bundles), "--domains", *args.domains, "--out", str(args.out),
           "--episodes", str(args.episodes), "--log-episodes", str(args.log_episodes)]
    cmd += ["--headline", args.headline] if args.headline else []
    cmd += ["--matched-camera"] if args.matched_camera else []
    t0 = time.time()
    subprocess.run([sys.executable, "-m", "s2r", *cmd], check=True, cwd=ROOT)
    res = json.loads((args.out / "transfer.json").read_text())
    commit = git_commit()
    summary = dict(command="s2r " + " ".join(cmd), commit=commit, date=time.strftime("%Y-%m-%d"),
                   wall_min=(time.time() - t0) / 60, headline=res["headline"], rank_ceilings=res["rank_ceilings"],
                   metrics={m: {k: v for k, v in s.items()} for m, s in res["metrics"].items()},
                   pairs=[{k: p[k] for k in ("policy", "domain", "success_rate", "episodes", "gap")}
                          for p in res["pairs"]])
    if res.get("composite"):
        summary["composite"] = {k: v for k, v in res["composite"].items() if k != "values"}
    if args.held_out_policies:
        summary["held_out_policies"] = held_out_policies(res["pairs"], args.held_out_policies, headline=args.headline)
    write_json(ROOT / "results" / f"transfer_{args.tag}.json", summary)
    print("\n" + "\n".join(verdict_lines(res)))
    if args.held_out_policies:
        print("\n" + "\n".join(held_out_lines(summary["held_out_policies"])))


def held_out_lines(h: dict) -> list[str]:
    lines = [f"held-out policies: headline {h['metric']} as chosen on {', '.join(h['chosen_on'])}"]
    for pol, r in h["policies"].items():
        lines.append(f"  {pol}: success {r['success_range']}, Spearman rho {r['spearman']}, the others' pooled line "
                     f"within 10 points on {r['pooled_within_10']} of {r['pairs']} ({r['pooled_refused']} refused); a "
                     f"perfect score would rank it at rho >= {-RANKS_RHO} in {r['rank_ceiling']['reaches']:.0%} of "
                     f"re-measurements and place {r['rank_ceiling']['within_10']:.0%} of its pairs within 10 points "
                     "held out")
    return lines


if __name__ == "__main__":
    main()
