"""The learning benchmark: the default recipe's success on 300 test seeds, and (--compare) its pg_coef=0 ablation.

    python scripts/bench_learning.py                                  # the default recipe, training seed 0
    python scripts/bench_learning.py --compare --seeds 0 1            # recipe and pg_coef=0, two training seeds
    python scripts/bench_learning.py --compare --arm pg_off --seeds 1        # one arm of one seed (resumable)
    python scripts/bench_learning.py --arm relabel --arm dagger_only       # the recipe as it was on 2026-12-17 (DAgger)
    python scripts/bench_learning.py --tag short --compare -- --init-from runs/x/checkpoints/bc.pt --time-limit-min 20

Each (arm, seed) is one `s2r train` run in ``--runs/<tag>_<arm>_s<seed>``: trained (or resumed with --resume when
killed; skipped once its summary.json exists), then its final policy (latest.pt) evaluated with `s2r eval` on the
same test seeds for every arm (s2r.config.SEEDS.test: neither trained on nor used to pick best.pt). Each arm's
result is written as it ends to results/learning_<tag>_<arm>_s<seed>.json (command, commit, figures), so a session
that ends mid-benchmark loses only the arm in flight, and the next run continues it. Prints the decisions and
updates each phase got, the share of fine-tuning updates with PPO's surrogate on and the critic's explained
variance; with every arm done, each seed's recipe-minus-ablation difference; and (--repeat-check N, 10 by default)
whether N of the recipe arm's test seeds, each replayed alone, end as they did among the 300. Plots
docs/learning_curve.png.
Arms differ only in the flags listed in ARMS; anything after `--` goes to every arm's `s2r train`. The ablation
starts from the recipe arm's own demonstrations and cloned policy of the same seed (demos.npz linked, --init-from
its checkpoints/bc.pt) when they exist: the arms then differ in fine-tuning alone, and the pair costs one warm start
instead of two (--own-warm-start to collect and clone again).
"""

from __future__ import annotations

import argparse
import csv
import json
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from s2r.config import SEEDS  # noqa: E402
from s2r.evaluate import wilson_interval  # noqa: E402
from s2r.io import write_json  # noqa: E402
from provenance import git_commit  # noqa: E402

# the ablation of --compare is the second arm; relabel and dagger_only are the recipe of 2026-12-17 (its "recipe"
# and "dagger_only" arms then: DAgger's relabelled visits were on by default); whole and whole_pg_off are the recipe
# of 2026-12-17 (night), which fine-tuned the whole network instead of a residual on the frozen clone
WHOLE = ["--residual-hidden", "0", "--pg-coef", "0.05", "--learning-rate", "1e-4"]
ARMS = {"recipe": [], "pg_off": ["--pg-coef", "0"], "relabel": WHOLE + ["--relabel"],
        "dagger_only": WHOLE + ["--relabel", "--pg-coef", "0"], "whole": WHOLE,
        "whole_pg_off": WHOLE + ["--pg-coef", "0"]}
ABLATIONS = {"recipe": "pg_off", "relabel": "dagger_only", "whole": "whole_pg_off"}


def train(run_dir: Path, seed: int, flags: list[str]) -> list[str]:
    """Train (or resume) one arm; returns the command as a user would type it."""
    cmd = ["s2r", "train", "--run-dir", str(run_dir), "--seed", str(seed), *flags]
    if (run_dir / "summary.json").exists():
        return cmd
    resume = ["--resume"] if (run_dir / "config.json").exists() else []
    subprocess.run([sys.executable, "-m", "s2r", *cmd[1:], *resume], check=True, cwd=ROOT)
    return cmd


