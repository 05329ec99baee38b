"""K CPU worker processes, one GraspDice-v1 each (ManiSkill's CPU backend holds one env per process).

gymnasium's AsyncVectorEnv with the ``spawn`` context (``fork`` hangs SAPIEN's renderer) and shared memory:
frames are written by the workers straight into shared buffers, the learner reads them without a copy through
pipes. Episodes reset in the same step they end (SAME_STEP autoreset), as PPO expects.
"""

from __future__ import annotations

import os
from functools import partial

import gymnasium as gym
import numpy as np

from . import EnvConfig


def _worker_env(cfg: EnvConfig, threads: int = 1) -> gym.Env:
    os.environ.setdefault("XDG_RUNTIME_DIR", f"/tmp/xdg-runtime-{os.getuid()}")
    os.makedirs(os.environ["XDG_RUNTIME_DIR"], exist_ok=True)
    import torch

    torch.set_num_threads(threads)
    from . import make_env
    from .wrappers import TrainObs

    return TrainObs(make_env(cfg))


def make_vector_env(cfg: EnvConfig, num_envs: int, asynchronous: bool = True) -> gym.vector.VectorEnv:
    """``num_envs`` workers (or, with ``asynchronous=False``, in this process: for tests and debugging)."""
    if cfg.sim_backend == "gpu":
        raise NotImplementedError(
            "sim_backend=gpu: build one ManiSkill env with num_envs=N (ManiSkillVectorEnv) and wrap it with "
            "TrainObs batched; not wired into the trainer yet (no GPU to test it on)")
    fns = [partial(_worker_env, cfg) for _ in range(num_envs)]
    mode = gym.vector.AutoresetMode.SAME_STEP
    if asynchronous:
        return gym.vector.AsyncVectorEnv(fns, shared_memory=True, context="spawn", autoreset_mode=mode)
    return gym.vector.SyncVectorEnv(fns, autoreset_mode=mode)


def to_torch(obs: dict, keys=("rgb", "state", "priv", "expert", "depth")) -> dict:
    """Numpy observation batch -> tensors, sharing memory (no copy) where the dtype allows."""
    import torch

    out = {}
    for k in keys:
        if k in obs:
            v = obs[k]
            if v.dtype == np.uint16:
                v = v.astype(np.int32)
            out[k] = torch.from_numpy(np.ascontiguousarray(v))
    return out


def final_infos(info: dict, done: np.ndarray) -> list[dict]:
    """Per finished env, its last step's info (SAME_STEP autoreset puts it under final_info)."""
    fi = info.get("final_info", {})
    return [{k: v[i] for k, v in fi.items() if not k.startswith("_")} for i in np.flatnonzero(done)]
