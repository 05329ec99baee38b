"""Environment factory: one typed config -> a GraspDice-v1 env (with its randomizer), or a vector of them."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Literal, Optional

import gymnasium as gym

import s2r  # noqa: F401  (registers GraspDice-v1)


@dataclass
class EnvConfig:
    """What a training run, an evaluation or a demo collection runs in."""

    env_id: str = "GraspDice-v1"
    obs_mode: str = "rgb"
    """state | rgb | rgbd | rgb+segmentation ..."""
    control_mode: str = "pd_ee_waypoint"
    """pd_ee_waypoint (one action = an end-effector target held for waypoint_time) | pd_ee_delta_pose | ..."""
    reward_mode: str = "normalized_dense"
    """normalized_dense | dense | sparse | seed"""
    max_episode_steps: int = 12
    """decisions per episode (5-16 in waypoint mode, as the real robot's episodes had)"""
    waypoint_time: float = 0.5
    image_size: int = 64
    profile: str = "full"
    """randomization profile: none | light | full | a YAML/JSON file"""
    axes: Optional[str] = None
    """comma-separated randomization axes to keep on (texture,lighting,camera,object,dynamics); default all"""
    sim_backend: Literal["cpu", "gpu"] = "cpu"
    num_envs_per_process: int = 1
    """>1 only with sim_backend=gpu (ManiSkill's CPU backend holds one env per process)"""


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


def config_dict(cfg) -> dict:
    return asdict(cfg)


__all__ = ["EnvConfig", "make_env", "config_dict", "field"]
