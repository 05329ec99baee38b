"""``s2r train``: demonstrations -> behaviour cloning -> PPO with a decaying BC term, from the wrist camera.

Read top to bottom, like CleanRL's ppo_continuous_action.py; every hyper-parameter is in TrainConfig.
  1. K worker processes step GraspDice-v1 under the randomization profile (s2r.envs.vector).
  2. The scripted expert (privileged state) records demonstrations; the vision actor is behaviour-cloned.
  3. PPO fine-tunes: GAE, clipped surrogate, clipped value loss, entropy bonus, advantage normalization,
     gradient clipping, learning-rate annealing, target-KL early stop; an asymmetric critic that also sees
     privileged state; a BC term on demos (and on visited states relabelled by the expert) that decays.
  4. Held-out evaluation, atomic checkpoints (every N updates, best, last), metrics.csv, TensorBoard.
"""

from __future__ import annotations

import copy
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F
from s2r.progress import tqdm

from s2r.envs.wrappers import STATE_LAYOUT
from s2r.errors import UserError
from s2r.io import write_json, write_npz
from s2r.models import ActorCritic, decide
from s2r.train.common import (MetricsLog, StopFlag, image_input, load_checkpoint, rng_state, save_checkpoint,
                              seed_everything, set_rng_state, to_torch)
from s2r.train.config import TrainConfig, to_dict

METRICS = ["global_step", "update", "wall_time", "sps", "rollout_sps", "eval_time", "success_rate", "episode_return",
           "episode_length", "episodes", "eval_success_rate", "policy_loss", "value_loss", "entropy", "approx_kl",
           "clipfrac", "explained_variance", "explained_variance_ema", "pg_weight", "bc_loss", "bc_coef",
           "context_loss", "learning_rate", "adr_progress"]


class Diverged(RuntimeError):
    pass


def env_config(cfg: TrainConfig, profile: str | None = None):
    from s2r.envs import EnvConfig

    return EnvConfig(obs_mode="rgbd" if cfg.use_depth else "rgb", control_mode=cfg.control_mode,
                     reward_mode=cfg.reward_mode, max_episode_steps=cfg.max_episode_steps,
                     waypoint_time=cfg.waypoint_time, image_size=cfg.image_size,
                     profile=profile if profile is not None else cfg.profile)


def build_agent(cfg: TrainConfig, obs_space) -> ActorCritic:
    return ActorCritic(
        state_dim=obs_space["state"].shape[-1], action_dim=obs_space["expert"].shape[-1],
        priv_dim=obs_space["priv"].shape[-1], image_size=cfg.image_size, channels=4 if cfg.use_depth else 3,
        asymmetric_critic=cfg.asymmetric_critic, context_head=cfg.context_head, log_std_init=cfg.log_std_init,
        heading_index=STATE_LAYOUT.index("tcp_pose.qw") if cfg.heading_frame else -1, pool=cfg.encoder_pool)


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


def clipped_surrogate(ratio: torch.Tensor, adv: torch.Tensor, clip: float, mask: torch.Tensor | None = None):
    """PPO's clipped objective as a loss: mean of max(-A r, -A clip(r, 1 - e, 1 + e)) over the masked samples."""
    loss = torch.max(-adv * ratio, -adv * ratio.clamp(1 - clip, 1 + clip))
    if mask is None:
        return loss.mean()
    return (loss * mask).sum() / mask.sum().clamp(min=1)


def init_checkpoint(path: Path, seed: int = 0, **cfg_overrides) -> Path:
    """A checkpoint in this trainer's format holding a freshly initialized policy (smoke tests, benchmarks)."""
    from s2r.envs.wrappers import ACTION_LAYOUT, PRIV_LAYOUT, STATE_LAYOUT

    class Box:
        def __init__(self, *shape):
            self.shape = shape

    cfg = TrainConfig(run_dir=Path(path).parent, **cfg_overrides)
    torch.manual_seed(seed)
    space = dict(rgb=Box(cfg.image_size, cfg.image_size, 3), state=Box(len(STATE_LAYOUT)), priv=Box(len(PRIV_LAYOUT)),
                 expert=Box(len(ACTION_LAYOUT)))
    agent = build_agent(cfg, space)
    return save_checkpoint(Path(path), dict(
        model=agent.state_dict(), optimizer={}, update=0, global_step=0, rng=rng_state(), adr=None, best=-1.0,
        config=to_dict(cfg), wall_time=0.0, obs_space={k: list(v.shape) for k, v in space.items()},
        eval_success_rate=None))


