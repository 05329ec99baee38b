"""Rollouts: T decisions of N workers, with the expert's labels, teacher episodes and the values for GAE."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch

from s2r.config import SEEDS
from s2r.envs.vector import final_infos, to_torch
from s2r.models import ActorCritic, decide, image_input

from .config import TrainConfig


def collect_demos(envs, episodes: int, seed, use_depth: bool, noise: float = 0.0,
                  noise_prob: float = 0.0, bar=None, gamma: float = 0.9) -> dict[str, np.ndarray]:
    """Run the expert (privileged state) in the workers from one seeded reset; keep what the actor sees, the
    expert's actions and each state's discounted return (``mc_return``, NaN where the episode was still running
    when the collection stopped: the critic's first targets). With ``noise``, a ``noise_prob`` share of the
    episodes executes noisy actions (DART); labels stay clean. ``bar``: a progress bar to advance."""
    from s2r.progress import tqdm

    own_bar = bar is None
    bar = tqdm(total=episodes, desc="demos", unit="ep") if own_bar else bar
    buf = {k: [] for k in ("rgb", "state", "priv", "expert", "visible") + (("depth",) if use_depth else ())}
    seeds = [seed] * envs.num_envs if isinstance(seed, int) else list(seed)
    obs, info = envs.reset(seed=seeds)
    rng = np.random.default_rng([seeds[0], 17])
    noisy = rng.random(envs.num_envs) < noise_prob
    done_eps, wins = 0, 0
    visible = np.ones(envs.num_envs, bool)
    rewards, ends = [], []
    while done_eps < episodes:
        for k in buf:
            buf[k].append(visible.copy() if k == "visible" else obs[k].copy())
        act = obs["expert"].copy()
        act[:, :6] += noisy[:, None] * rng.normal(0.0, noise, (envs.num_envs, 6)).astype(np.float32)
        obs, reward, term, trunc, info = envs.step(np.clip(act, -1, 1))
        visible = np.asarray(info.get("dice_visible", np.ones(envs.num_envs, bool)), bool)
        done = term | trunc
        rewards.append(np.asarray(reward, np.float32))
        ends.append(done)
        for i, fi in zip(np.flatnonzero(done), final_infos(info, done)):
            noisy[i] = rng.random() < noise_prob
            done_eps += 1
            wins += bool(fi.get("success", False))
            bar.update(1)
            bar.set_postfix(expert_success=f"{wins / done_eps:.2f}")
    if own_bar:
        bar.close()
    out = {k: np.stack(v).reshape((-1,) + np.stack(v).shape[2:]) for k, v in buf.items()}
    out["mc_return"] = discounted_returns(np.stack(rewards), np.stack(ends), gamma).reshape(-1)
    return out


def discounted_returns(rewards: np.ndarray, ends: np.ndarray, gamma: float) -> np.ndarray:
    """[T, N] rewards and episode ends (the episode ended in that step) -> each step's discounted return to its
    episode's end; NaN for the steps of episodes that had not ended by T (their return is unknown)."""
    out = np.full(rewards.shape, np.nan, np.float32)
    g = np.full(rewards.shape[1], np.nan, np.float32)
    for t in reversed(range(len(rewards))):
        g = np.where(ends[t], rewards[t], rewards[t] + gamma * g)
        out[t] = g
    return out


@dataclass
class Episodes:
    """The learner's (not the teacher's) episodes that ended in one rollout."""

    returns: list = field(default_factory=list)
    lengths: list = field(default_factory=list)
    successes: list = field(default_factory=list)


class Rollout:
    """Storage of one rollout, [T, N] per key, and its collection."""

    def __init__(self, cfg: TrainConfig, action_dim: int, state_dim: int, priv_dim: int):
        T, N, H = cfg.num_steps, cfg.num_envs, cfg.env.image_size
        self.cfg = cfg
        self.obs = dict(rgb=torch.zeros((T, N, H, H, 3), dtype=torch.uint8), state=torch.zeros((T, N, state_dim)),
                        priv=torch.zeros((T, N, priv_dim)), expert=torch.zeros((T, N, action_dim)))
        if cfg.env.use_depth:
            self.obs["depth"] = torch.zeros((T, N, H, H, 1), dtype=torch.int32)
        self.actions = torch.zeros((T, N, action_dim))
        self.logprobs, self.rewards, self.dones, self.values = (torch.zeros((T, N)) for _ in range(4))
        self.teacher, self.visible = torch.zeros((T, N), dtype=torch.bool), torch.zeros((T, N), dtype=torch.bool)
        self.feat, self.frozen_encoder = None, False  # the features the learner acted on (see flat)

    def collect(self, agent: ActorCritic, envs, update: int, sample: bool, adr=None):
        """Seeded resets (a resumed run continues exactly as the uninterrupted one), then T steps; teacher
        episodes (the expert acts, DAgger's beta) are drawn per episode. Returns (next_obs, next_done, episodes)."""
        cfg = self.cfg
        N = cfg.num_envs
        self.frozen_encoder = agent.has_residual
        rng = np.random.default_rng([cfg.seed, update])
        next_obs, _ = envs.reset(seed=[SEEDS.train_rollout(cfg.seed, update, i, N) for i in range(N)])
        next_done, next_visible = torch.zeros(N), torch.ones(N, dtype=torch.bool)
        is_teacher = rng.random(N) < cfg.disturbance_prob
        ret_acc, len_acc, eps = np.zeros(N), np.zeros(N, int), Episodes()
        for step in range(cfg.num_steps):
            o = to_torch(next_obs)
            for k in self.obs:
                self.obs[k][step] = o[k]
            self.dones[step], self.visible[step] = next_done, next_visible
            with torch.no_grad():
                feat = agent.features(image_input(o))
                if self.feat is None:
                    self.feat = torch.zeros(self.actions.shape[:2] + feat.shape[1:])
                self.feat[step] = feat
                dist = agent.dist(feat, o["state"])
                action = dist.sample() if sample else dist.mean  # the latent; executed through decide() below
                action[is_teacher] = o["expert"][is_teacher]  # the teacher acts; PPO will not learn from it
                self.logprobs[step] = dist.log_prob(action).sum(1)
                self.values[step] = agent.value(feat, o["state"], o["priv"])
            self.actions[step], self.teacher[step] = action, torch.as_tensor(is_teacher)
            # the gripper is executed as a decision (open or closed), as in evaluation and on the robot: a sampled
            # latent of -0.6 sent as is half-closes the fingers on the dice (sampled rollouts succeeded 20% where
            # the mean action did 86%). Log-probabilities stay the latent's: the snap is part of the env, and a
            # snapped action's density under a narrow Gaussian (16 std away at std 0.03) overflowed the ratio
            next_obs, reward, term, trunc, info = envs.step(decide(action).numpy())
            done = term | trunc
            # a time limit is not an end: the truncated episode's value goes on from its final observation
            # (ManiSkill's ppo_rgb.py does the same), so its last target is not its reward alone
            self.rewards[step] = torch.as_tensor(reward, dtype=torch.float32) + cfg.gamma * truncated_value(
                agent, info, trunc & ~term)
            next_done = torch.as_tensor(done, dtype=torch.float32)
            next_visible = torch.as_tensor(np.asarray(info.get("dice_visible", np.ones(N, bool)), bool))
            ret_acc += reward
            len_acc += 1
            for i, fi in zip(np.flatnonzero(done), final_infos(info, done)):
                if not is_teacher[i]:
                    eps.returns.append(ret_acc[i])
                    eps.lengths.append(len_acc[i])
                    eps.successes.append(bool(fi.get("success", False)))
                if adr is not None and fi.get("adr_param"):
                    adr.report({"param": fi["adr_param"], "side": fi["adr_side"]}, float(fi.get("success", 0)))
                ret_acc[i], len_acc[i] = 0, 0
                is_teacher[i] = rng.random() < cfg.disturbance_prob
        return next_obs, next_done, eps

    def flat(self, advantages: torch.Tensor, returns: torch.Tensor) -> dict[str, torch.Tensor]:
        """The rollout as one batch [T * N, ...] with what the update needs."""
        b = {k: v.reshape((-1,) + v.shape[2:]) for k, v in self.obs.items()}
        b.update(visible=self.visible.reshape(-1), actions=self.actions.reshape(-1, self.actions.shape[-1]),
                 logprobs=self.logprobs.reshape(-1), advantages=advantages.reshape(-1), returns=returns.reshape(-1),
                 values=self.values.reshape(-1), learner=~self.teacher.reshape(-1))
        if self.frozen_encoder:  # the update's encoder is the rollout's: its features, not a second forward
            b["feat"] = self.feat.reshape(-1, self.feat.shape[-1])
        return b


def truncated_value(agent: ActorCritic, info: dict, truncated: np.ndarray) -> torch.Tensor:
    """V(final observation) for the envs whose episode was truncated in this step (SAME_STEP autoreset keeps it
    under info["final_obs"]), 0 elsewhere."""
    out = torch.zeros(len(truncated))
    idx = np.flatnonzero(truncated)
    if len(idx) == 0 or "final_obs" not in info:
        return out
    fo = info["final_obs"]  # a dict of arrays (AsyncVectorEnv) or an array of per-env dicts (SyncVectorEnv)
    per_env = [({k: v[i] for k, v in fo.items()} if isinstance(fo, dict) else fo[i]) for i in idx]
    final = {k: np.stack([o[k] for o in per_env]) for k in ("rgb", "state", "priv", "depth") if k in per_env[0]}
    out[torch.as_tensor(idx)] = bootstrap_value(agent, final)
    return out


def bootstrap_value(agent: ActorCritic, next_obs: dict) -> torch.Tensor:
    with torch.no_grad():
        o = to_torch(next_obs)
        return agent.value(agent.features(image_input(o)), o["state"], o["priv"])


class CriticProbe:
    """The critic's explained variance on held-out evaluation episodes: V(s_t) against the discounted return that
    followed (bootstrapped at a time limit, as the training targets are). Pass ``step`` to evaluate's on_step."""

    def __init__(self, agent: ActorCritic, gamma: float):
        self.agent, self.gamma = agent, gamma
        self.values, self.returns, self._open = [], [], {}

    def step(self, o: dict, reward, term, trunc, info: dict, running) -> None:
        with torch.no_grad():
            v = self.agent.value(self.agent.features(image_input(o)), o["state"], o["priv"]).numpy()
        tail = truncated_value(self.agent, info, trunc & ~term).numpy()
        for i in np.flatnonzero(running):
            self._open.setdefault(i, []).append((float(v[i]), float(reward[i])))
            if term[i] or trunc[i]:
                g = float(tail[i])  # 0 unless truncated
                for value, r in reversed(self._open.pop(i)):
                    g = r + self.gamma * g
                    self.values.append(value)
                    self.returns.append(g)

    def explained_variance(self) -> float:
        y, v = np.asarray(self.returns), np.asarray(self.values)
        return float("nan") if len(y) < 2 or y.var() == 0 else float(1 - (y - v).var() / y.var())
