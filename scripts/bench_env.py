"""Steps/s of GraspDice-v1 and of ManiSkill's stock PickCube-v1, rgb 64x64 on the CPU backend, in one process.

    python scripts/bench_env.py [--steps 300]

Both envs run random actions in their default control modes with the same sim/control frequencies (100/20 Hz);
the ratio is GraspDice's steps/s over PickCube's. Rendering cost on a CPU rasterizer is about linear in the
triangles in view, which is why s2r's Gen3 and scene are built from primitives.
"""

from __future__ import annotations

import argparse
import json
import time

import gymnasium as gym
import mani_skill.envs  # noqa: F401  (registers PickCube-v1)
import numpy as np

import s2r.tasks  # noqa: F401  (registers GraspDice-v1)


def triangles(env) -> int:
    n = 0
    for entity in env.unwrapped.scene.sub_scenes[0].entities:
        body = entity.find_component_by_type(__import__("sapien").render.RenderBodyComponent)
        if body is None:
            continue
        for shape in body.render_shapes:
            for part in shape.parts:
                n += len(part.get_triangles())
    return n


def bench(env_id: str, steps: int, **kwargs) -> dict:
    # the same episode length for both (PickCube's registered 50): resets are part of what is timed, and
    # GraspDice-v1 registers the recipe's 12 decisions
    env = gym.make(env_id, obs_mode="rgb", sim_backend="cpu", render_backend="cpu",
                   sensor_configs=dict(width=64, height=64), max_episode_steps=50, **kwargs)
    env.reset(seed=0)
    env.action_space.seed(0)
    for _ in range(10):  # warm-up
        env.step(env.action_space.sample())
    t = time.perf_counter()
    for i in range(steps):
        _, _, term, trunc, _ = env.step(env.action_space.sample())
        if bool(term.any() or trunc.any()):
            env.reset()
    dt = time.perf_counter() - t
    # time of the render alone
    u = env.unwrapped
    t = time.perf_counter()
    for _ in range(50):
        u.scene.update_render()
        for cam in u.scene.sensors.values():
            cam.capture()
            cam.get_obs(rgb=True, depth=False, segmentation=False, position=False)
    render_ms = (time.perf_counter() - t) / 50 * 1e3
    out = dict(env=env_id, steps_per_s=steps / dt, render_ms=render_ms, triangles=triangles(env),
               sim_freq=u.sim_freq, control_freq=u.control_freq)
    env.close()
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=300)
    args = ap.parse_args()
    ours = bench("GraspDice-v1", args.steps)
    stock = bench("PickCube-v1", args.steps)
    for r in (ours, stock):
        print(f"{r['env']:>14}: {r['steps_per_s']:7.1f} steps/s  render {r['render_ms']:5.2f} ms  "
              f"{r['triangles']:7d} triangles  sim {r['sim_freq']} Hz / control {r['control_freq']} Hz")
    ratio = ours["steps_per_s"] / stock["steps_per_s"]
    print(f"ratio GraspDice-v1 / PickCube-v1: {ratio:.2f}x (rgb 64x64, CPU backend, same process)")
    print(json.dumps(dict(graspdice=ours, pickcube=stock, ratio=ratio)))


if __name__ == "__main__":
    main()
