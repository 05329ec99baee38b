"""Checkpoints: written atomically by the trainer, read by eval and export (neither imports the trainer)."""

from __future__ import annotations

import io
import random
from pathlib import Path

import numpy as np
import torch

from s2r.config import EnvConfig, from_dict, saved_env
from s2r.io import write_bytes
from s2r.models import ActorCritic, ModelConfig, build_agent

CKPT_SCHEMA = 1


def rng_state() -> dict:
    return dict(torch=torch.get_rng_state(), numpy=np.random.get_state(), python=random.getstate())


def set_rng_state(state: dict) -> None:
    torch.set_rng_state(state["torch"])
    np.random.set_state(state["numpy"])
    random.setstate(state["python"])


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)


def save_checkpoint(path: Path, payload: dict) -> Path:
    """torch.save to memory, then an atomic rename: a kill never leaves half a checkpoint."""
    buf = io.BytesIO()
    torch.save({"schema": CKPT_SCHEMA, **payload}, buf)
    return write_bytes(path, buf.getvalue())


def load_checkpoint(path: Path) -> dict:
    from s2r.errors import UserError

    path = Path(path)
    if not path.is_file():
        raise UserError(f"checkpoint {path}: no such file; pass a .pt from a run's checkpoints/ folder")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as e:  # noqa: BLE001 (a truncated or foreign file)
        raise UserError(f"checkpoint {path}: not a readable s2r checkpoint ({type(e).__name__}); "
                        "use one written by s2r train") from None
    if not isinstance(ckpt, dict) or ckpt.get("schema") != CKPT_SCHEMA or "model" not in ckpt:
        raise UserError(f"checkpoint {path}: not an s2r checkpoint of schema {CKPT_SCHEMA}")
    return ckpt


def configs_of(ckpt: dict) -> tuple[EnvConfig, ModelConfig]:
    """The env and network a checkpoint was trained with (nested configs, or the flat ones of older runs)."""
    c = ckpt["config"]
    env = from_dict(EnvConfig, saved_env(c))
    model = from_dict(ModelConfig, c["model"] if isinstance(c.get("model"), dict) else c)
    return env, model


def load_agent(ckpt: dict) -> tuple[ActorCritic, EnvConfig]:
    """The checkpoint's policy (eval mode) and the env it was trained in."""
    env, model = configs_of(ckpt)
    agent = build_agent(model, env.image_size, env.use_depth)
    load_weights(agent, ckpt["model"])
    agent.eval()
    return agent, env


def load_weights(agent: ActorCritic, state: dict) -> None:
    """load_state_dict, also for a checkpoint from before the privileged state grew (contract.PRIV gained
    time_left at its end): the critic's first layer gets zero weights for the new inputs, so it computes what
    it computed before, and learns to use them; and a plain actor's weights into a residual actor (as its base)."""
    own = agent.state_dict()
    state = dict(state)
    if agent.has_residual and not any(k.startswith("actor.base.") for k in state):
        # a plain actor's weights start a residual one: they become its base, the correction starts at zero
        state = {("actor.base." + k[len("actor."):] if k.startswith("actor.") else k): w for k, w in state.items()}
        state.update({k: w for k, w in own.items() if k.startswith("actor.residual.")})
    for k, w in state.items():
        mine = own.get(k)
        if mine is not None and k.startswith("critic.") and w.ndim == 2 and mine.shape[0] == w.shape[0] \
                and mine.shape[1] > w.shape[1]:
            state[k] = torch.cat([w, torch.zeros(w.shape[0], mine.shape[1] - w.shape[1], dtype=w.dtype)], 1)
    agent.load_state_dict(state)


def init_checkpoint(path: Path, seed: int = 0, env: EnvConfig | None = None, model: ModelConfig | None = None) -> Path:
    """A checkpoint holding a freshly initialized policy (smoke tests, benchmarks)."""
    from s2r.config import to_dict

    env, model = env or EnvConfig(), model or ModelConfig()
    torch.manual_seed(seed)
    agent = build_agent(model, env.image_size, env.use_depth)
    return save_checkpoint(Path(path), dict(
        model=agent.state_dict(), optimizer={}, update=0, global_step=0, rng=rng_state(), adr=None, best=-1.0,
        config=dict(env=to_dict(env), model=to_dict(model), seed=seed), wall_time=0.0, eval_success_rate=None))


__all__ = ["configs_of", "init_checkpoint", "load_agent", "load_checkpoint", "load_weights", "save_checkpoint"]
