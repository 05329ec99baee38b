"""Train and export the policies the transfer benchmark validates the gap score on: they must differ in
robustness, so each is trained under another profile or at another scale (short runs: behaviour cloning, one
critic-only update, no fine-tuning), and the default recipe's own cloned and fine-tuned policies join them.

    python scripts/make_transfer_policies.py --out runs/transfer_policies [--only none_bc1200 light_bc1200] \\
        [--recipe-run runs/learning/rl_recipe_s0] \\
        [--checkpoint dagger_final=runs/learning/rl_dagger_only_s0/checkpoints/latest.pt] \\
        [--seed 1]   # other seeds' policies, named <name>_s1: new policies for --held-out-policies

`--recipe-run` adds that run's bc.pt and latest.pt (and lends full_bc8 its demos; without it full_bc8 collects its
own 2,500); `--checkpoint` any other checkpoint under a name.

Resumable policy by policy (a bundle that exists is kept). Writes results/transfer_policies.json: how each was
made (command, commit), its held-out success under its own profile at the end of cloning.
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

from s2r.io import write_json  # noqa: E402
from provenance import git_commit  # noqa: E402

SHORT = ["--total-steps", "128", "--critic-warmup", "1", "--eval-episodes", "20", "--no-tensorboard",
         "--time-limit-min", "0"]
POLICIES = {  # name -> s2r train flags (400-demo clones under none / light / full reached 0% in their own profile)
    "none_bc1200": ["--profile", "none", "--demo-episodes", "1200", "--bc-epochs", "20"],
    "light_bc1200": ["--profile", "light", "--demo-episodes", "1200", "--bc-epochs", "20"],
    "full_bc8": ["--profile", "full", "--demo-episodes", "2500", "--bc-epochs", "8"],
    "full_bc20": ["--profile", "full", "--demo-episodes", "2500", "--bc-epochs", "20"],
}
RECIPE_DEMOS = {"full_bc8"}
"""cloned from the --recipe-run's demos.npz (the default recipe's 2,500 demos under `full`, linked) when one is given,
else from their own (8 epochs of 20; 4 epochs: 0% under full, not kept)"""
SHARED_DEMOS = {"full_bc20": "full_bc8"}
"""cloned from another policy's demos.npz (linked), so that the two differ only in epochs"""


def s2r(*args: str) -> None:
    subprocess.run([sys.executable, "-m", "s2r", *args], check=True, cwd=ROOT)


def make(name: str, flags: list[str], out: Path, recipe_run: Path | None = None, seed: int = 0) -> dict:
    tag = f"_s{seed}" if seed else ""  # another seed's policy is another policy: its own name in a table
    run_dir, bundle = out / "runs" / f"{name}{tag}", out / "bundles" / f"{name}{tag}"
    source = recipe_run if name in RECIPE_DEMOS else None
    if name in SHARED_DEMOS:
        source = out / "runs" / f"{SHARED_DEMOS[name]}{tag}"
        if not (source / "demos.npz").exists():
            raise SystemExit(f"{name}{tag} clones {SHARED_DEMOS[name]}{tag}'s demos: make {SHARED_DEMOS[name]} first")
    if source is not None and not (run_dir / "demos.npz").exists():
        run_dir.mkdir(parents=True, exist_ok=True)
        (run_dir / "demos.npz").symlink_to((source / "demos.npz").resolve())
    cmd = ["train", "--run-dir", str(run_dir), "--seed", str(seed), *flags, *SHORT]
    t0, made_now = time.time(), not bundle.exists()
    if made_now:
        if not (run_dir / "summary.json").exists():
            s2r(*cmd, *(["--resume"] if (run_dir / "config.json").exists() else []))
        s2r("export", "--checkpoint", str(run_dir / "checkpoints" / "latest.pt"), "--out", str(bundle))
    bc = json.loads((run_dir / "bc_eval.json").read_text())
    return dict(name=f"{name}{tag}", bundle=str(bundle), command="s2r " + " ".join(cmd), commit=git_commit(),
                held_out_success_own_profile=bc["success_rate"],
                minutes=(time.time() - t0) / 60 if made_now else None)


def exported(name: str, checkpoint: Path, out: Path) -> dict:
    """An existing checkpoint (e.g. a learning-benchmark run's bc.pt or latest.pt) as a named bundle."""
    bundle = out / "bundles" / name
    if not bundle.exists():
        s2r("export", "--checkpoint", str(checkpoint), "--out", str(bundle))
    return dict(name=name, bundle=str(bundle), command=f"s2r export --checkpoint {checkpoint}",
                source_run=str(checkpoint.parents[1]), commit=git_commit())


def from_recipe(run: Path, out: Path) -> list[dict]:
    """The recipe run's cloned (bc.pt) and final (latest.pt) policies, exported."""
    return [exported(name, run / "checkpoints" / ck, out) for name, ck in (("recipe_bc", "bc.pt"),
                                                                           ("recipe_final", "latest.pt"))]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=ROOT / "runs" / "transfer_policies")
    ap.add_argument("--recipe-run", type=Path, help="a default-recipe run whose bc.pt and latest.pt join the set")
    ap.add_argument("--checkpoint", nargs="+", default=[], metavar="NAME=PATH",
                    help="more policies from existing checkpoints (dagger_final=runs/x/checkpoints/latest.pt)")
    ap.add_argument("--only", nargs="+", choices=list(POLICIES))
    ap.add_argument("--seed", type=int, default=0,
                    help="training seed; another seed's policies are named <name>_s<seed> (new policies for a table)")
    ap.add_argument("--set", default="policies",
                    help="the key of results/transfer_policies.json they are recorded under (a set remade on another "
                         "machine gets its own, so the bundles an earlier table used stay described)")
    args = ap.parse_args()
    names = args.only if args.only is not None else POLICIES
    made = [make(n, POLICIES[n], args.out, args.recipe_run, args.seed) for n in names]
    if args.recipe_run:
        made += from_recipe(args.recipe_run, args.out)
    made += [exported(n, Path(p), args.out) for n, p in (c.split("=", 1) for c in args.checkpoint)]
    # merged by name into what earlier invocations recorded under --set (one policy at a time is a valid way to
    # build a set); the file's other sets and notes are kept
    path = ROOT / "results" / "transfer_policies.json"
    record = json.loads(path.read_text()) if path.exists() else {}
    keep = [p for p in record.get(args.set, []) if p["name"] not in {m["name"] for m in made}]
    record.update({args.set: keep + made, "date": time.strftime("%Y-%m-%d")})
    write_json(path, record)
    for m in made:
        print(f"{m['name']:<14} {m['bundle']}  {m.get('held_out_success_own_profile', '')}")


if __name__ == "__main__":
    main()
