"""The environment's settings, once: ``s2r train``, ``eval``, ``demos``, ``record`` and ``preview`` nest this config,
and GraspDice-v1's registration reads its episode length from it. Plain dataclasses, no simulator import: the CLI
parses them before anything heavy loads.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Annotated, Any, Literal, Optional

try:  # tyro reads the nested configs' fields as top-level flags (--profile, not --env.profile)
    import tyro

    Flat = tyro.conf.arg(name="")
except ImportError:  # a robot's install without the CLI
    Flat = None


@dataclass
class ADRConfig:
    """Automatic domain randomization's schedule (s2r.randomizers.adr): how ranges widen from their start."""

    boundary_prob: float = 0.5
    """share of the episodes that pin one tracked parameter to an end of its current range"""
    step: float = 0.1
    """how far an end moves at a verdict, as a fraction of the parameter's full range"""
    buffer: int = 16
    """boundary episodes an end gathers before its verdict"""
    expand_above: float = 0.8
    """mean success at an end at or above which it widens"""
    shrink_below: float = 0.4
    """mean success at an end at or below which it narrows"""
    start_width: float = 0.0
    """where each end starts, as a share of the way from the nominal value to the full range's end (0: every
    parameter at its nominal value; 1: the profile's full range, e.g. fine-tuning a clone that was cloned under all
    of it, narrowed only where it fails)"""


@dataclass
class EnvConfig:
    """What a training run, an evaluation, a demo collection or a recording runs in."""

    env_id: str = "GraspDice-v1"
    obs_mode: str = "rgb"
    """rgb | rgbd (depth in mm as the image's 4th channel) | state | ..."""
    control_mode: str = "pd_ee_waypoint"
    """pd_ee_waypoint (one action = an end-effector target held for waypoint_time) | pd_ee_delta_pose | ..."""
    reward_mode: Literal["normalized_dense", "dense", "sparse", "seed"] = "normalized_dense"
    max_episode_steps: int = 12
    """decisions per episode (the real robot's episodes had 5-16; the expert needs 5-7, and 12 leaves a cloned
    policy time for the recovery the expert teaches: open, rise, look, slide again)"""
    waypoint_time: float = 0.5
    """seconds one waypoint is tracked (the decision period in waypoint mode)"""
    image_size: int = 64
    """the wrist camera's rendered size (the policy's input)"""
    profile: str = "full"
    """randomization profile: none | light | full | a YAML/JSON file"""
    axes: Optional[str] = None
    """comma-separated randomization axes to keep on (texture,lighting,camera,object,dynamics); default all"""
    sim_backend: Literal["cpu", "gpu"] = "cpu"
    num_envs_per_process: int = 1
    """>1 only with sim_backend=gpu (ManiSkill's CPU backend holds one env per process)"""

    @property
    def use_depth(self) -> bool:
        return "depth" in self.obs_mode


EnvFlags = Annotated[EnvConfig, Flat] if Flat is not None else EnvConfig


@dataclass(frozen=True)
class SeedRanges:
    """Episode seeds by purpose; no range overlaps another, so no number is tuned on the seeds it is reported on.
    A seed names a whole episode, its scene included (GraspDiceEnv.scene_key)."""

    train: range = range(0, 1_000_000)
    """demonstrations and the trainer's rollouts"""
    selection: range = range(1_000_000, 2_000_000)
    """the trainer's held-out evaluations, which pick best.pt"""
    test: range = range(2_000_000, 3_000_000)
    """what a result is reported on: `s2r eval`'s default, bench_learning, the README's figures"""
    reference: range = range(3_000_000, 4_000_000)
    """the export's simulated reference frames (the gap report's "sim")"""
    gap_log: range = range(4_000_000, 5_000_000)
    """s2r transfer's expert-driven log of each domain (the frames its gap is measured on)"""
    demos_offset: int = 500_000
    """demonstrations start here within train: apart from the rollouts' seeds"""

    def train_rollout(self, seed: int, update: int, env: int, num_envs: int, per_scene: int = 5) -> int:
        """The seed of worker ``env``'s seeded reset at ``update``: a worker stays in one scene (seed block) for
        ``per_scene`` updates and then moves on, so the rollouts do not rebuild the scene every update (~160 ms)."""
        block = ((update // per_scene) * num_envs + env + seed * 7919) * 1000  # blocks of 1000 seeds: any B <= 1000
        return self.train.start + (block + update % per_scene) % self.demos_offset

    def demo(self, seed: int, chunk: int, env: int, num_envs: int) -> int:
        """The seed of worker ``env``'s reset for demo chunk ``chunk``: a scene of its own per (chunk, worker)."""
        return self.train.start + self.demos_offset + ((chunk * num_envs + env + seed * 7919) * 1000) % (
            len(self.train) - self.demos_offset)


SEEDS = SeedRanges()


def to_dict(cfg) -> dict:
    """A config as plain JSON types (paths as strings), nested configs as dicts."""
    d = asdict(cfg)

    def plain(v):
        if isinstance(v, dict):
            return {k: plain(x) for k, x in v.items()}
        return str(v) if isinstance(v, Path) else v

    return plain(d)


def from_dict(cls, d: dict[str, Any]):
    """The flat config ``cls`` from a dict, ignoring unknown keys."""
    return cls(**{f.name: d[f.name] for f in fields(cls) if f.name in d})


def saved_env(config: dict) -> dict:
    """The env settings of a saved run config: its nested ``env``, or (runs written before the env's settings
    were nested) the flat ``profile``, ``use_depth``, ... keys."""
    if isinstance(config.get("env"), dict):
        return config["env"]
    env = {k: config[k] for k in (f.name for f in fields(EnvConfig)) if k in config}
    if config.get("use_depth"):
        env["obs_mode"] = "rgbd"
    return env


__all__ = ["ADRConfig", "EnvConfig", "EnvFlags", "SEEDS", "SeedRanges", "from_dict", "saved_env", "to_dict"]
