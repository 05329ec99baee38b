"""``s2r train``: demonstrations -> behaviour cloning -> PPO with a decaying BC term, from the wrist camera.

Read top to bottom, like CleanRL's ppo_continuous_action.py; every hyper-parameter is in TrainConfig.
  1. K worker processes step GraspDice-v1 under the randomization profile (s2r.envs.vector).
  2. The scripted expert (privileged state) records demonstrations; the vision actor is behaviour-cloned
     (warm_start.py).
  3. PPO fine-tunes (losses.py): GAE, clipped surrogate, clipped value loss, entropy bonus, advantage
     normalization, gradient clipping, learning-rate annealing, target-KL early stop; an asymmetric critic that
     also sees privileged state; a BC term on demos and teacher steps (with --relabel also on visited states
     relabelled by the expert, DAgger: dagger.py).
  4. Held-out evaluation, atomic checkpoints (every N updates, best, last; checkpoint.py), metrics.csv and
     TensorBoard (logger.py).
"""

from __future__ import annotations

import copy
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from s2r import contract
from s2r.checkpoint import seed_everything
from s2r.errors import UserError
from s2r.evaluate import agent_policy, evaluate
from s2r.io import write_json
from s2r.models import ActorCritic, build_agent

from .checkpoint import Checkpoints, Progress, StopFlag, prepare
from .config import TrainConfig, to_dict
from .dagger import AggregateSet
from .logger import Logger
from .losses import (Diverged, Weights, compute_gae, ev_moments, explained_variance, pooled_explained_variance,
                     ppo_update)
from .rollout import CriticProbe, Rollout, bootstrap_value
from .warm_start import behaviour_cloned, demonstrations, make_adr


@dataclass
class Learner:
    agent: ActorCritic  # the trained weights
    policy: ActorCritic  # what is evaluated, checkpointed and exported: an EMA of the trained weights
    optimizer: torch.optim.Optimizer
    adr: object


