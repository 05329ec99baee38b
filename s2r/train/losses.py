"""The learner's maths: GAE, PPO's clipped surrogate and value loss, the BC and auxiliary terms, the update."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

from s2r import contract
from s2r.models import ActorCritic, image_input
from s2r.progress import tqdm

from .config import TrainConfig

AUX_SCALE = 10.0  # tcp->dice in decimetres: targets of order one
TCP_TO_DICE = contract.PRIV.slice("tcp_to_dice")
IMAGE_KEYS = ("rgb", "depth")


class Diverged(RuntimeError):
    pass


def compute_gae(rewards, values, dones, next_value, next_done, gamma: float, lam: float):
    """Generalized advantage estimation over a [T, N] rollout (CleanRL's convention: dones[t] marks that
    obs[t] starts a new episode). Returns (advantages, returns)."""
    T = rewards.shape[0]
    advantages = torch.zeros_like(rewards)
    lastgaelam = torch.zeros_like(rewards[0])
    for t in reversed(range(T)):
        if t == T - 1:
            nextnonterminal, nextvalues = 1.0 - next_done, next_value
        else:
            nextnonterminal, nextvalues = 1.0 - dones[t + 1], values[t + 1]
        delta = rewards[t] + gamma * nextvalues * nextnonterminal - values[t]
        advantages[t] = lastgaelam = delta + gamma * lam * nextnonterminal * lastgaelam
    return advantages, advantages + values


def clipped_surrogate(ratio: torch.Tensor, adv: torch.Tensor, clip: float, mask: torch.Tensor | None = None,
                      dual_clip: float | None = None):
    """PPO's clipped objective as a loss: mean of max(-A r, -A clip(r, 1 - e, 1 + e)) over the masked samples,
    and, with ``dual_clip``, for A < 0 at most -dual_clip A (dual-clip PPO, Ye et al. 2020)."""
    loss = torch.max(-adv * ratio, -adv * ratio.clamp(1 - clip, 1 + clip))
    if dual_clip is not None:
        loss = torch.where(adv < 0, torch.min(loss, -dual_clip * adv), loss)
    if mask is None:
        return loss.mean()
    return (loss * mask).sum() / mask.sum().clamp(min=1)


def value_loss(new: torch.Tensor, old: torch.Tensor, ret: torch.Tensor, clip: float | None) -> torch.Tensor:
    if clip is None:
        return 0.5 * ((new - ret) ** 2).mean()
    clipped = old + (new - old).clamp(-clip, clip)
    return 0.5 * torch.max((new - ret) ** 2, (clipped - ret) ** 2).mean()


def context_targets(priv: torch.Tensor, visible: torch.Tensor) -> torch.Tensor:
    """Objectness (dice in view) and grippability (dice between the open fingers) labels."""
    tcp_to_dice = priv[:, TCP_TO_DICE]
    grippable = (tcp_to_dice[:, :2].norm(dim=1) < 0.012) & (tcp_to_dice[:, 2].abs() < 0.015)
    return torch.stack([visible.float(), grippable.float()], dim=1)


def aux_loss(agent: ActorCritic, feat: torch.Tensor, priv: torch.Tensor, state: torch.Tensor,
             visible: torch.Tensor | None = None) -> torch.Tensor:
    """Regress the dice's position relative to the tcp from the image features (privileged label), on the frames
    that show the dice: where it is out of view the target is unknowable from the image, and regressing it
    anyway (large, random targets) pulled the encoder apart once the policy's own wanderings were in the data.
    The target is in the heading frame (the camera's), what the image shows."""
    target = agent.heading.rotate(priv[:, TCP_TO_DICE], state, inverse=True) * AUX_SCALE
    err = (agent.aux(feat) - target).pow(2).mean(1)
    if visible is None:
        return err.mean()
    m = visible.float()
    return (err * m).sum() / m.sum().clamp(min=1)


def bc_loss(agent: ActorCritic, batch: dict[str, torch.Tensor], aux_coef: float = 0.0) -> torch.Tensor:
    feat = agent.features(image_input(batch))
    loss = F.mse_loss(agent.actor_mean(feat, batch["state"]), batch["expert"].clamp(-1, 1))
    if not aux_coef:
        return loss
    return loss + aux_coef * aux_loss(agent, feat, batch["priv"], batch["state"], batch.get("visible"))


def behaviour_clone(agent: ActorCritic, demos: dict[str, torch.Tensor], cfg: TrainConfig) -> float:
    """The warm start: the actor (and the auxiliary head) regressed onto the expert's demonstrations."""
    opt = torch.optim.Adam(agent.parameters(), lr=cfg.bc_lr)
    n = len(demos["state"])
    g = torch.Generator().manual_seed(cfg.seed)
    bs = min(cfg.bc_batch_size, n)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, cfg.bc_epochs * max(1, n // bs))
    bar = tqdm(range(cfg.bc_epochs), desc="behaviour cloning", unit="epoch")
    loss_val = float("nan")
    for _ in bar:
        perm = torch.randperm(n, generator=g)
        losses = []
        for s in range(0, n - bs + 1, bs):
            idx = perm[s:s + bs]
            loss = bc_loss(agent, {k: v[idx] for k, v in demos.items()}, cfg.aux_coef)
            if not torch.isfinite(loss):
                raise Diverged(f"behaviour cloning loss is {loss.item()}")
            opt.zero_grad()
            loss.backward()
            nn.utils.clip_grad_norm_(agent.parameters(), 1.0)
            opt.step()
            sched.step()
            losses.append(loss.item())
        loss_val = float(np.mean(losses))
        bar.set_postfix(mse=f"{loss_val:.4f}")
    return loss_val


def fit_critic(agent: ActorCritic, demos: dict[str, torch.Tensor], cfg: TrainConfig) -> float:
    """The critic's warm start: regress V on the demonstrations' discounted returns (the expert's values, near the
    cloned policy's), so fine-tuning starts from a critic that already ranks states instead of from nothing. The
    critic reads the encoder's features detached, so they are computed once and only the critic's MLP trains.
    Returns the explained variance on the demos afterwards (NaN if the demos hold no returns)."""
    if "mc_return" not in demos or not cfg.critic_pretrain_epochs:
        return float("nan")
    keep = torch.isfinite(demos["mc_return"])
    with torch.no_grad():
        feats = torch.cat([agent.features(image_input({k: demos[k][i:i + 512][keep[i:i + 512]] for k in IMAGE_KEYS
                                                         if k in demos}))
                           for i in range(0, len(keep), 512)])
    state, priv, ret = demos["state"][keep], demos["priv"][keep], demos["mc_return"][keep]
    opt = torch.optim.Adam(agent.critic.parameters(), lr=cfg.critic_lr)
    g = torch.Generator().manual_seed(cfg.seed + 1)
    bs = min(256, len(ret))
    for _ in tqdm(range(cfg.critic_pretrain_epochs), desc="critic warm start", unit="epoch"):
        perm = torch.randperm(len(ret), generator=g)
        for s0 in range(0, len(ret) - bs + 1, bs):
            idx = perm[s0:s0 + bs]
            loss = 0.5 * (agent.value(feats[idx], state[idx], priv[idx]) - ret[idx]).pow(2).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
    with torch.no_grad():
        v = torch.cat([agent.value(feats[i:i + 4096], state[i:i + 4096], priv[i:i + 4096])
                       for i in range(0, len(ret), 4096)])
    return explained_variance(ret, v)


@dataclass
class Weights:
    """This update's loss weights (the surrogate's gate, the decaying BC term) and learning rate."""

    pg: float
    bc: float
    lr: float
    actor: bool = True
    """False: only the critic learns (the warm-up that fits values before the surrogate may count)"""


def minibatch_loss(agent: ActorCritic, mb: dict, bc_batch: dict, cfg: TrainConfig, w: Weights):
    """PPO's loss on one minibatch of the rollout, plus BC on demos and teacher steps (with relabel, on every
    visited state), aux and context."""
    # a residual actor's encoder is frozen: the rollout kept the features it acted on (Rollout.flat)
    feat = mb["feat"] if "feat" in mb else agent.features(image_input(mb))
    dist = agent.dist(feat, mb["state"])
    logratio = dist.log_prob(mb["actions"]).sum(1) - mb["logprobs"]
    ratio = logratio.clamp(max=20.0).exp()  # finite: a capped branch's zero gradient times inf would be NaN
    learner = mb["learner"].float()
    with torch.no_grad():
        approx_kl = (((ratio - 1) - logratio) * learner).sum() / learner.sum().clamp(min=1)
        clipfrac = ((ratio - 1.0).abs() > cfg.clip_coef).float().mean().item()
    adv = mb["advantages"]
    if cfg.norm_adv:
        adv = (adv - adv.mean()) / (adv.std() + 1e-8)
    # skipped while gated off: 0 x an overflowed ratio would put NaN into every gradient
    pg_loss = clipped_surrogate(ratio, adv, cfg.clip_coef, learner, cfg.dual_clip) if w.pg else torch.zeros(())
    v_loss = value_loss(agent.value(feat, mb["state"], mb["priv"]), mb["values"], mb["returns"],
                        cfg.clip_coef if cfg.clip_vloss else None)
    ent = dist.entropy().sum(1).mean()
    # BC: demos and the teacher's steps always; with relabel every visited state, labelled by the expert (DAgger)
    aux_coef = 0.0 if agent.has_residual else cfg.aux_coef  # the aux head trains the encoder, which a residual keeps
    bc = bc_loss(agent, bc_batch, aux_coef)
    mean = agent.actor_mean(feat, mb["state"])
    if cfg.relabel:
        bc = bc + F.mse_loss(mean, mb["expert"].clamp(-1, 1))
    elif (~mb["learner"]).any():
        sel = ~mb["learner"]
        bc = bc + F.mse_loss(mean[sel], mb["expert"][sel].clamp(-1, 1))
    loss = w.pg * pg_loss - cfg.ent_coef * ent + cfg.vf_coef * v_loss + w.bc * bc
    if not w.actor:  # the critic reads the features detached: this gradient reaches the critic alone
        loss = cfg.vf_coef * v_loss
    elif aux_coef:
        loss = loss + aux_coef * aux_loss(agent, feat, mb["priv"], mb["state"], mb["visible"])
    ctx_loss = torch.zeros(())
    if agent.context is not None:
        ctx_loss = F.binary_cross_entropy_with_logits(agent.context(feat), context_targets(mb["priv"], mb["visible"]))
        loss = loss + cfg.context_coef * ctx_loss
    stats = dict(policy_loss=pg_loss, value_loss=v_loss, entropy=ent, approx_kl=approx_kl, bc_loss=bc,
                 context_loss=ctx_loss)
    return loss, stats, clipfrac


def ppo_update(agent: ActorCritic, optimizer, batch: dict, dagger, cfg: TrainConfig, w: Weights,
               g: torch.Generator) -> tuple[dict, float]:
    """Epochs of minibatch steps over the flat rollout ``batch``. Past target_kl the policy stops for this update
    and the epochs left fit the critic alone: the limit guards the policy's step, and cutting the value
    regression with it left the critic two gradient steps a rollout (the KL of a BC-moved mean under a narrow
    Gaussian passes 0.05 in nearly every update)."""
    n = len(batch["state"])
    mbs = n // cfg.num_minibatches
    clipfracs, stats = [], {}
    for epoch in range(cfg.update_epochs):
        perm = torch.randperm(n, generator=g)
        for s in range(0, n, mbs):
            idx = perm[s:s + mbs]
            mb = {k: v[idx] for k, v in batch.items()}
            loss, st, cf = minibatch_loss(agent, mb, dagger.sample(mbs // 2, g), cfg, w)
            clipfracs.append(cf)
            if not torch.isfinite(loss):
                raise Diverged(f"loss is {loss.item()} (pg {st['policy_loss'].item()}, value "
                               f"{st['value_loss'].item()}, bc {st['bc_loss'].item()})")
            optimizer.zero_grad()
            loss.backward()
            nn.utils.clip_grad_norm_(agent.parameters(), cfg.max_grad_norm)
            optimizer.step()
            stats = {k: v.item() for k, v in st.items()}
        if cfg.target_kl is not None and stats["approx_kl"] > cfg.target_kl:
            value_epochs(agent, optimizer, batch, cfg, cfg.update_epochs - epoch - 1, g)
            break
    return stats, float(np.mean(clipfracs))


def value_epochs(agent: ActorCritic, optimizer, batch: dict, cfg: TrainConfig, epochs: int, g: torch.Generator):
    """Critic-only minibatch steps on the rollout: the encoder's features once (the critic reads them detached,
    and only the critic's weights get gradients, so they do not change)."""
    if epochs <= 0:
        return
    n = len(batch["state"])
    mbs = n // cfg.num_minibatches
    with torch.no_grad():
        feat = batch["feat"] if "feat" in batch else agent.features(image_input(batch))
    for _ in range(epochs):
        perm = torch.randperm(n, generator=g)
        for s in range(0, n, mbs):
            idx = perm[s:s + mbs]
            v = agent.value(feat[idx], batch["state"][idx], batch["priv"][idx])
            loss = cfg.vf_coef * value_loss(v, batch["values"][idx], batch["returns"][idx],
                                            cfg.clip_coef if cfg.clip_vloss else None)
            optimizer.zero_grad()
            loss.backward()
            nn.utils.clip_grad_norm_(agent.parameters(), cfg.max_grad_norm)
            optimizer.step()


def explained_variance(returns: torch.Tensor, values: torch.Tensor) -> float:
    var_y = returns.var()
    return float("nan") if var_y == 0 else float(1 - (returns - values).var() / var_y)


def ev_moments(returns: torch.Tensor, values: torch.Tensor) -> list[float]:
    """What pooled_explained_variance needs of one batch: n and the sums of y, y^2, e, e^2 (e = y - v)."""
    y, e = returns.double(), (returns - values).double()
    return [float(len(y)), float(y.sum()), float((y * y).sum()), float(e.sum()), float((e * e).sum())]


def pooled_explained_variance(moments: list[list[float]]) -> float:
    """The explained variance of several batches' returns and values taken together (from ev_moments)."""
    if not moments:
        return float("nan")
    n, sy, syy, se, see = np.sum(np.asarray(moments, np.float64), axis=0)
    var_y, var_e = syy / n - (sy / n) ** 2, see / n - (se / n) ** 2
    return float("nan") if var_y <= 0 else float(1 - var_e / var_y)
