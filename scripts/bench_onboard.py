"""Does the robot's path grasp as the simulator's does? A bundle's closed loop through `s2r.deploy.Onboard` against
`s2r eval`, on the same seeds.

    python scripts/bench_onboard.py [--policy BUNDLE] [--episodes 300] [--seed 2000000] [--out results/onboard_DATE.json]

`s2r record --policy` drives each episode through the path a robot runs the bundle by: the wrist camera rendered at
the log's 256 px, written as the log's JPEG, decoded, cropped by its CameraInfo and resized by the replay's own
adapter, the state from the logged joint angles by the contract's kinematics. `s2r eval` feeds the policy the
simulator's own 64 px render and state. The same seeds give the same scenes, so the two success lists compare
episode by episode: what the camera's pixels, the JPEG and the adapter cost a policy in closed loop.
"""

from __future__ import annotations

import argparse
import datetime
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from provenance import git_commit

ROOT = Path(__file__).resolve().parents[1]


def timed(args: list[str]) -> tuple[float, str]:
    t = time.time()
    r = subprocess.run([sys.executable, "-m", "s2r", *args], capture_output=True, text=True, cwd=ROOT)
    if r.returncode != 0:
        print(r.stderr[-3000:])
        raise SystemExit(r.returncode)
    return round(time.time() - t, 1), r.stdout


def _relative(path: Path) -> str:
    path = path.resolve()
    return str(path.relative_to(ROOT)) if path.is_relative_to(ROOT) else str(path)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--policy", type=Path, default=ROOT / "s2r" / "pretrained" / "gen3_grasp_dice")
    ap.add_argument("--episodes", type=int, default=300)
    ap.add_argument("--seed", type=int, default=2_000_000)
    ap.add_argument("--out", type=Path, default=ROOT / "results" / f"onboard_{datetime.date.today()}.json")
    args = ap.parse_args()
    common = ["--episodes", str(args.episodes), "--seed", str(args.seed), "--policy", str(args.policy)]
    with tempfile.TemporaryDirectory() as d:
        t_rec, out = timed(["record", "--out", str(Path(d) / "onboard.mcap"), *common])
        onboard = json.loads(out.strip().splitlines()[-1])["successes"]
        t_eval, _ = timed(["eval", "--out", str(Path(d) / "eval.json"), *common])
        sim = json.loads((Path(d) / "eval.json").read_text())["successes"]
    pairs = list(zip(onboard, sim))
    res = dict(command="python scripts/bench_onboard.py " + " ".join(sys.argv[1:]), commit=git_commit(),
               date=str(datetime.date.today()), machine="2 CPU cores, lavapipe", policy=_relative(args.policy),
               seeds=[args.seed, args.seed + args.episodes - 1],
               onboard=dict(successes=sum(onboard), seconds=t_rec), eval=dict(successes=sum(sim), seconds=t_eval),
               agree=sum(a == b for a, b in pairs), onboard_only=sum(a > b for a, b in pairs),
               eval_only=sum(b > a for a, b in pairs), episodes=args.episodes)
    from s2r.io import write_json

    write_json(args.out, res)
    print(f"{args.episodes} seeds from {args.seed}: through Onboard {sum(onboard)}/{args.episodes} ({t_rec} s), "
          f"s2r eval {sum(sim)}/{args.episodes} ({t_eval} s); the same outcome on {res['agree']}, Onboard alone "
          f"{res['onboard_only']}, eval alone {res['eval_only']}; {args.out}")


if __name__ == "__main__":
    main()
