"""Every hyper-parameter of ``s2r train`` and ``s2r eval`` in one typed config (parsed by tyro)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal, Optional


@dataclass
class TrainConfig:
    """Demonstrations -> behaviour cloning -> PPO fine-tuning (asymmetric critic), on K CPU workers.

    The defaults are the recipe: `s2r train --run-dir DIR` and nothing else.
    """

    run_dir: Path
    """checkpoints/, metrics.csv, TensorBoard events, config.json"""
    resume: bool = False
    """continue the run in run_dir from its last checkpoint (weights, optimizer, RNG, step, ADR)"""
    seed: int = 0
    init_from: Optional[Path] = None
    """start from this checkpoint's weights instead of behaviour cloning (demos are still collected for the BC term)"""
    total_steps: int = 100_000
    """environment decisions of PPO fine-tuning (all workers together; demos not counted)"""
    num_envs: int = 2
    """CPU worker processes"""
    time_limit_min: float = 55.0
    """stop PPO after this many wall-clock minutes since the start, demos and BC included (0: no limit)"""

    # environment
    profile: str = "full"
    """randomization profile during demos, training and evaluation"""
    reward_mode: Literal["normalized_dense", "dense", "sparse", "seed"] = "normalized_dense"
    control_mode: str = "pd_ee_waypoint"
    max_episode_steps: int = 12
    """decisions per episode (the real robot had 5-16; the expert needs 5-7). 12 leaves a cloned policy time for
    the recovery the expert teaches (a missed close: open, rise, look, slide again takes 3-4 decisions); at 10
    recipe8's final policy succeeded 77% on 300 seeds, the same weights at 12: 84%"""
    waypoint_time: float = 0.5
    image_size: int = 64
    use_depth: bool = False

    # demonstrations and behaviour cloning
    demo_episodes: int = 2500
    demo_noise: float = 0.1
    """DART: in a share of the demo episodes (demo_noise_prob) the executed action is the expert's plus Gaussian
    noise of this std (normalized units; 0.1 = 1.5 cm a waypoint), the label stays the expert's clean action, so
    the demos also hold the recoveries from the small errors a cloned policy makes"""
    demo_noise_prob: float = 0.5
    bc_epochs: int = 20
    bc_batch_size: int = 32
    """small batches: localizing a 5-pixel dice needs many gradient steps more than large batches"""
    bc_lr: float = 1e-3
    bc_coef: float = 1.0
    """weight of the BC term during PPO at its start; decays linearly to bc_coef_final"""
    bc_coef_final: float = 0.5
    relabel: bool = True
    """also clone the expert's action on the states the policy visits (DAgger-style; the labels are free in sim)"""
    dagger_buffer: int = 60_000
    """visited states (expert-relabelled) kept for the BC term beside the demos: DAgger's aggregate data set, so
    each state the policy reached keeps teaching it, not only during its own update (0: the current rollout only)"""
    disturbance_prob: float = 0.2
    """teacher interventions: per episode, the expert acts with this probability (BC term only, not PPO); they
    keep successful grasps in the rollouts while the vision policy is still poor (DAgger's beta)"""

    # PPO (CleanRL's continuous-action recipe)
    num_steps: int = 64
    """decisions per worker per rollout"""
    learning_rate: float = 1e-4
    """PPO phase (the BC warm start uses bc_lr); small, so fine-tuning refines the cloned policy, never erases it"""
    anneal_lr: bool = True
    ema_decay: float = 0.95
    """the evaluated, checkpointed and exported policy is an exponential moving average of the trained weights, this
    much per update (0: the trained weights themselves)"""
    gamma: float = 0.9
    gae_lambda: float = 0.95
    update_epochs: int = 4
    num_minibatches: int = 2
    norm_adv: bool = True
    pg_coef: float = 0.1
    """weight of PPO's clipped surrogate beside the BC term (bc_coef). With the small exploration noise a precise
    grasp needs (std 0.1), the surrogate's gradient is ~1/std times the BC term's: at weight 1 its noise wiped
    the cloned policy out within a few updates"""
    pg_gate: float = 0.5
    """the surrogate counts (weight pg_coef) only while the critic's explained variance, smoothed over updates
    (EMA 0.9), is at least this: a critic that cannot fit values gives noise for advantages (the seed's failure);
    until then the updates are BC on demos and relabelled visits (DAgger) and value regression (0: always on)"""
    gated_rollouts: Literal["sample", "mean"] = "mean"
    """how the learner acts in the rollouts while the surrogate is gated off (the updates are then DAgger): sample
    (PPO's exploration noise) or mean (the deterministic action evaluation uses, so the expert labels the states
    the policy itself reaches)"""
    clip_coef: float = 0.2
    clip_vloss: bool = True
    ent_coef: float = 0.0
    """entropy bonus weight (the seed's experiments varied it)"""
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    target_kl: Optional[float] = 0.05
    log_std_init: float = -2.3
    """exploration noise (std 0.1 of the normalized action, 1.5 cm per waypoint): precise grasps need little"""
    asymmetric_critic: bool = True
    """the critic also sees privileged state (dice pose, grasp); the actor never does"""
    context_head: bool = False
    """predict objectness and grippability from the image (loss weight context_coef)"""
    context_coef: float = 0.1
    encoder_pool: Literal["keypoints", "moments", "avg"] = "keypoints"
    """the encoder's pooling: global average of its last maps plus per-map soft-argmax keypoints (or first
    moments, or the average alone)"""
    heading_frame: bool = True
    """the actor's position action (and the auxiliary target) in the tcp's heading frame, turned into the root
    frame from the proprioception's tcp quaternion (the camera turns with the gripper's yaw)"""
    aux_coef: float = 1.0
    """auxiliary loss: regress the dice's position relative to the tcp from the image (privileged label)"""

    # ADR (automatic domain randomization)
    adr: bool = False
    adr_params: Optional[list[str]] = None
    """axis.param names to drive (default: every numeric range of the profile)"""

    # evaluation, checkpoints, logging
    eval_every: int = 10
    """updates between evaluations on held-out seeds"""
    eval_episodes: int = 20
    eval_seed: int = 1_000_000
    """held-out seeds start here (training seeds are below)"""
    checkpoint_every: int = 5
    """updates between checkpoints (and one at the end, and the best by evaluation)"""
    torch_threads: int = 2
    tensorboard: bool = True


@dataclass
class EvalConfig:
    """Evaluate a checkpoint, or an exported bundle through the path a robot would use."""

    out: Path
    """report JSON: success_rate, per-episode returns and lengths"""
    checkpoint: Optional[Path] = None
    policy: Optional[Path] = None
    """an exported bundle folder (policy.pt + policy.json)"""
    episodes: int = 100
    seed: int = 1_000_000
    profile: Optional[str] = None
    """default: the profile the policy was trained with"""
    num_envs: int = 2
    reward_mode: Optional[str] = None


def to_dict(cfg) -> dict:
    from dataclasses import asdict

    d = asdict(cfg)
    return {k: (str(v) if isinstance(v, Path) else v) for k, v in d.items()}


__all__ = ["TrainConfig", "EvalConfig", "to_dict", "field"]