def final_infos(info: dict, done: np.ndarray) -> list[dict]:
    """Per finished env, its last step's info (SAME_STEP autoreset puts it under final_info)."""
    fi = info.get("final_info", {})
    out = []
    for i in np.flatnonzero(done):
        out.append({k: v[i] for k, v in fi.items() if not k.startswith("_")})
    return out


def context_targets(priv: torch.Tensor, visible: torch.Tensor) -> torch.Tensor:
    """Objectness (dice in view) and grippability (dice between the open fingers) labels."""
    tcp_to_dice = priv[:, 7:10]
    grippable = (tcp_to_dice[:, :2].norm(dim=1) < 0.012) & (tcp_to_dice[:, 2].abs() < 0.015)
    return torch.stack([visible.float(), grippable.float()], dim=1)


def collect_demos(envs, agent_steps: int, episodes: int, seed: int, use_depth: bool, noise: float = 0.0,
                  noise_prob: float = 0.0) -> dict[str, np.ndarray]:
    """Run the expert (privileged state) in the workers; keep what the actor sees and the expert's actions.
    With ``noise``, a ``noise_prob`` share of the episodes executes noisy actions (DART); labels stay clean."""
    buf = {k: [] for k in ("rgb", "state", "priv", "expert", "visible") + (("depth",) if use_depth else ())}
    obs, info = envs.reset(seed=seed)
    rng = np.random.default_rng([seed, 17])
    noisy = rng.random(envs.num_envs) < noise_prob
    done_eps, wins = 0, 0
    bar = tqdm(total=episodes, desc="demos", unit="ep")
    visible = np.ones(envs.num_envs, bool)
    while done_eps < episodes:
        for k in buf:
            buf[k].append(visible.copy() if k == "visible" else obs[k].copy())
        act = obs["expert"].copy()
        act[:, :6] += noisy[:, None] * rng.normal(0.0, noise, (envs.num_envs, 6)).astype(np.float32)
        obs, _, term, trunc, info = envs.step(np.clip(act, -1, 1))
        visible = np.asarray(info.get("dice_visible", np.ones(envs.num_envs, bool)), bool)
        done = term | trunc
        for i, fi in zip(np.flatnonzero(done), final_infos(info, done)):
            noisy[i] = rng.random() < noise_prob
            done_eps += 1
            wins += bool(fi.get("success", False))
            bar.update(1)
            bar.set_postfix(expert_success=f"{wins / done_eps:.2f}")
    bar.close()
    return {k: np.stack(v).reshape((-1,) + np.stack(v).shape[2:]) for k, v in buf.items()}


AUX_SCALE = 10.0  # tcp->dice in decimetres: targets of order one


def aux_loss(agent: ActorCritic, feat: torch.Tensor, priv: torch.Tensor, state: torch.Tensor,
             visible: torch.Tensor | None = None) -> torch.Tensor:
    """Regress the dice's position relative to the tcp from the image features (privileged label), on the frames
    that show the dice: where it is out of view the target is unknowable from the image, and regressing it
    anyway (large, random targets) pulled the encoder apart once the policy's own wanderings were in the data.
    The target is in the heading frame (the camera's), what the image shows."""
    target = agent.heading.rotate(priv[:, 7:10], state, inverse=True) * AUX_SCALE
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


