"""Environment factory: one typed config (``s2r.config.EnvConfig``) -> a GraspDice-v1 env with its randomizer."""

from __future__ import annotations

from typing import Optional

import gymnasium as gym

import s2r.tasks  # noqa: F401  (registers GraspDice-v1 and kinova_gen3)
from s2r.config import EnvConfig


def make_env(cfg: EnvConfig, render_mode: Optional[str] = None, **overrides) -> gym.Env:
    """One GraspDice-v1 env as ``cfg`` says, with its randomizers."""
    from s2r.randomizers import load_profile

    kwargs = dict(
        obs_mode=cfg.obs_mode,
        control_mode=cfg.control_mode,
        reward_mode=cfg.reward_mode,
        max_episode_steps=cfg.max_episode_steps,
        sensor_configs=dict(width=cfg.image_size, height=cfg.image_size),
        sim_backend="physx_cuda" if cfg.sim_backend == "gpu" else "physx_cpu",
        render_backend="gpu" if cfg.sim_backend == "gpu" else "cpu",
        num_envs=cfg.num_envs_per_process,
        render_mode=render_mode,
        # seedless (auto) resets draw their episode seed from the seeded main RNG: same seed, same rollouts
        enhanced_determinism=True,
    )
    if cfg.control_mode == "pd_ee_waypoint":
        kwargs["waypoint_time"] = cfg.waypoint_time
    load_profile(cfg.profile, axes=cfg.axes)  # validate here: a bad profile is the caller's error, not the env's
    # plain data, so ManiSkill's RecordEpisode can store it and gym.make(**env_kwargs) rebuilds the same env
    kwargs["randomization"] = dict(profile=cfg.profile, axes=cfg.axes)
    kwargs.update(overrides)
    return gym.make(cfg.env_id, **kwargs)


__all__ = ["EnvConfig", "make_env"]
