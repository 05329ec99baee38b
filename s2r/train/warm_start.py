"""Before PPO: the demonstrations (collected once, kept in demos.npz), behaviour cloning and its evaluation, ADR."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from s2r.envs.vector import to_torch
from s2r.errors import UserError
from s2r.evaluate import agent_policy, evaluate
from s2r.io import write_json, write_npz

from .checkpoint import Progress
from .config import TrainConfig
from .losses import behaviour_clone
from .rollout import collect_demos


def demonstrations(cfg: TrainConfig, envs, run_dir: Path) -> dict[str, torch.Tensor]:
    """The expert's demos of this run as tensors: read from demos.npz, or collected and written there."""
    path = Path(run_dir) / "demos.npz"
    if path.exists():
        with np.load(path) as z:
            demos = {k: z[k] for k in z.files}
    else:
        demos = collect_demos(envs, cfg.demo_episodes, cfg.seed + 10_000, cfg.env.use_depth, cfg.demo_noise,
                              cfg.demo_noise_prob)
        write_npz(path, demos)
    return to_torch(demos, keys=tuple(demos))


def behaviour_cloned(cfg: TrainConfig, agent, policy, demos: dict[str, torch.Tensor], envs,
                     run_dir: Path) -> tuple[Progress, float]:
    """Clone the expert (or load --init-from), copy into the evaluated policy, evaluate on the held-out seeds."""
    from s2r.checkpoint import load_checkpoint

    if cfg.init_from is not None:
        if not Path(cfg.init_from).is_file():
            raise UserError(f"--init-from {cfg.init_from}: no such checkpoint")
        agent.load_state_dict(load_checkpoint(Path(cfg.init_from))["model"])
        bc_mse = float(np.nan)
    else:
        bc_mse = behaviour_clone(agent, demos, cfg)
    policy.load_state_dict(agent.state_dict())
    ev = evaluate(agent_policy(agent), envs, cfg.eval_episodes, cfg.eval_seed)
    print(f"behaviour cloning: demo mse {bc_mse:.4f}, held-out success {ev['success_rate']:.2f}")
    write_json(Path(run_dir) / "bc_eval.json", dict(mse=bc_mse if np.isfinite(bc_mse) else None, **ev))
    return Progress(best=ev["success_rate"], last_eval=ev["success_rate"]), bc_mse


def make_adr(cfg: TrainConfig, envs):
    """Automatic domain randomization in the workers, driven from here (None unless --adr)."""
    if not cfg.adr:
        return None
    from s2r.randomizers import ADR, load_profile
    from s2r.randomizers.adr import ADRConfig

    adr = ADR(load_profile(cfg.env.profile), params=cfg.adr_params, cfg=ADRConfig())
    envs.call("enable_adr", cfg.adr_params, vars(ADRConfig()), adr.state_dict())
    return adr
