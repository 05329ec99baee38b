"""Make the pretrained bundle `make demo` ships (s2r/pretrained/gen3_grasp_dice/): the default recipe, exported,
evaluated on 300 test seeds, with its provenance and the README's GIF of a grasp.

    python scripts/make_pretrained.py                         # trains: s2r train --run-dir runs/pretrained
    python scripts/make_pretrained.py --run runs/learning/x   # or takes a finished run (its flags are recorded)

Writes the bundle (policy.pt, policy.json, sim_reference.npz, provenance.json: commit, the command relative to
this commit's defaults, the run's whole config.json and summary, and the held-out figures) and docs/img/grasp.gif
(the first filmed episode that succeeds).
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from s2r.config import SEEDS  # noqa: E402
from s2r.io import write_json  # noqa: E402
from s2r.video import write_gif  # noqa: E402
from provenance import git_commit  # noqa: E402

BUNDLE = ROOT / "s2r" / "pretrained" / "gen3_grasp_dice"


def s2r(*args: str) -> None:
    subprocess.run([sys.executable, "-m", "s2r", *args], check=True, cwd=ROOT)


def train_command(cfg: dict) -> str:
    """The `s2r train` command that makes a run's config at this commit: its config.json's flags that differ from
    today's defaults (a run made before a default changed lists that flag too)."""
    from s2r.config import to_dict
    from s2r.train.config import TrainConfig

    default = to_dict(TrainConfig(run_dir=Path(cfg["run_dir"])))
    flags = []
    for k, v in cfg.items():
        for kk, vv in (v.items() if isinstance(v, dict) else [(k, v)]):  # env and model flags are top-level
            d = default.get(k, {}).get(kk) if isinstance(v, dict) else default.get(k)
            if kk not in ("run_dir", "resume") and vv != d:
                flags.append(f"--{kk.replace('_', '-')} {vv}")
    return " ".join(["s2r train --run-dir", cfg["run_dir"], *flags])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", type=Path, help="a finished default-recipe run (else one is trained)")
    ap.add_argument("--episodes", type=int, default=300)
    ap.add_argument("--results", type=Path, help="the run's bench_learning result JSON, kept in the provenance")
    ap.add_argument("--note", default=None, help="how the run was made, where its command does not say it all")
    args = ap.parse_args()
    run = args.run or ROOT / "runs" / "pretrained"
    if args.run is None and not (run / "summary.json").exists():
        s2r("train", "--run-dir", str(run), *(["--resume"] if (run / "config.json").exists() else []))
    tmp = ROOT / "runs" / "pretrained_export"
    shutil.rmtree(tmp, ignore_errors=True)
    s2r("export", "--checkpoint", str(run / "checkpoints" / "latest.pt"), "--out", str(tmp / "bundle"))
    s2r("eval", "--policy", str(tmp / "bundle"), "--episodes", str(args.episodes), "--seed", str(SEEDS.test.start),
        "--out", str(tmp / "eval.json"), "--video", str(tmp / "video"), "--video-episodes", "10")
    ev = json.loads((tmp / "eval.json").read_text())
    commit = git_commit()
    cfg = json.loads((run / "config.json").read_text())
    train_cmd = train_command(cfg)
    write_json(tmp / "bundle" / "provenance.json", dict(
        made_by="scripts/make_pretrained.py", date=time.strftime("%Y-%m-%d"), commit=commit, train_command=train_cmd,
        note=args.note, train_config=cfg, run_summary=json.loads((run / "summary.json").read_text()),
        test=dict(seeds=[ev["seed"], ev["seed"] + ev["episodes"] - 1], success_rate=ev["success_rate"],
                  success_ci95=ev["success_ci95"], successes=int(sum(ev["successes"])), episodes=ev["episodes"]),
        learning_benchmark=json.loads(args.results.read_text()) if args.results else None))
    first_win = next(k for k, ok in enumerate(ev["successes"][:10]) if ok)
    write_gif(ROOT / "docs" / "img" / "grasp.gif", tmp / "video" / f"episode_{ev['seed'] + first_win}.mp4")
    shutil.rmtree(BUNDLE, ignore_errors=True)
    shutil.copytree(tmp / "bundle", BUNDLE)
    print(f"{BUNDLE}: {ev['success_rate']:.1%} on {ev['episodes']} test seeds; docs/img/grasp.gif from seed "
          f"{ev['seed'] + first_win}")


if __name__ == "__main__":
    main()
