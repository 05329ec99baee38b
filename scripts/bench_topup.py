"""Top up one policy of a finished transfer table with more closed-loop episodes a domain: is its rank noise?

    python scripts/bench_topup.py --out runs/t18 --policy runs/tp18/bundles/full_bc8_s5 \
        --tag 2026-12-22_t18_full_bc8_300

A policy the headline ranks under the rank bar (rho <= -0.8 within policy) may be misordered by the score or by the
binomial noise of 100 episodes. This runs `s2r eval` on seeds after the table's (SEEDS' test range + the table's
episodes on), ``--episodes`` more in each of the table's domains, resumably (OUT/topup/<policy>__<domain>.json),
then ranks the table's own gap values against the first measurement, the new one and both pooled, with each one's
rank ceiling, and writes results/transfer_<tag>.json. The gaps are the table's: the logs are the same for every
policy, so only the successes are measured again. ``wall_min`` is this invocation's, over the ``domains_run`` it
ran itself (a resumed run counts only its own).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from s2r.config import SEEDS  # noqa: E402
from s2r.gap.validation import rank_ceiling, spearman  # noqa: E402
from s2r.io import write_json  # noqa: E402
from s2r.transfer import _fmt  # noqa: E402
from provenance import git_commit  # noqa: E402


def _rho(x, y) -> float | None:
    r = spearman(x, y)  # the verdict's own rho
    return None if np.isnan(r) else r  # one value everywhere: no order


def topped_up(out: Path, bundle: Path, pairs: list[dict], episodes: int) -> tuple[dict, int]:
    """({domain: the new eval report}, how many domains ran now): the domains not yet done run (ray_traced, the
    slowest, last)."""
    done, first, ran = {}, pairs[0]["episodes"], 0
    (out / "topup").mkdir(exist_ok=True)
    for p in sorted(pairs, key=lambda p: (p["domain"] == "ray_traced", p["domain"])):
        f = out / "topup" / f"{bundle.name}__{p['domain']}.json"
        if not f.exists():  # s2r eval writes its report atomically: a file there is a finished domain
            # the domain as the table ran it: a domain file's name is no profile (pairs before domain_source: a name)
            profile = p.get("domain_source", p["domain"])
            subprocess.run([sys.executable, "-m", "s2r", "eval", "--policy", str(bundle), "--profile", profile,
                            "--episodes", str(episodes), "--seed", str(SEEDS.test.start + first), "--out", str(f)],
                           check=True, cwd=ROOT)
            ran += 1
        done[p["domain"]] = json.loads(f.read_text())
    return done, ran


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True, help="the table's OUT (transfer.json, pairs/)")
    ap.add_argument("--policy", type=Path, required=True, help="the bundle, as the table ran it")
    ap.add_argument("--episodes", type=int, default=200)
    ap.add_argument("--metrics", nargs="*", default=["frechet", "tta_miss_fraction"],
                    help="ranked beside the table's headline")
    ap.add_argument("--tag", required=True)
    args = ap.parse_args()
    table = json.loads((args.out / "transfer.json").read_text())
    pairs = sorted((p for p in table["pairs"] if p["policy"] == args.policy.name), key=lambda p: p["domain"])
    if not pairs:
        sys.exit(f"{args.out / 'transfer.json'}: no pairs of policy {args.policy.name}: pass the bundle the table ran")
    t0 = time.time()
    new, ran = topped_up(args.out, args.policy, pairs, args.episodes)
    n0 = pairs[0]["episodes"]
    s0 = np.array([p["success_rate"] for p in pairs])
    s1 = np.array([new[p["domain"]]["success_rate"] for p in pairs])
    both = (s0 * n0 + s1 * args.episodes) / (n0 + args.episodes)
    readings = {"first": (s0, n0), "next": (s1, args.episodes), "both": (both, n0 + args.episodes)}
    headline = table["headline"]["metric"]
    rho = {m: {k: _rho([p["gap"][m] for p in pairs], s) for k, (s, _) in readings.items()}
           for m in [headline, *args.metrics]}
    write_json(ROOT / "results" / f"transfer_{args.tag}.json", dict(
        what=f"{args.policy.name} of {args.out}: {args.episodes} more episodes a domain after the table's {n0}",
        command="python scripts/bench_topup.py " + " ".join(sys.argv[1:]), commit=git_commit(),
        date=time.strftime("%Y-%m-%d"), wall_min=(time.time() - t0) / 60, domains_run=ran, headline=headline,
        rho_first_vs_next=_rho(s0, s1),
        rank_ceilings={k: rank_ceiling(s, [n] * len(s)) for k, (s, n) in readings.items()}, spearman_rho=rho,
        pairs=[dict(domain=p["domain"], first=float(a), next=float(b), both=float(c),
                    gap={m: p["gap"][m] for m in rho}) for p, a, b, c in zip(pairs, s0, s1, both)]))
    for m, r in rho.items():
        print(f"{m:34} rho " + "  ".join(f"{k} {_fmt(v, '+.2f')}" for k, v in r.items()))
    print(f"successes: first vs next rho {_fmt(_rho(s0, s1), '+.2f')}; rank ceiling (a perfect score >= 0.8): "
          + "  ".join(f"{k} {rank_ceiling(s, [n] * len(s))['reaches']:.0%}" for k, (s, n) in readings.items()))


if __name__ == "__main__":
    main()