def run(cfg: TrainConfig) -> dict:
    from s2r.envs.vector import make_vector_env

    t_start = time.time()
    run_dir = Path(cfg.run_dir)
    ckpts = Checkpoints(run_dir, cfg, t_start)
    prepare(cfg, ckpts)
    torch.set_num_threads(cfg.torch_threads)
    seed_everything(cfg.seed)
    write_json(run_dir / "config.json", to_dict(cfg))

    # ---- environments and the learner
    envs = make_vector_env(cfg.env, cfg.num_envs)
    agent = build_agent(cfg.model, cfg.env.image_size, cfg.env.use_depth)
    policy = copy.deepcopy(agent).requires_grad_(False) if cfg.ema_decay else agent
    ln = Learner(agent, policy, torch.optim.Adam(agent.parameters(), lr=cfg.learning_rate, eps=1e-5),
                 make_adr(cfg, envs))
    batch_size = cfg.num_envs * cfg.num_steps
    num_updates = max(1, cfg.total_steps // batch_size)

    # ---- demonstrations and behaviour cloning, or where the resumed run stood
    demos = demonstrations(cfg, envs, run_dir)
    resumed = cfg.resume and ckpts.resume_point() is not None
    if resumed:
        p = ckpts.resume(ln, envs)
        t_start = ckpts.t_start = time.time()
    else:
        p, bc_mse = behaviour_cloned(cfg, agent, policy, demos, envs, run_dir)
    log = Logger(cfg, run_dir, resume_step=p.global_step if resumed else None)
    if not resumed:
        log.bc_row(time.time() - t_start, p.last_eval, bc_mse)
        for name in ("bc.pt", "best.pt"):  # the behaviour-cloned policy is the first candidate for the best one
            ckpts.save(name, ln, p, 0)
    if agent.has_residual:  # from here on only the correction, the noise and the critic learn
        agent.tune_residual_only()
    dagger = AggregateSet(demos, run_dir / "dagger", cfg.dagger_buffer // batch_size if cfg.relabel else 0,
                          batch_size)
    dagger.restore(p.update + 1)
    rollout = Rollout(cfg, len(contract.ACTION), len(contract.STATE), len(contract.PRIV))

    # ---- PPO fine-tuning
    stop = StopFlag()
    try:
        for update in log.bar(p.update + 1, num_updates):
            if cfg.time_limit_min and (p.wall_offset + time.time() - t_start) / 60 > cfg.time_limit_min:
                print(f"time limit {cfg.time_limit_min} min reached at update {update - 1}: the budget was cut to "
                      f"{p.global_step} of {num_updates * batch_size} decisions (a slower machine trains less; "
                      "raise --time-limit-min to spend the whole budget)")
                break
            t0 = time.time()
            row = train_update(cfg, ln, envs, rollout, dagger, p, update, num_updates)
            row["sps"] = batch_size / (time.time() - t0)  # rollout + update: the training loop's throughput
            t1 = time.time()
            row["eval_success_rate"] = row["eval_explained_variance"] = ""
            if update % max(1, cfg.eval_every) == 0 or update == num_updates:
                row["eval_success_rate"], row["eval_explained_variance"] = held_out(cfg, ln, envs, ckpts, log, p,
                                                                                    update, t_start)
            row.update(eval_time=time.time() - t1, wall_time=p.wall_offset + time.time() - t_start)
            log.update_row(row)
            if ln.adr is not None:
                envs.call("set_adr_state", ln.adr.state_dict())
            if update % cfg.checkpoint_every == 0 or update == num_updates or stop.stop:
                ckpts.save("latest.pt", ln, p, update)
            if stop.stop:
                print(f"{stop.signal}: saved {ckpts.latest} at update {update}; continue with --resume")
                break
    except Diverged as e:
        raise UserError(f"training diverged: {e}; the last good checkpoint is {ckpts.latest}") from None
    finally:
        envs.close()
        log.close()
    summary = dict(run_dir=str(run_dir), global_step=p.global_step, budget_steps=num_updates * batch_size,
                   budget_cut_by_time_limit=p.global_step < num_updates * batch_size, best_eval_success=p.best,
                   last_eval_success=p.last_eval, wall_time_min=(p.wall_offset + time.time() - t_start) / 60,
                   checkpoint=str(ckpts.latest))
    write_json(run_dir / "summary.json", summary)
    return summary


def train_update(cfg: TrainConfig, ln: Learner, envs, rollout: Rollout, dagger: AggregateSet, p: Progress,
                 update: int, num_updates: int) -> dict:
    """One rollout and one PPO update; returns the update's metrics row."""
    t0 = time.time()
    frac = 1.0 - (update - 1.0) / num_updates
    # the clipped surrogate only once the critic explains enough of the returns: before that its advantages are
    # noise, and their gradient (~1/std the BC term's) walked the cloned policy off
    warmup = update <= cfg.critic_warmup  # the critic alone learns, from the cloned policy's rollouts
    gate_ev = pooled_explained_variance(p.ev_window)
    w = Weights(pg=cfg.pg_coef if gate_ev >= cfg.pg_gate and not warmup else 0.0,
                bc=cfg.bc_coef_final + (cfg.bc_coef - cfg.bc_coef_final) * frac,
                lr=frac * cfg.learning_rate if cfg.anneal_lr else cfg.learning_rate, actor=not warmup)
    ln.optimizer.param_groups[0]["lr"] = w.lr

    # ---- rollout (sampling PPO's noise, or acting with the mean while the surrogate is gated off)
    sample = w.pg > 0 or cfg.gated_rollouts == "sample"
    next_obs, next_done, eps = rollout.collect(ln.agent, envs, update, sample, ln.adr)
    batch_size = cfg.num_envs * cfg.num_steps
    p.global_step += batch_size
    t_rollout = time.time() - t0

    # ---- GAE
    advantages, returns = compute_gae(rollout.rewards, rollout.values, rollout.dones,
                                      bootstrap_value(ln.agent, next_obs), next_done, cfg.gamma, cfg.gae_lambda)

    # ---- PPO update, with the BC term on demos (and, with --relabel, the aggregate set of relabelled visits)
    batch = rollout.flat(advantages, returns)
    dagger.add(update, batch)
    g = torch.Generator().manual_seed(cfg.seed * 100_003 + update)
    stats, clipfrac = ppo_update(ln.agent, ln.optimizer, batch, dagger, cfg, w, g)
    if ln.policy is not ln.agent:
        ema_step(ln.policy, ln.agent, cfg.ema_decay)
    ev = explained_variance(batch["returns"], batch["values"])
    p.ev_window = (p.ev_window + [ev_moments(batch["returns"], batch["values"])])[-max(1, cfg.pg_gate_window):]
    if not warmup:
        p.tuning_updates += 1
        p.surrogate_updates += w.pg > 0
    mean = lambda xs: float(np.mean(xs)) if xs else float("nan")  # noqa: E731
    return dict(global_step=p.global_step, update=update, rollout_sps=batch_size / t_rollout,
                success_rate=mean(eps.successes), episode_return=mean(eps.returns),
                episode_length=mean(eps.lengths), episodes=len(eps.successes), clipfrac=clipfrac,
                explained_variance=ev, explained_variance_window=pooled_explained_variance(p.ev_window), pg_weight=w.pg, bc_coef=w.bc,
                learning_rate=w.lr, adr_progress=ln.adr.progress() if ln.adr else "", critic_warmup=int(warmup),
                surrogate_share=p.surrogate_updates / p.tuning_updates if p.tuning_updates else "", **stats)


def held_out(cfg: TrainConfig, ln: Learner, envs, ckpts: Checkpoints, log, p: Progress, update: int,
             t_start: float) -> float:
    """Evaluate the policy on the selection seeds (its critic's explained variance beside); keep it as best.pt
    when it beats the best so far. Returns (success rate, the critic's explained variance there)."""
    probe = CriticProbe(ln.policy, cfg.gamma)
    ev = evaluate(agent_policy(ln.policy), envs, cfg.eval_episodes, cfg.eval_seed, on_step=probe.step)
    sr = p.last_eval = ev["success_rate"]
    print(f"update {update} step {p.global_step} {(p.wall_offset + time.time() - t_start) / 60:.1f} min: "
          f"held-out success {sr:.2f}, critic explained variance {probe.explained_variance():.2f}", flush=True)
    if sr > p.best:
        p.best = sr
        ckpts.save("best.pt", ln, p, update)
    return sr, probe.explained_variance()


def ema_step(policy: ActorCritic, agent: ActorCritic, decay: float) -> None:
    """policy <- decay * policy + (1 - decay) * agent, weights; buffers copied."""
    with torch.no_grad():
        for pe, pa in zip(policy.parameters(), agent.parameters()):
            pe.lerp_(pa, 1.0 - decay)
        for be, ba in zip(policy.buffers(), agent.buffers()):
            be.copy_(ba)
