"""Success on held-out seeds under the `full` profile versus wall-clock minutes for the default recipe, as PNG.

    python scripts/bench_learning.py --run-dir runs/learning            # trains the default recipe first
    python scripts/bench_learning.py --run-dir runs/recipe --no-train   # plots an existing run

The curve is the trainer's periodic held-out evaluation (--eval-episodes of it, 20 by default); the final point
is `s2r eval` of the final policy (latest.pt) on 300 further held-out seeds (2,000,000 on: neither trained on nor
used to pick anything; the first 100 of them are the issue's measure, printed apart), beside best.pt (the maximum
of the 20-seed evaluations) on the same seeds. Writes docs/learning_curve.png and a JSON line.
"""

from __future__ import annotations

import argparse
import csv
import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run-dir", type=Path, default=ROOT / "runs" / "learning")
    ap.add_argument("--no-train", action="store_true")
    ap.add_argument("--episodes", type=int, default=300,
                    help="final evaluation episodes (100 seeds leave a +-4 point standard error; 300 about +-2.4)")
    ap.add_argument("--seed", type=int, default=2_000_000,
                    help="first seed of the final evaluation: apart from the trainer's eval seeds, which chose best.pt")
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "learning_curve.png")
    args = ap.parse_args()
    if not args.no_train:
        subprocess.run([sys.executable, "-m", "s2r", "train", "--run-dir", str(args.run_dir)], check=True)
    rows = list(csv.DictReader(open(args.run_dir / "metrics.csv")))
    pts = [(float(r["wall_time"]) / 60, float(r["eval_success_rate"])) for r in rows if r["eval_success_rate"] != ""]
    # the final policy (latest.pt) and the one the 20-seed evaluations picked (best.pt: a maximum over noisy
    # evaluations, biased upwards there), both on the same further held-out seeds
    evs, first100 = {}, {}
    for name, out in (("latest", "eval_final.json"), ("best", "eval_best_final.json")):
        final = args.run_dir / out
        subprocess.run([sys.executable, "-m", "s2r", "eval", "--checkpoint", str(args.run_dir / "checkpoints" / f"{name}.pt"),
                        "--episodes", str(args.episodes), "--seed", str(args.seed), "--out", str(final)], check=True)
        rep = json.loads(final.read_text())
        evs[name] = rep["success_rate"]
        first100[name] = sum(rep["successes"][:100]) / min(100, len(rep["successes"]))
    sp = args.run_dir / "summary.json"  # absent when the run was stopped early
    summary = json.loads(sp.read_text()) if sp.exists() else dict(wall_time_min=float(rows[-1]["wall_time"]) / 60)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from s2r.io import savefig

    fig, ax = plt.subplots(figsize=(6.5, 3.6))
    ax.plot([p[0] for p in pts], [p[1] for p in pts], "o-", label="held-out eval during training (20 seeds)")
    ax.plot([summary["wall_time_min"]], [evs["latest"]], "r*", ms=14,
            label=f"final policy, {args.episodes} further held-out seeds: {evs['latest']:.0%}")
    best_min = max(pts, key=lambda p: p[1])[0]  # the first maximum: the evaluation that wrote best.pt
    ax.plot([best_min], [evs["best"]], "kx", ms=9, mew=2,
            label=f"best of the 20-seed evals, on the {args.episodes}: {evs['best']:.0%}")
    ax.axhline(0.8, color="grey", ls="--", lw=1, label="target 80%")
    ax.set_xlabel("wall-clock minutes (demos + BC + PPO, 2 CPU cores)")
    ax.set_ylabel("success rate (full profile)")
    ax.set_ylim(-0.02, 1.02)
    ax.set_title("GraspDice-v1 from the wrist camera: default s2r train recipe")
    ax.legend(fontsize=8, loc="lower left")
    savefig(fig, args.out)
    res = dict(curve=pts, final_success=evs["latest"], best_checkpoint_success=evs["best"], final_episodes=args.episodes,
               final_success_first100=first100["latest"], best_checkpoint_success_first100=first100["best"],
               wall_time_min=summary["wall_time_min"], png=str(args.out))
    for m, s in pts:
        print(f"{m:6.1f} min  held-out success {s:.2f}")
    print(f"final policy on {args.episodes} further held-out seeds: {evs['latest']:.2f}; "
          f"best.pt (picked by the 20-seed evals): {evs['best']:.2f}; on the first 100 of them: "
          f"{first100['latest']:.2f} / {first100['best']:.2f}")
    print(json.dumps(res))


if __name__ == "__main__":
    main()