def behaviour_clone(agent: ActorCritic, demos: dict[str, np.ndarray], cfg: TrainConfig) -> float:
    opt = torch.optim.Adam(agent.parameters(), lr=cfg.bc_lr)
    n = len(demos["state"])
    data = to_torch(demos, keys=tuple(demos))
    g = torch.Generator().manual_seed(cfg.seed)
    bs = min(cfg.bc_batch_size, n)
    steps = cfg.bc_epochs * max(1, n // bs)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, steps)
    bar = tqdm(range(cfg.bc_epochs), desc="behaviour cloning", unit="epoch")
    loss_val = float("nan")
    for _ in bar:
        perm = torch.randperm(n, generator=g)
        losses = []
        for s in range(0, n - bs + 1, bs):
            idx = perm[s:s + bs]
            loss = bc_loss(agent, {k: v[idx] for k, v in data.items()}, cfg.aux_coef)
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


def agent_policy(agent: ActorCritic):
    """The deterministic action of the eager agent, for evaluate()."""
    @torch.no_grad()
    def act(o: dict[str, torch.Tensor]) -> np.ndarray:
        return agent(image_input(o), o["state"]).numpy()
    return act


def evaluate(policy, envs, episodes: int, seed: int, desc: str | None = None) -> dict:
    """Episode k on seed ``seed + k``, deterministic actions: rounds of one episode per worker."""
    n = envs.num_envs
    successes, returns, lengths = [], [], []
    bar = tqdm(total=episodes, desc=desc, unit="ep") if desc else None
    for first in range(0, episodes, n):
        k = min(n, episodes - first)
        obs, _ = envs.reset(seed=[seed + first + i for i in range(n)])
        ret, length, running = np.zeros(n), np.zeros(n, int), np.arange(n) < k
        ok = np.zeros(n, bool)
        while running.any():
            obs, r, term, trunc, info = envs.step(policy(to_torch(obs)))
            ret += r * running
            length += running
            done = term | trunc
            for i, fi in zip(np.flatnonzero(done), final_infos(info, done)):
                if running[i]:
                    ok[i], running[i] = bool(fi.get("success", False)), False
        successes += ok[:k].tolist()
        returns += ret[:k].tolist()
        lengths += length[:k].tolist()
        if bar:
            bar.update(k)
            bar.set_postfix(success=f"{np.mean(successes):.2f}")
    if bar:
        bar.close()
    return dict(success_rate=float(np.mean(successes)), returns=returns, lengths=lengths, successes=successes)


def run(cfg: TrainConfig) -> dict:
    from s2r.envs.vector import make_vector_env
    from s2r.randomizers import ADR, ProfileError, load_profile
    from s2r.randomizers.adr import ADRConfig

    t_start = time.time()
    run_dir = Path(cfg.run_dir)
    ckpt_dir = run_dir / "checkpoints"
    latest = ckpt_dir / "latest.pt"
    if cfg.resume and not latest.exists():
        raise UserError(f"--resume: {latest} does not exist; start the run without --resume")
    if not cfg.resume and latest.exists():
        raise UserError(f"{run_dir} already holds a run; pass --resume to continue it or choose another --run-dir")
    try:
        load_profile(cfg.profile)
    except ProfileError as e:
        raise UserError(str(e)) from None
    if cfg.num_envs < 1 or cfg.total_steps < 1:
        raise UserError("--num-envs and --total-steps must be at least 1")
    torch.set_num_threads(cfg.torch_threads)
    seed_everything(cfg.seed)
    ckpt = load_checkpoint(latest) if cfg.resume else None
    if ckpt is not None:
        saved = ckpt["config"]
        for k in ("num_envs", "num_steps", "seed", "profile", "control_mode", "image_size", "use_depth"):
            if saved[k] != to_dict(cfg)[k]:
                raise UserError(f"--resume: --{k.replace('_', '-')} {to_dict(cfg)[k]} differs from the run's {saved[k]}")
    write_json(run_dir / "config.json", to_dict(cfg))

    # ---------------------------------------------------------------- environments and agent
    envs = make_vector_env(env_config(cfg), cfg.num_envs)
    eval_every = max(1, cfg.eval_every)
    agent = build_agent(cfg, envs.single_observation_space)
    # the policy that is evaluated, checkpointed as "model" and exported: an exponential moving average of the
    # trained weights over updates (each update moves the policy by a KL of ~0.06, and evaluations of
    # consecutive updates swung by +-15 points), or the trained weights themselves
    policy = copy.deepcopy(agent).requires_grad_(False) if cfg.ema_decay else agent
    optimizer = torch.optim.Adam(agent.parameters(), lr=cfg.learning_rate, eps=1e-5)
    adr = None
    if cfg.adr:
        adr = ADR(load_profile(cfg.profile), params=cfg.adr_params, cfg=ADRConfig())
        envs.call("enable_adr", cfg.adr_params, vars(ADRConfig()), adr.state_dict())
    batch_size = cfg.num_envs * cfg.num_steps
    minibatch_size = batch_size // cfg.num_minibatches
    num_updates = max(1, cfg.total_steps // batch_size)

    # ---------------------------------------------------------------- demonstrations and BC warm start
    demo_path = run_dir / "demos.npz"
    if demo_path.exists():
        with np.load(demo_path) as z:
            demos = {k: z[k] for k in z.files}
    else:
        demos = collect_demos(envs, cfg.num_steps, cfg.demo_episodes, cfg.seed + 10_000, cfg.use_depth,
                              cfg.demo_noise, cfg.demo_noise_prob)
        write_npz(demo_path, demos)
    demo_t = to_torch(demos, keys=tuple(demos))
    n_demo = len(demos["state"])
    start_update, global_step, best, wall_offset = 1, 0, -1.0, 0.0
    ev_ema = 0.0  # the critic's explained variance, smoothed over updates: PPO's gradient waits for a critic
    if ckpt is not None:
        agent.load_state_dict(ckpt.get("online", ckpt["model"]))
        policy.load_state_dict(ckpt["model"])
        optimizer.load_state_dict(ckpt["optimizer"])
        start_update, global_step = ckpt["update"] + 1, ckpt["global_step"]
        best, wall_offset = ckpt.get("best", -1.0), ckpt["wall_time"]
        ev_ema = ckpt.get("ev_ema", 0.0)
        if adr is not None and ckpt.get("adr"):
            adr.load_state_dict(ckpt["adr"])
            envs.call("set_adr_state", adr.state_dict())
        set_rng_state(ckpt["rng"])
        t_start = time.time()
        print(f"resumed {run_dir} at update {ckpt['update']} (step {global_step})")
    else:
        if cfg.init_from is not None:
            if not Path(cfg.init_from).is_file():
                raise UserError(f"--init-from {cfg.init_from}: no such checkpoint")
            agent.load_state_dict(load_checkpoint(Path(cfg.init_from))["model"])
            bc_mse = float(np.nan)
        else:
            bc_mse = behaviour_clone(agent, demos, cfg)
        policy.load_state_dict(agent.state_dict())
        bc_eval = evaluate(agent_policy(agent), envs, cfg.eval_episodes, cfg.eval_seed)
        print(f"behaviour cloning: demo mse {bc_mse:.4f}, held-out success {bc_eval['success_rate']:.2f}")
        write_json(run_dir / "bc_eval.json", dict(mse=bc_mse, **bc_eval))
    metrics = MetricsLog(run_dir / "metrics.csv", METRICS, resume_step=global_step if ckpt else None)
    if ckpt is None:
        metrics.write(dict(global_step=0, update=0, wall_time=time.time() - t_start,
                           eval_success_rate=bc_eval["success_rate"], bc_loss=bc_mse))
    writer = None
    if cfg.tensorboard:
        from torch.utils.tensorboard import SummaryWriter

        writer = SummaryWriter(str(run_dir / "tb"))

    def checkpoint(update: int, name: str = "latest.pt") -> None:
        save_checkpoint(ckpt_dir / name, dict(
            model=policy.state_dict(), optimizer=optimizer.state_dict(), update=update, global_step=global_step,
            rng=rng_state(), adr=adr.state_dict() if adr else None, best=best, ev_ema=ev_ema, config=to_dict(cfg),
            wall_time=wall_offset + time.time() - t_start, obs_space={k: list(v.shape) for k, v in
                                                                      envs.single_observation_space.items()},
            eval_success_rate=last_eval, **(dict(online=agent.state_dict()) if policy is not agent else {})))

    # ---------------------------------------------------------------- DAgger's aggregate data set
    # A ring of the last rollouts, relabelled by the expert; each rollout is also a file under dagger/, so a
    # resumed run rebuilds the same ring (the update that wrote a file owns slot (update - 1) % slots).
    agg_keys = [k for k in ("rgb", "state", "priv", "expert", "depth", "visible") if k in demo_t]
    slots = cfg.dagger_buffer // batch_size if cfg.relabel else 0
    agg = {k: torch.zeros((slots * batch_size,) + demo_t[k].shape[1:], dtype=demo_t[k].dtype) for k in agg_keys}
    agg_dir = run_dir / "dagger"

    def agg_put(u: int, chunk: dict[str, torch.Tensor]) -> None:
        s0 = ((u - 1) % slots) * batch_size
        for k in agg_keys:
            agg[k][s0:s0 + batch_size] = chunk[k]

    for u in range(max(1, start_update - slots), start_update):
        f = agg_dir / f"{u:06d}.npz"
        if slots and f.exists():
            with np.load(f) as z:
                agg_put(u, to_torch({k: z[k] for k in z.files}, keys=agg_keys))

    def bc_batch(n: int, g: torch.Generator, filled: int) -> dict[str, torch.Tensor]:
        """n samples from the demos and the aggregate set together, uniformly."""
        i = torch.randint(0, n_demo + filled, (n,), generator=g)
        d, a = i[i < n_demo], i[i >= n_demo] - n_demo
        return {k: torch.cat([demo_t[k][d], agg[k][a]]) for k in agg_keys}

    # ---------------------------------------------------------------- PPO storage
    H = W = cfg.image_size
    T, N = cfg.num_steps, cfg.num_envs
    st = dict(rgb=torch.zeros((T, N, H, W, 3), dtype=torch.uint8),
              state=torch.zeros((T, N) + envs.single_observation_space["state"].shape),
              priv=torch.zeros((T, N) + envs.single_observation_space["priv"].shape),
              expert=torch.zeros((T, N, agent.action_dim)))
    if cfg.use_depth:
        st["depth"] = torch.zeros((T, N, H, W, 1), dtype=torch.int32)
    actions = torch.zeros((T, N, agent.action_dim))
    logprobs, rewards, dones, values = (torch.zeros((T, N)) for _ in range(4))
    teacher, visible = torch.zeros((T, N), dtype=torch.bool), torch.zeros((T, N), dtype=torch.bool)

    stop = StopFlag()
    last_eval = bc_eval["success_rate"] if ckpt is None else ckpt.get("eval_success_rate")
    if ckpt is None:  # the behaviour-cloned policy is the first candidate for the best one
        best = bc_eval["success_rate"]
        checkpoint(0, "bc.pt")
        checkpoint(0, "best.pt")
    bar = tqdm(range(start_update, num_updates + 1), desc="ppo", unit="update", initial=start_update - 1,
               total=num_updates)
    ret_acc, len_acc = np.zeros(N), np.zeros(N, int)
    rng = np.random.default_rng([cfg.seed, start_update])
    try:
        for update in bar:
            if cfg.time_limit_min and (wall_offset + time.time() - t_start) / 60 > cfg.time_limit_min:
                print(f"time limit {cfg.time_limit_min} min reached at update {update - 1}")
                break
            t0 = time.time()
            frac = 1.0 - (update - 1.0) / num_updates
            lr = frac * cfg.learning_rate if cfg.anneal_lr else cfg.learning_rate
            optimizer.param_groups[0]["lr"] = lr
            bc_coef = cfg.bc_coef_final + (cfg.bc_coef - cfg.bc_coef_final) * frac
            # every rollout starts from seeded resets: a resumed run continues exactly as the uninterrupted one
            rng = np.random.default_rng([cfg.seed, update])
            next_obs, _ = envs.reset(seed=[int(s) for s in rng.integers(0, 10**6, N)])
            next_done = torch.zeros(N)
            is_teacher = rng.random(N) < cfg.disturbance_prob
            ret_acc[:], len_acc[:] = 0, 0
            next_visible = torch.ones(N, dtype=torch.bool)
            ep_returns, ep_lengths, ep_success = [], [], []
            # the clipped surrogate only once the critic explains enough of the returns: before that its advantages
            # are noise, and their gradient (~1/std the BC term's) walked the cloned policy off (KL 0.1 an update)
            pg_weight = cfg.pg_coef if ev_ema >= cfg.pg_gate else 0.0
            sample = pg_weight > 0 or cfg.gated_rollouts == "sample"

            # ---- rollout
            for step in range(T):
                global_step += N
                o = to_torch(next_obs)
                for k in st:
                    st[k][step] = o[k]
                dones[step], visible[step] = next_done, next_visible
                with torch.no_grad():
                    feat = agent.features(image_input(o))
                    dist = agent.dist(feat, o["state"])
                    action = dist.sample() if sample else decide(dist.mean)
                    action[is_teacher] = o["expert"][is_teacher]  # the teacher acts; PPO will not learn from it
                    logprobs[step] = dist.log_prob(action).sum(1)
                    values[step] = agent.value(feat, o["state"], o["priv"])
                actions[step], teacher[step] = action, torch.as_tensor(is_teacher)
                next_obs, reward, term, trunc, info = envs.step(action.clamp(-1, 1).numpy())
                done = term | trunc
                rewards[step] = torch.as_tensor(reward, dtype=torch.float32)
                next_done = torch.as_tensor(done, dtype=torch.float32)
                next_visible = torch.as_tensor(np.asarray(info.get("dice_visible", np.ones(N, bool)), bool))
                ret_acc += reward
                len_acc += 1
                for i, fi in zip(np.flatnonzero(done), final_infos(info, done)):
                    if not is_teacher[i]:
                        ep_returns.append(ret_acc[i])
                        ep_lengths.append(len_acc[i])
                        ep_success.append(bool(fi.get("success", False)))
                    if adr is not None and "adr_param" in fi and fi["adr_param"]:
                        adr.report({"param": fi["adr_param"], "side": fi["adr_side"]}, float(fi.get("success", 0)))
                    ret_acc[i], len_acc[i] = 0, 0
                    is_teacher[i] = rng.random() < cfg.disturbance_prob
            t_rollout = time.time() - t0

            # ---- GAE
            with torch.no_grad():
                o = to_torch(next_obs)
                next_value = agent.value(agent.features(image_input(o)), o["state"], o["priv"])
                advantages, returns = compute_gae(rewards, values, dones, next_value, next_done, cfg.gamma,
                                                  cfg.gae_lambda)

            # ---- PPO update (with the BC term on demos and relabelled visited states)
            b = {k: v.reshape((-1,) + v.shape[2:]) for k, v in st.items()}
            b["visible"] = visible.reshape(-1)
            filled = 0
            if slots:
                agg_put(update, b)
                write_npz(agg_dir / f"{update:06d}.npz", {k: b[k].numpy() for k in agg_keys})
                (agg_dir / f"{update - slots:06d}.npz").unlink(missing_ok=True)
                filled = min(update, slots) * batch_size
            b_actions, b_logprobs = actions.reshape(-1, agent.action_dim), logprobs.reshape(-1)
            b_adv, b_ret, b_val = advantages.reshape(-1), returns.reshape(-1), values.reshape(-1)
            b_learner = ~teacher.reshape(-1)
            b_visible = visible.reshape(-1)
            clipfracs, stats = [], {}
            g = torch.Generator().manual_seed(cfg.seed * 100_003 + update)
            for epoch in range(cfg.update_epochs):
                perm = torch.randperm(batch_size, generator=g)
                for s in range(0, batch_size, minibatch_size):
                    mb = perm[s:s + minibatch_size]
                    mbo = {k: v[mb] for k, v in b.items()}
                    feat = agent.features(image_input(mbo))
                    dist = agent.dist(feat, mbo["state"])
                    newlogprob = dist.log_prob(b_actions[mb]).sum(1)
                    entropy = dist.entropy().sum(1)
                    newvalue = agent.value(feat, mbo["state"], mbo["priv"])
                    logratio = newlogprob - b_logprobs[mb]
                    ratio = logratio.exp()
                    learner = b_learner[mb].float()
                    with torch.no_grad():
                        approx_kl = (((ratio - 1) - logratio) * learner).sum() / learner.sum().clamp(min=1)
                        clipfracs.append(((ratio - 1.0).abs() > cfg.clip_coef).float().mean().item())
                    mb_adv = b_adv[mb]
                    if cfg.norm_adv:
                        mb_adv = (mb_adv - mb_adv.mean()) / (mb_adv.std() + 1e-8)
                    pg_loss = clipped_surrogate(ratio, mb_adv, cfg.clip_coef, learner)
                    if cfg.clip_vloss:
                        v_clipped = b_val[mb] + (newvalue - b_val[mb]).clamp(-cfg.clip_coef, cfg.clip_coef)
                        v_loss = 0.5 * torch.max((newvalue - b_ret[mb]) ** 2, (v_clipped - b_ret[mb]) ** 2).mean()
                    else:
                        v_loss = 0.5 * ((newvalue - b_ret[mb]) ** 2).mean()
                    ent = entropy.mean()
                    # BC: demos always; visited states relabelled by the expert (and teacher steps) if asked
                    bc = bc_loss(agent, bc_batch(minibatch_size // 2, g, filled), cfg.aux_coef)
                    mean = agent.actor_mean(feat, mbo["state"])
                    if cfg.relabel:
                        bc = bc + F.mse_loss(mean, mbo["expert"].clamp(-1, 1))
                    elif (~b_learner[mb]).any():
                        sel = ~b_learner[mb]
                        bc = bc + F.mse_loss(mean[sel], mbo["expert"][sel].clamp(-1, 1))
                    loss = pg_weight * pg_loss - cfg.ent_coef * ent + cfg.vf_coef * v_loss + bc_coef * bc
                    if cfg.aux_coef:
                        loss = loss + cfg.aux_coef * aux_loss(agent, feat, mbo["priv"], mbo["state"], mbo["visible"])
                    ctx_loss = torch.zeros(())
                    if agent.context is not None:
                        target = context_targets(mbo["priv"], b_visible[mb])
                        ctx_loss = F.binary_cross_entropy_with_logits(agent.context(feat), target)
                        loss = loss + cfg.context_coef * ctx_loss
                    if not torch.isfinite(loss):
                        raise Diverged(f"loss is {loss.item()} at update {update} (pg {pg_loss.item()}, "
                                       f"value {v_loss.item()}, bc {bc.item()})")
                    optimizer.zero_grad()
                    loss.backward()
                    nn.utils.clip_grad_norm_(agent.parameters(), cfg.max_grad_norm)
                    optimizer.step()
                    stats = dict(policy_loss=pg_loss.item(), value_loss=v_loss.item(), entropy=ent.item(),
                                 approx_kl=approx_kl.item(), bc_loss=bc.item(), context_loss=ctx_loss.item())
                if cfg.target_kl is not None and stats["approx_kl"] > cfg.target_kl:
                    break
            if policy is not agent:
                with torch.no_grad():
                    for pe, pa in zip(policy.parameters(), agent.parameters()):
                        pe.lerp_(pa, 1.0 - cfg.ema_decay)
                    for be, ba in zip(policy.buffers(), agent.buffers()):
                        be.copy_(ba)
            var_y = b_ret.var()
            explained_var = float("nan") if var_y == 0 else float(1 - (b_ret - b_val).var() / var_y)
            if np.isfinite(explained_var):
                ev_ema = 0.9 * ev_ema + 0.1 * explained_var

            # ---- evaluate, checkpoint, log
            t_train = time.time() - t0  # rollout + update: the training loop's throughput
            eval_sr = None
            if update % eval_every == 0 or update == num_updates:
                ev = evaluate(agent_policy(policy), envs, cfg.eval_episodes, cfg.eval_seed)
                eval_sr = last_eval = ev["success_rate"]
                print(f"update {update} step {global_step} {(wall_offset + time.time() - t_start) / 60:.1f} min: "
                      f"held-out success {eval_sr:.2f}", flush=True)
                if eval_sr > best:
                    best = eval_sr
                    checkpoint(update, "best.pt")
            dt = time.time() - t0
            row = dict(global_step=global_step, update=update, wall_time=wall_offset + time.time() - t_start,
                       sps=batch_size / t_train, rollout_sps=batch_size / t_rollout, eval_time=dt - t_train,
                       success_rate=float(np.mean(ep_success)) if ep_success else float("nan"),
                       episode_return=float(np.mean(ep_returns)) if ep_returns else float("nan"),
                       episode_length=float(np.mean(ep_lengths)) if ep_lengths else float("nan"),
                       episodes=len(ep_success), eval_success_rate=eval_sr if eval_sr is not None else "",
                       clipfrac=float(np.mean(clipfracs)), explained_variance=explained_var, bc_coef=bc_coef,
                       explained_variance_ema=ev_ema, pg_weight=pg_weight,
                       learning_rate=lr, adr_progress=adr.progress() if adr else "", **stats)
            metrics.write(row)
            if writer is not None:
                for k, v in row.items():
                    if isinstance(v, (int, float)) and k not in ("global_step", "update"):
                        writer.add_scalar(f"train/{k}", v, global_step)
            if adr is not None:
                envs.call("set_adr_state", adr.state_dict())
            if update % cfg.checkpoint_every == 0 or update == num_updates or stop.stop:
                checkpoint(update)
            bar.set_postfix(success=f"{row['success_rate']:.2f}", eval=f"{last_eval if last_eval is not None else float('nan'):.2f}",
                            sps=f"{row['sps']:.0f}")
            if stop.stop:
                print(f"{stop.signal}: saved {latest} at update {update}; continue with --resume")
                break
    except Diverged as e:
        raise UserError(f"training diverged: {e}; the last good checkpoint is {latest}") from None
    finally:
        envs.close()
        if writer is not None:
            writer.close()
    summary = dict(run_dir=str(run_dir), global_step=global_step, best_eval_success=best, last_eval_success=last_eval,
                   wall_time_min=(wall_offset + time.time() - t_start) / 60, checkpoint=str(latest))
    write_json(run_dir / "summary.json", summary)
    return summary
