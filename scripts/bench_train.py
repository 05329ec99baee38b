"""Env-steps/s of the whole training loop and of the rollouts alone, with K = 1 and 2 CPU workers, and stock
ManiSkill PickCube-v1 rgb rollouts through the same vector env, in one run.

    python scripts/bench_train.py [--updates 6] [--repeats 3] [--out results/bench_train_DATE.json]

"Rollouts alone" steps the workers with the scripted expert's actions, so its episodes have the training's
shape (successes end them early: resets, and the randomizers' reconfiguration every 25 episodes, count as they
do in training; random actions would run every episode to its time limit); "training loop" is s2r train's PPO
loop (policy forward, rollout, GAE, update; evaluation excluded), from its metrics.csv, fine-tuning a small
clone (100 demos, 5 BC epochs) as the recipe fine-tunes its own. Both GraspDice-v1 in waypoint mode
(the recipe's: one decision = one 0.5 s waypoint, 50 physics steps) at 64x64 rgb under the full profile, with
the default episode length (EnvConfig.max_episode_steps decisions). The loop's figure averages its fine-tuning
updates (the critic's warm-up updates, which fit the critic alone, come first and are not counted). "The loop's own
rollouts alone" collects the loop's rollouts as it does (``Rollout.collect``: its policy's forward pass between the
steps, its actions) without the updates, so loop / that is the share the updates leave; loop / the expert's
rollouts also counts what acting with a network costs the workers.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
from provenance import git_commit


def rollout_sps(make_venv, steps: int, expert: bool = False) -> float:
    venv = make_venv()
    obs, _ = venv.reset(seed=0)
    venv.action_space.seed(0)

    def act(obs):
        return obs["expert"] if expert else venv.action_space.sample()

    for _ in range(5):
        obs, *_ = venv.step(act(obs))
    t = time.perf_counter()
    for _ in range(steps):
        obs, *_ = venv.step(act(obs))
    dt = time.perf_counter() - t
    n = venv.num_envs
    venv.close()
    return steps * n / dt


def _pickcube_env():
    os.environ.setdefault("XDG_RUNTIME_DIR", f"/tmp/xdg-runtime-{os.getuid()}")
    import mani_skill.envs  # noqa: F401
    from mani_skill.utils.wrappers.gymnasium import CPUGymWrapper

    return CPUGymWrapper(gym.make("PickCube-v1", obs_mode="rgb", render_backend="cpu",
                                  sensor_configs=dict(width=64, height=64)))


def pickcube_venv(k: int):
    return gym.vector.AsyncVectorEnv([_pickcube_env] * k, shared_memory=True, context="spawn",
                                     autoreset_mode=gym.vector.AutoresetMode.SAME_STEP)


def training_sps(k: int, updates: int, tmp: Path) -> tuple[float, float, float]:
    from s2r.train.config import TrainConfig
    from s2r.train.loop import run

    d = tmp / f"k{k}"
    # a small clone first, so that the fine-tuning updates behave as the recipe's do: from a cloned policy the BC
    # term moves the mean past target_kl and most updates stop after their first epoch (81% of the seed-0 recipe's);
    # an untrained policy ran all its epochs, 3x the recipe's update work
    cfg = TrainConfig(run_dir=d, num_envs=k, demo_episodes=100, bc_epochs=5, eval_episodes=2, eval_every=10_000,
                      checkpoint_every=10_000, tensorboard=False)
    cfg.total_steps = cfg.num_steps * k * (cfg.critic_warmup + updates)
    run(cfg)
    rows = [r for r in csv.DictReader(open(d / "metrics.csv")) if r["sps"] and r["critic_warmup"] == "0"]
    rows = rows[1:] or rows  # the first fine-tuning update warms up
    kl_stops = float(np.mean([float(r["approx_kl"]) > cfg.target_kl for r in rows]))
    return (float(np.mean([float(r["sps"]) for r in rows])), float(np.mean([float(r["rollout_sps"]) for r in rows])),
            kl_stops)


def policy_rollout_sps(k: int, tmp: Path, rollouts: int) -> float:
    """The training loop's own rollouts without its updates: ``Rollout.collect`` (seeded resets, the policy's
    forward pass and value, the final observations' values) with the policy the loop ended on, so the actions and
    the physics they cost are the loop's; the first collect warms up."""
    import torch

    from s2r import contract
    from s2r.checkpoint import load_agent, load_checkpoint
    from s2r.envs.vector import make_vector_env
    from s2r.train.config import TrainConfig
    from s2r.train.rollout import Rollout

    cfg = TrainConfig(run_dir=tmp / f"k{k}", num_envs=k)
    torch.set_num_threads(cfg.torch_threads)
    agent, _ = load_agent(load_checkpoint(cfg.run_dir / "checkpoints" / "latest.pt"))
    envs = make_vector_env(cfg.env, k)
    ro = Rollout(cfg, len(contract.ACTION), len(contract.STATE), len(contract.PRIV))
    sps = []
    for update in range(1, rollouts + 2):
        t = time.perf_counter()
        ro.collect(agent, envs, update, sample=False)
        sps.append(cfg.num_steps * k / (time.perf_counter() - t))
    envs.close()
    return float(np.mean(sps[1:]))


