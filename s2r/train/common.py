"""Plumbing the trainer shares with eval and export: checkpoints, the metrics log, signals, obs -> tensors."""

from __future__ import annotations

import csv
import io
import os
import random
import signal
from pathlib import Path
from typing import Any, Optional

import numpy as np
import torch

from s2r.io import write_bytes, write_text

CKPT_SCHEMA = 1


def to_torch(obs: dict, keys=("rgb", "state", "priv", "expert", "depth")) -> dict[str, torch.Tensor]:
    """Numpy observation batch -> tensors, sharing memory (no copy) where the dtype allows."""
    out = {}
    for k in keys:
        if k in obs:
            v = obs[k]
            if v.dtype == np.uint16:
                v = v.astype(np.int32)
            out[k] = torch.from_numpy(np.ascontiguousarray(v))
    return out


def image_input(obs: dict[str, torch.Tensor]) -> torch.Tensor:
    """The policy's camera input: RGB, or RGB + depth (mm) as a 4th channel."""
    if "depth" in obs:
        return torch.cat([obs["rgb"].to(torch.int32), obs["depth"].to(torch.int32)], dim=-1)
    return obs["rgb"]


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


class MetricsLog:
    """metrics.csv, one row per update; on resume, rows past the checkpoint's step are dropped."""

    def __init__(self, path: Path, fields: list[str], resume_step: Optional[int] = None):
        self.path, self.fields = Path(path), fields
        rows = []
        if resume_step is not None and self.path.exists():
            with open(self.path, newline="") as f:
                rows = [r for r in csv.DictReader(f) if int(float(r["global_step"])) <= resume_step]
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=fields, extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)
        write_text(self.path, buf.getvalue())

    def write(self, row: dict[str, Any]) -> None:
        with open(self.path, "a", newline="") as f:
            csv.DictWriter(f, fieldnames=self.fields, extrasaction="ignore").writerow(
                {k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in row.items()})
            f.flush()
            os.fsync(f.fileno())


class StopFlag:
    """SIGINT / SIGTERM ask the loop to save and leave at the end of the current update."""

    def __init__(self):
        self.stop = False
        self.signal: Optional[str] = None
        for s in (signal.SIGINT, signal.SIGTERM):
            signal.signal(s, self._handle)

    def _handle(self, signum, frame):
        if self.stop:  # a second Ctrl-C: leave now
            raise KeyboardInterrupt
        self.stop = True
        self.signal = signal.Signals(signum).name