def phases(run_dir: Path) -> dict:
    """What each phase got: demo episodes and decisions, BC epochs and steps, critic warm-up and fine-tuning updates
    and decisions, the surrogate's share and the critic's explained variance (on rollouts and held-out)."""
    cfg = json.loads((run_dir / "config.json").read_text())
    rows = list(csv.DictReader(open(run_dir / "metrics.csv")))[1:]
    num = lambda r, k: float(r[k]) if r.get(k, "") not in ("", "nan") else None  # noqa: E731
    tuning = [r for r in rows if r.get("critic_warmup", "0") in ("0", "")]
    demos = run_dir / "demos.npz"
    decisions = None
    if demos.exists():
        import numpy as np

        with np.load(demos) as z:
            decisions = int(len(z["state"]))
    batch = cfg["num_envs"] * cfg["num_steps"]
    ev_eval = [num(r, "eval_explained_variance") for r in rows if num(r, "eval_explained_variance") is not None]
    return dict(
        demos=dict(episodes=cfg["demo_episodes"], decisions=decisions),
        bc=dict(epochs=cfg["bc_epochs"], steps=(decisions // cfg["bc_batch_size"]) * cfg["bc_epochs"] if decisions
                else None),
        critic_warmup=dict(updates=len(rows) - len(tuning), decisions=(len(rows) - len(tuning)) * batch),
        fine_tuning=dict(updates=len(tuning), decisions=len(tuning) * batch,
                         surrogate_share=sum(num(r, "pg_weight") > 0 for r in tuning) / len(tuning) if tuning else None,
                         explained_variance_mean=_mean([num(r, "explained_variance") for r in tuning]),
                         explained_variance_last=num(tuning[-1], "explained_variance_window") if tuning else None,
                         eval_explained_variance_mean=_mean(ev_eval)),
        budget=_budget(run_dir), wall_time_min=float(rows[-1]["wall_time"]) / 60 if rows else None)


def _budget(run_dir: Path) -> dict | None:
    """The PPO decisions planned and spent, and whether the wall-clock cap cut them (summary.json)."""
    p = run_dir / "summary.json"
    if not p.exists():
        return None
    s = json.loads(p.read_text())
    return dict(planned=s.get("budget_steps"), done=s.get("global_step"), cut_by_time_limit=s.get(
        "budget_cut_by_time_limit"))


def _mean(xs) -> float | None:
    xs = [x for x in xs if x is not None]
    return sum(xs) / len(xs) if xs else None


def evaluate(run_dir: Path, episodes: int) -> dict:
    out = run_dir / "eval_test.json"
    if not out.exists():
        subprocess.run([sys.executable, "-m", "s2r", "eval", "--checkpoint", str(run_dir / "checkpoints" / "latest.pt"),
                        "--episodes", str(episodes), "--seed", str(SEEDS.test.start), "--out", str(out)], check=True,
                       cwd=ROOT)
    rep = json.loads(out.read_text())
    k = sum(rep["successes"])
    return dict(success_rate=rep["success_rate"], successes=k, episodes=len(rep["successes"]),
                ci95=list(wilson_interval(k, len(rep["successes"]))), seeds=[rep["seed"], rep["seed"] + episodes - 1])


def shared_warm_start(args, arm: str, seed: int, run_dir: Path) -> list[str]:
    """For the ablation: link the recipe arm's demos.npz into run_dir and return --init-from its bc.pt (or [])."""
    recipe = args.runs / f"{args.tag}_recipe_s{seed}"
    bc, demos = recipe / "checkpoints" / "bc.pt", recipe / "demos.npz"
    if arm == "recipe" or args.own_warm_start or "--init-from" in args.train_args or not (bc.exists() and
                                                                                          demos.exists()):
        return []
    run_dir.mkdir(parents=True, exist_ok=True)
    if not (run_dir / "demos.npz").exists():
        (run_dir / "demos.npz").symlink_to(demos.resolve())
    return ["--init-from", str(bc)]


def repeat_check(run_dir: Path, n: int) -> dict:
    """Seed k alone (its own `s2r eval`, one worker) against seed k inside the 300-episode, 2-worker evaluation:
    the first n//2 failed test seeds (the ones a scene leak would flip) and as many successes."""
    rep = json.loads((run_dir / "eval_test.json").read_text())
    ok, lengths = rep["successes"], rep["lengths"]
    fails = [k for k, s in enumerate(ok) if not s][:n // 2]
    picks = sorted(fails + [k for k, s in enumerate(ok) if s][:n - len(fails)])
    same = []
    for k in picks:
        out = run_dir / f"eval_alone_{rep['seed'] + k}.json"
        if not out.exists():
            subprocess.run([sys.executable, "-m", "s2r", "eval", "--checkpoint", str(run_dir / "checkpoints" /
                            "latest.pt"), "--episodes", "1", "--num-envs", "1", "--seed", str(rep["seed"] + k), "--out",
                            str(out)], check=True, cwd=ROOT, stdout=subprocess.DEVNULL)
        alone = json.loads(out.read_text())
        same.append(alone["successes"] == [ok[k]] and alone["lengths"] == [lengths[k]])
    return dict(seeds=[rep["seed"] + k for k in picks], failed_inside=len(fails), same_outcome=sum(same),
                checked=len(picks))


def run_arm(args, arm: str, seed: int) -> dict:
    result = ROOT / "results" / f"learning_{args.tag}_{arm}_s{seed}.json"
    run_dir = args.runs / f"{args.tag}_{arm}_s{seed}"
    if result.exists():
        res = json.loads(result.read_text())
    else:
        t0 = time.time()
        cmd = train(run_dir, seed, ARMS[arm] + shared_warm_start(args, arm, seed, run_dir) + args.train_args)
        res = dict(arm=arm, seed=seed, command=" ".join(cmd), commit=git_commit(), date=time.strftime("%Y-%m-%d"),
                   machine=f"{_cpus()} CPU cores", test=evaluate(run_dir, args.episodes), phases=phases(run_dir),
                   bench_wall_min=(time.time() - t0) / 60)
        write_json(result, res)
    if args.repeat_check and arm == "recipe" and "repeat_check" not in res and (run_dir / "eval_test.json").exists():
        res["repeat_check"] = repeat_check(run_dir, args.repeat_check)
        write_json(result, res)
    return res


def _cpus() -> int:
    import os

    return len(os.sched_getaffinity(0))


def plot(results: list[dict], runs: Path, tag: str, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from s2r.io import savefig

    fig, ax = plt.subplots(figsize=(6.5, 3.6))
    for r in results:
        d = runs / f"{tag}_{r['arm']}_s{r['seed']}"
        if not (d / "metrics.csv").exists():
            continue
        rows = [x for x in csv.DictReader(open(d / "metrics.csv")) if x["eval_success_rate"] != ""]
        shift = _warm_start_shift(r, runs, tag, rows)  # a shared warm start: its curve starts where BC ended
        line, = ax.plot([float(x["wall_time"]) / 60 + shift for x in rows],
                        [float(x["eval_success_rate"]) for x in rows], "o-", ms=3,
                        label=f"{r['arm']} seed {r['seed']} (selection seeds)" + (" from its bc.pt" if shift else ""))
        ax.plot([r["phases"]["wall_time_min"] + shift], [r["test"]["success_rate"]], "*", ms=12, color=line.get_color(),
                label=f"  final, {r['test']['episodes']} test seeds: {r['test']['success_rate']:.1%}")
    ax.axhline(0.92, color="grey", ls="--", lw=1, label="target 92%")
    ax.set_xlabel("wall-clock minutes (demos + BC + PPO, 2 CPU cores)")
    ax.set_ylabel("success rate (full profile)")
    ax.set_ylim(-0.02, 1.02)
    ax.set_title("GraspDice-v1 from the wrist camera: s2r train")
    ax.legend(fontsize=7, loc="lower right")
    savefig(fig, out)


def _warm_start_shift(r: dict, runs: Path, tag: str, rows: list[dict]) -> float:
    """Minutes to add to an arm that started from the recipe arm's bc.pt: the recipe's time at its BC evaluation."""
    recipe = runs / f"{tag}_recipe_s{r['seed']}" / "metrics.csv"
    if "--init-from" not in r.get("command", "") or r["arm"] == "recipe" or not recipe.exists() or not rows:
        return 0.0
    first = next(csv.DictReader(open(recipe)))
    return (float(first["wall_time"]) - float(rows[0]["wall_time"])) / 60


def main() -> None:
    argv = sys.argv[1:]
    extra = argv[argv.index("--") + 1:] if "--" in argv else []
    argv = argv[:argv.index("--")] if "--" in argv else argv
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--compare", action="store_true", help="also the pg_coef=0 ablation (arm pg_off)")
    ap.add_argument("--arm", choices=list(ARMS), action="append", help="only these arms (default: every arm asked)")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0])
    ap.add_argument("--episodes", type=int, default=300, help="test episodes per arm (300: +-3 points at 90%%)")
    ap.add_argument("--tag", default="default", help="names the runs and result files (a protocol, e.g. short)")
    ap.add_argument("--runs", type=Path, default=ROOT / "runs" / "learning")
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "learning_curve.png")
    ap.add_argument("--repeat-check", type=int, default=10, metavar="N",
                    help="replay N of the recipe arm's test seeds each alone (half of them failures; 0: skip)")
    ap.add_argument("--own-warm-start", action="store_true",
                    help="the ablation collects its own demos and clones again instead of sharing the recipe arm's")
    args = ap.parse_args(argv)
    args.train_args = extra
    arms = args.arm or (["recipe", "pg_off"] if args.compare else ["recipe"])
    results = [run_arm(args, arm, seed) for seed in args.seeds for arm in arms]
    for r in results:
        f, t = r["phases"], r["test"]
        print(f"{r['arm']:12s} seed {r['seed']}: {t['successes']}/{t['episodes']} = {t['success_rate']:.1%} "
              f"(95% {t['ci95'][0]:.1%}-{t['ci95'][1]:.1%}); demos {f['demos']['episodes']} episodes "
              f"({f['demos']['decisions']} decisions), BC {f['bc']['steps']} steps, critic warm-up "
              f"{f['critic_warmup']['updates']} updates, fine-tuning {f['fine_tuning']['updates']} updates "
              f"({f['fine_tuning']['decisions']} decisions), surrogate on in {_pct(f['fine_tuning']['surrogate_share'])}"
              f" of them, critic EV {_num(f['fine_tuning']['explained_variance_mean'])} (held-out "
              f"{_num(f['fine_tuning']['eval_explained_variance_mean'])}); {f['wall_time_min']:.1f} min")
        if "repeat_check" in r:
            c = r["repeat_check"]
            print(f"  seed alone vs inside the 300: {c['same_outcome']}/{c['checked']} the same outcome and length "
                  f"({c['failed_inside']} of them failed inside)")
    by = {(r["arm"], r["seed"]): r["test"]["success_rate"] for r in results}
    for seed in args.seeds:
        for arm, ablation in ABLATIONS.items():
            if (arm, seed) in by and (ablation, seed) in by:
                print(f"seed {seed}: {arm} - {ablation} = {100 * (by[arm, seed] - by[ablation, seed]):+.1f} points")
    plot(results, args.runs, args.tag, args.out)
    print(json.dumps(dict(results=[{k: r[k] for k in ("arm", "seed", "test", "phases")} for r in results])))


def _pct(x) -> str:
    return "n/a" if x is None else f"{x:.0%}"


def _num(x) -> str:
    return "n/a" if x is None else f"{x:.2f}"


if __name__ == "__main__":
    main()