def measure(k: int, args, tmp: Path) -> dict:
    """One repeat of every figure with K workers."""
    from s2r.config import EnvConfig
    from s2r.envs.vector import make_vector_env

    ro = rollout_sps(lambda: make_vector_env(EnvConfig(), k), args.steps, expert=True)
    ro_random = rollout_sps(lambda: make_vector_env(EnvConfig(), k), args.steps // 4)
    loop, loop_rollout, kl_stops = training_sps(k, args.updates, tmp)
    own = policy_rollout_sps(k, tmp, args.updates)
    pc = rollout_sps(lambda: pickcube_venv(k), args.steps // 8)
    return dict(rollout_only=ro, rollout_only_random_actions=ro_random, training_loop=loop,
                rollout_inside_loop=loop_rollout, loop_over_rollout=loop / ro, policy_rollout_only=own,
                loop_over_policy_rollout=loop / own, pickcube_rollout=pc, updates_stopped_at_target_kl=kl_stops)


def summarize_repeats(reps: list[dict]) -> dict:
    """The median of each figure over the repeats (a ratio's median is of the repeats' ratios), and every repeat."""
    out = {key: float(np.median([r[key] for r in reps])) for key in reps[0]}
    return dict(out, repeats=reps) if len(reps) > 1 else out


def line(k: int, f: dict) -> str:
    ratios = ", ".join(f"{r['loop_over_rollout']:.0%}" for r in f.get("repeats", []))
    each = f" (repeats: {ratios})" if ratios else ""
    return (f"K={k}: rollouts alone {f['rollout_only']:6.1f} steps/s (random actions, every episode to its limit: "
            f"{f['rollout_only_random_actions']:.1f}) | training loop {f['training_loop']:6.1f} steps/s "
            f"({f['loop_over_rollout']:.0%} of rollouts alone{each}; rollouts inside it {f['rollout_inside_loop']:.1f}; "
            f"{f['updates_stopped_at_target_kl']:.0%} of its updates stopped at target_kl) | the loop's own rollouts "
            f"alone (its policy acting, no updates) {f['policy_rollout_only']:6.1f} steps/s: the loop makes "
            f"{f['loop_over_policy_rollout']:.0%} of them | PickCube-v1 rgb rollouts {f['pickcube_rollout']:6.1f} "
            f"steps/s")


def main() -> None:
    from s2r.config import EnvConfig

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--updates", type=int, default=6)
    ap.add_argument("--steps", type=int, default=400, help="vector steps of the rollouts alone (>= 2 reconfigurations)")
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2], help="the K values to measure")
    ap.add_argument("--repeats", type=int, default=1, help="measure every figure this many times in turn; medians")
    ap.add_argument("--out", type=Path, default=None, help="write the figures, command and commit as JSON here")
    args = ap.parse_args()
    res = {}
    with tempfile.TemporaryDirectory() as tmp:
        for k in args.workers:
            # the machine's speed drifts 20%+ between runs of one commit (docs/decisions.md, 2026-12-18): with
            # --repeats the figures are measured in turn that many times and the medians kept, so one slow spell
            # spoils one repeat's ratio, not the quoted one
            reps = [measure(k, args, Path(tmp) / f"r{r}") for r in range(args.repeats)]
            res[k] = summarize_repeats(reps)
            print(line(k, res[k]), flush=True)
    print(json.dumps(res))
    if args.out:
        from s2r.io import write_json

        write_json(args.out, {"command": " ".join(["python", *sys.argv]), "commit": git_commit(),
                              "decisions_per_episode": EnvConfig().max_episode_steps,
                              "machine": f"{os.cpu_count()} CPU cores", "date": time.strftime("%Y-%m-%d"),
                              "results": res})


if __name__ == "__main__":
    main()
