"""What filming costs an evaluation: `s2r eval` of the pretrained bundle with and without `--video`, alternated.

    python scripts/bench_video.py [--policy BUNDLE] [--episodes 100] [--repeats 3] [--out results/video_cost_DATE.json]

Two cases, each timed as a whole command (imports, workers, encoding included): the default `--video` (the first
10 episodes filmed at 10 frames/s) on `--episodes` episodes, and every episode filmed on 20. The runs alternate
(without, with, without, ...) so that a machine's drift lands on both sides; the medians are compared, and each
filmed run must give the same episodes as the unfilmed one (filming must not change an episode).
"""

from __future__ import annotations

import argparse
import datetime
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from provenance import git_commit

ROOT = Path(__file__).resolve().parents[1]


def run_eval(policy: Path, episodes: int, out: Path, video: list[str]) -> tuple[float, dict]:
    cmd = [sys.executable, "-m", "s2r", "eval", "--policy", str(policy), "--episodes", str(episodes),
           "--out", str(out), *video]
    t = time.time()
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        print(r.stderr[-3000:])
        raise SystemExit(r.returncode)
    return time.time() - t, json.loads(out.read_text())


def case(policy: Path, episodes: int, video_episodes: int, repeats: int, tmp: Path) -> dict:
    plain, filmed = [], []
    for k in range(repeats):
        t0, a = run_eval(policy, episodes, tmp / "plain.json", [])
        vdir = tmp / f"video_{episodes}_{k}"
        t1, b = run_eval(policy, episodes, tmp / "filmed.json",
                         ["--video", str(vdir), "--video-episodes", str(video_episodes)])
        if (a["successes"], a["lengths"]) != (b["successes"], b["lengths"]):
            raise SystemExit("filming changed an episode: a bug")
        plain.append(round(t0, 1))
        filmed.append(round(t1, 1))
        print(f"  {episodes} episodes: {t0:.1f} s without video, {t1:.1f} s with "
              f"({len(list(vdir.glob('*.mp4')))} filmed)", flush=True)
    p, f = statistics.median(plain), statistics.median(filmed)
    return dict(episodes=episodes, filmed=video_episodes or episodes, seconds_without=plain, seconds_with=filmed,
                median_without=p, median_with=f, cost=round(f / p - 1, 3))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--policy", type=Path, default=ROOT / "s2r" / "pretrained" / "gen3_grasp_dice")
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", type=Path, default=ROOT / "results" / f"video_cost_{datetime.date.today()}.json")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        print(f"default --video (first 10 of {args.episodes} filmed):")
        default = case(args.policy, args.episodes, 10, args.repeats, Path(d))
        print("every episode filmed (--video-episodes 0):")
        every = case(args.policy, 20, 0, args.repeats, Path(d))
    commit = git_commit()
    out = dict(command="python scripts/bench_video.py " + " ".join(sys.argv[1:]), commit=commit,
               date=str(datetime.date.today()), machine="2 CPU cores, lavapipe", default_video=default,
               every_episode=every)
    from s2r.io import write_json

    write_json(args.out, out)
    print(f"default --video: {default['median_without']:.1f} s -> {default['median_with']:.1f} s "
          f"(+{default['cost']:.0%}); every episode filmed: {every['median_without']:.1f} s -> "
          f"{every['median_with']:.1f} s (+{every['cost']:.0%}); {args.out}")


if __name__ == "__main__":
    main()
