"""Reset time and rgb 64x64 steps/s of GraspDice-v1 under the ``full`` profile versus ``none`` (CPU backend).

    python scripts/bench_randomization.py [--episodes 40] [--steps 300]

Resets are timed separately from steps; ``full`` reconfigures (rebuilds the scene) every
``object.reconfigure_every`` episodes for the dice size, and that cost is reported on its own.
"""

from __future__ import annotations

import argparse
import json
import time

import gymnasium as gym
import numpy as np

import s2r.tasks  # noqa: F401  (registers GraspDice-v1)


def bench(profile: str, episodes: int, steps: int) -> dict:
    env = gym.make("GraspDice-v1", obs_mode="rgb", control_mode="pd_ee_delta_pose", render_backend="cpu",
                   sensor_configs=dict(width=64, height=64), randomization=dict(profile=profile, axes=None))
    env.action_space.seed(0)
    env.reset(seed=0)
    resets, reconfig = [], []
    for k in range(episodes):
        t = time.perf_counter()
        _, info = env.reset(seed=k + 1)
        (reconfig if info.get("reconfigure") else resets).append(time.perf_counter() - t)
    env.reset(seed=0)
    t = time.perf_counter()
    for i in range(steps):
        env.step(env.action_space.sample())
    step_s = (time.perf_counter() - t) / steps
    env.close()
    return dict(profile=profile, reset_ms=1e3 * float(np.median(resets)),
                reconfigure_ms=1e3 * float(np.median(reconfig)) if reconfig else None,
                step_ms=1e3 * step_s, steps_per_s=1.0 / step_s)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=40)
    ap.add_argument("--steps", type=int, default=300)
    args = ap.parse_args()
    rows = [bench(p, args.episodes, args.steps) for p in ("none", "full")]
    for r in rows:
        rc = f"{r['reconfigure_ms']:.0f} ms" if r["reconfigure_ms"] else "-"
        print(f"{r['profile']:>5}: reset {r['reset_ms']:6.1f} ms (median; reconfigure {rc})  "
              f"step {r['step_ms']:5.2f} ms  {r['steps_per_s']:6.1f} steps/s")
    ratio = rows[1]["step_ms"] / rows[0]["step_ms"]
    print(f"per-step time full / none: {ratio:.2f}x (budget 1.5x)")
    print(json.dumps(dict(none=rows[0], full=rows[1], step_ratio=ratio)))


if __name__ == "__main__":
    main()
