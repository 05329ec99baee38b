"""Every hyper-parameter of ``s2r train`` in one typed config (parsed by tyro). The env's settings and the
network's are nested configs (``s2r.config.EnvConfig``, ``s2r.models.ModelConfig``), read as top-level flags."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Literal, Optional

from s2r.config import SEEDS, ADRConfig, EnvConfig, EnvFlags, Flat, to_dict
from s2r.models import ModelConfig

ModelFlags = Annotated[ModelConfig, Flat] if Flat is not None else ModelConfig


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
    total_steps: int = 25_600
    """environment decisions of PPO fine-tuning (all workers together; demos not counted): the recipe's budget is
    fixed in demos, BC epochs and decisions, so a slower machine takes longer instead of training less (200
    updates of 128; ~10 min here with the residual, ~40 min with the demos and cloning)"""
    num_envs: int = 2
    """CPU worker processes"""
    time_limit_min: float = 60.0
    """a cap, not the budget: stop PPO after this many wall-clock minutes since the start, demos and BC included,
    and say how much of the budget it cut (0: no limit)"""

    env: EnvFlags = field(default_factory=EnvConfig)
    """the env of demos, training and evaluation (its defaults are the recipe's)"""
    model: ModelFlags = field(default_factory=ModelConfig)

    # demonstrations and behaviour cloning
    demo_episodes: int = 5000
    """expert episodes to clone (and for the BC term): the clone is most of the recipe's result, and it kept
    improving up to 5,000 (docs/decisions.md, 2026-12-18 morning)"""
    demo_noise: float = 0.1
    """DART: in a share of the demo episodes (demo_noise_prob) the executed action is the expert's plus Gaussian
    noise of this std (normalized units; 0.1 = 1.5 cm a waypoint), the label stays the expert's clean action, so
    the demos also hold the recoveries from the small errors a cloned policy makes"""
    demo_noise_prob: float = 0.5
    demo_chunk: int = 100
    """demos are collected and written in chunks of this many episodes (demos/chunk_*.npz, each from its own seeded
    reset), so a run killed during the collection resumes at its first missing chunk"""
    bc_epochs: int = 20
    bc_batch_size: int = 32
    """small batches: localizing a 5-pixel dice needs many gradient steps more than large batches"""
    bc_lr: float = 1e-3
    bc_coef: float = 1.0
    """weight of the BC term during PPO at its start; decays linearly to bc_coef_final"""
    bc_coef_final: float = 0.5
    relabel: bool = False
    """also clone the expert's action on the states the policy visits (DAgger; the labels are free in sim). Off in
    the recipe: the expert's labels come from the dice's true pose, which the policy's camera cannot see through
    the randomized mount, and on both training seeds fine-tuning with them ended below the same fine-tuning
    without them (by 2.7 and 5.0 points on 300 test seeds) and below the clone it started from
    (docs/decisions.md, 2026-12-17)"""
    dagger_buffer: int = 60_000
    """with --relabel: visited states (expert-relabelled) kept for the BC term beside the demos, DAgger's aggregate
    data set, so each state the policy reached keeps teaching it, not only during its own update (0: the current
    rollout only)"""
    disturbance_prob: float = 0.2
    """teacher interventions: per episode, the expert acts with this probability (BC term only, not PPO); they
    keep successful grasps in the rollouts while the vision policy is still poor (DAgger's beta)"""

    # PPO (CleanRL's continuous-action recipe)
    num_steps: int = 64
    """decisions per worker per rollout"""
    learning_rate: float = 3e-4
    """PPO phase (the BC warm start uses bc_lr). The recipe fine-tunes a residual on a frozen clone, which no step
    can erase; with --residual-hidden 0 (the whole network fine-tunes) 1e-4 was the recipe"""
    anneal_lr: bool = True
    ema_decay: float = 0.95
    """the evaluated, checkpointed and exported policy is an exponential moving average of the trained weights, this
    much per update (0: the trained weights themselves)"""
    gamma: float = 0.9
    gae_lambda: float = 0.8
    """12-decision episodes: the critic's targets lean on its own values after a few steps, not on the return's
    Bernoulli outcome (a critic pooled 0.52 of the variance of lambda-0.95 returns and 0.63 of lambda-0.8 ones)"""
    update_epochs: int = 4
    num_minibatches: int = 2
    norm_adv: bool = True
    pg_coef: float = 0.2
    """weight of PPO's clipped surrogate beside the BC term (bc_coef). With the small exploration noise a precise
    grasp needs (std 0.03), the surrogate's gradient is ~1/std times the BC term's, so at weight 1 its noise
    drowned the cloned policy when the whole network fine-tuned (0.05 was the recipe then); the residual takes
    0.2 (docs/decisions.md, 2026-12-18)"""
    pg_gate: float = 0.5
    """the surrogate counts (weight pg_coef) only while the critic's explained variance over the last
    pg_gate_window rollouts is at least this: a critic that cannot fit values gives noise for advantages (the
    seed's failure); until then the updates are BC on demos (and teacher steps; relabelled visits with --relabel)
    and value regression (0: always on)"""
    pg_gate_window: int = 10
    """rollouts whose returns and values the gate's explained variance pools. One rollout holds ~10 episodes, and
    their ratio swings with which of them failed (0.17-0.60 on one critic, and low whenever all succeed: little
    variance to explain); the gate needs the critic's fit, not that noise (docs/decisions.md)"""
    critic_pretrain_epochs: int = 30
    """before fine-tuning, the critic regresses the demos' discounted returns for this many epochs (its MLP only,
    on the cloned encoder's features): the surrogate's gate then opens on a critic that starts from the expert's
    values, not from zero (0: no warm start)"""
    critic_lr: float = 1e-3
    """the critic warm start's learning rate"""
    critic_warmup: int = 8
    """the first PPO updates fit only the critic, on the cloned policy's own rollouts (the actor is frozen), so its
    explained variance can pass pg_gate when fine-tuning begins instead of the surrogate waiting on a critic that
    starts from nothing"""
    gated_rollouts: Literal["sample", "mean"] = "mean"
    """how the learner acts in the rollouts while the surrogate is gated off: sample (PPO's exploration noise) or
    mean (the deterministic action evaluation uses: the critic learns the values of the policy that is evaluated,
    and with --relabel the expert labels the states that policy itself reaches)"""
    clip_coef: float = 0.2
    dual_clip: Optional[float] = 3.0
    """for a negative advantage the surrogate's loss stops at -dual_clip A (dual-clip PPO, Ye et al. 2020): with a
    narrow Gaussian the BC term moves the mean many stds within one update, and an unbounded -A r there sent one
    run's gradients to NaN (None: CleanRL's plain clip)"""
    clip_vloss: bool = False
    """clip each value update to clip_coef around the rollout's values (CleanRL's default). Off: the returns here
    span 0-1.4 (success pays 1), so a clip of 0.2 per update holds a critic 5-7 updates behind a change of policy
    or of the warm start's targets; Andrychowicz et al. (2021) found value clipping no help either"""
    ent_coef: float = 0.0
    """entropy bonus weight (the seed's experiments varied it)"""
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    target_kl: Optional[float] = 0.05
    context_coef: float = 0.1
    """weight of the context head's loss (with --context-head)"""
    aux_coef: float = 1.0
    """auxiliary loss: regress the dice's position relative to the tcp from the image (privileged label)"""

    # ADR (automatic domain randomization)
    adr: bool = False
    adr_params: Optional[list[str]] = None
    """axis.param names to drive (default: every numeric range of the profile)"""
    adr_schedule: ADRConfig = field(default_factory=ADRConfig)

    # evaluation, checkpoints, logging
    eval_every: int = 10
    """updates between evaluations on held-out seeds"""
    eval_episodes: int = 20
    eval_seed: int = SEEDS.selection.start
    """the held-out evaluations that pick best.pt run on seeds from here (s2r.config.SEEDS: apart from training's
    and from the test seeds results are reported on)"""
    checkpoint_every: int = 5
    """updates between checkpoints (and one at the end, and the best by evaluation)"""
    torch_threads: int = 2
    tensorboard: bool = True


__all__ = ["TrainConfig", "to_dict", "field"]
