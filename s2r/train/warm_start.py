"""Before PPO: the demonstrations (collected once, kept in demos.npz), behaviour cloning and its evaluation, ADR."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import torch

from s2r.config import SEEDS
from s2r.envs.vector import to_torch
from s2r.errors import UserError
from s2r.evaluate import agent_policy, evaluate
from s2r.io import write_json, write_npz

from .checkpoint import Progress, demo_chunks
from .config import TrainConfig
from .losses import behaviour_clone, fit_critic
from .rollout import CriticProbe, collect_demos


def demonstrations(cfg: TrainConfig, envs, run_dir: Path) -> dict[str, torch.Tensor]:
    """The expert's demos of this run as tensors: read from demos.npz, or collected chunk by chunk (each chunk a
    file in demos/, kept until demos.npz is written, so a killed collection continues at its first missing chunk)."""
    path = Path(run_dir) / "demos.npz"
    if path.exists():
        demos = returns_for(_read_npz(path), cfg)
        return to_torch(demos, keys=tuple(demos))
    from s2r.progress import tqdm

    chunk_dir = Path(run_dir) / "demos"
    sizes = demo_chunks(cfg)
    bar = tqdm(total=cfg.demo_episodes, desc="demos", unit="ep")
    parts = []
    for c, n in enumerate(sizes):
        f = chunk_dir / f"chunk_{c:05d}.npz"
        if f.exists():
            parts.append(_read_npz(f))
            bar.update(n)
            continue
        # each chunk from its own seeded reset and noise stream: the same chunk whether or not the run was killed
        seeds = [SEEDS.demo(cfg.seed, c, i, cfg.num_envs) for i in range(cfg.num_envs)]
        parts.append(collect_demos(envs, n, seeds, cfg.env.use_depth, cfg.demo_noise, cfg.demo_noise_prob, bar=bar,
                                   gamma=cfg.gamma))
        write_npz(f, parts[-1])
    bar.close()
    demos = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    write_npz(path, dict(demos, returns_gamma=np.float64(cfg.gamma), returns_reward_mode=np.array(cfg.env.reward_mode)))
    shutil.rmtree(chunk_dir, ignore_errors=True)
    return to_torch(demos, keys=tuple(demos))


def returns_for(demos: dict[str, np.ndarray], cfg: TrainConfig) -> dict[str, np.ndarray]:
    """demos.npz's arrays without the record of what their returns are returns of (the collecting run's gamma and
    reward mode), and without ``mc_return`` where those differ from this run's: a run reusing another's demos with
    another --gamma or --reward-mode would warm-start its critic on another objective's values, so it skips that
    warm start (its critic warm-up updates still fit its own rollouts). Demos from before the record keep theirs."""
    gamma, mode = demos.pop("returns_gamma", None), demos.pop("returns_reward_mode", None)
    if gamma is not None and (float(gamma) != cfg.gamma or str(mode) != cfg.env.reward_mode):
        print(f"demos.npz: its returns are of gamma {float(gamma)} and reward {mode}, this run's of gamma "
              f"{cfg.gamma} and reward {cfg.env.reward_mode}: the critic's warm start on them is skipped")
        demos.pop("mc_return", None)
    return demos


def _read_npz(path: Path) -> dict[str, np.ndarray]:
    with np.load(path) as z:
        return {k: z[k] for k in z.files}


def behaviour_cloned(cfg: TrainConfig, agent, policy, demos: dict[str, torch.Tensor], envs,
                     run_dir: Path) -> tuple[Progress, float]:
    """Clone the expert (or load --init-from), copy into the evaluated policy, evaluate on the held-out seeds."""
    from s2r.checkpoint import load_checkpoint, load_weights

    if cfg.init_from is not None:
        if not Path(cfg.init_from).is_file():
            raise UserError(f"--init-from {cfg.init_from}: no such checkpoint")
        load_weights(agent, load_checkpoint(Path(cfg.init_from))["model"])
        bc_mse = float(np.nan)
    else:
        bc_mse = behaviour_clone(agent, demos, cfg)
    critic_ev = fit_critic(agent, demos, cfg)
    policy.load_state_dict(agent.state_dict())
    probe = CriticProbe(agent, cfg.gamma)
    ev = evaluate(agent_policy(agent), envs, cfg.eval_episodes, cfg.eval_seed, on_step=probe.step)
    print(f"behaviour cloning: demo mse {bc_mse:.4f}, held-out success {ev['success_rate']:.2f}; critic warm start: "
          f"explained variance {critic_ev:.2f} on the demos' returns, {probe.explained_variance():.2f} on the "
          "held-out episodes")
    write_json(Path(run_dir) / "bc_eval.json", dict(mse=bc_mse if np.isfinite(bc_mse) else None,
                                                    critic_explained_variance=critic_ev if np.isfinite(critic_ev)
                                                    else None, **ev))
    return Progress(best=ev["success_rate"], last_eval=ev["success_rate"]), bc_mse


def make_adr(cfg: TrainConfig, envs):
    """Automatic domain randomization in the workers, driven from here (None unless --adr)."""
    if not cfg.adr:
        return None
    from s2r.randomizers import ADR, load_profile

    adr = ADR(load_profile(cfg.env.profile), params=cfg.adr_params, cfg=cfg.adr_schedule)
    envs.call("enable_adr", cfg.adr_params, vars(cfg.adr_schedule), adr.state_dict())
    return adr
