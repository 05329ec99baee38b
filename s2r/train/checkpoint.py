"""The trainer's state on disk: checkpoints (policy, trained weights, optimizer, RNG, ADR, counters), resume,
metrics.csv and the signals that ask a run to save and stop."""

from __future__ import annotations

import csv
import json
import io
import os
import signal
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional

from s2r.checkpoint import load_checkpoint, rng_state, save_checkpoint, set_rng_state
from s2r.errors import UserError
from s2r.io import write_text

from .config import TrainConfig, to_dict

# the settings a resumed run must share with the run it continues
RESUME_KEYS = ("num_envs", "num_steps", "seed", "demo_episodes", "demo_chunk", "demo_noise", "demo_noise_prob")
RESUME_ENV_KEYS = ("profile", "control_mode", "image_size", "obs_mode")


@dataclass
class Progress:
    """Where a run stands; saved in every checkpoint."""

    update: int = 0
    global_step: int = 0
    best: float = -1.0
    ev_window: list = field(default_factory=list)
    """ev_moments of the last pg_gate_window updates: the gate's pooled explained variance"""
    last_eval: Optional[float] = None
    wall_offset: float = 0.0
    tuning_updates: int = 0
    """fine-tuning updates (after the critic's warm-up) so far, and how many had the surrogate on"""
    surrogate_updates: int = 0


class Checkpoints:
    """checkpoints/*.pt of one run: the evaluated (EMA) policy as ``model``, the trained weights as ``online``."""

    def __init__(self, run_dir: Path, cfg: TrainConfig, t_start: float):
        self.dir, self.cfg, self.t_start = Path(run_dir) / "checkpoints", cfg, t_start
        self.latest = self.dir / "latest.pt"
        self.bc = self.dir / "bc.pt"
        self._resume_ckpt: Optional[dict] = None

    def resume_checkpoint(self) -> dict:
        """The resume point's contents, read once (prepare checks it, resume loads it)."""
        if self._resume_ckpt is None:
            self._resume_ckpt = load_checkpoint(self.resume_point())
        return self._resume_ckpt

    def resume_point(self) -> Optional[Path]:
        """The checkpoint a resumed run continues from: the last PPO one, else the cloned policy (a run killed
        between behaviour cloning and its first PPO checkpoint), else none (demos, if written, are reused)."""
        return next((p for p in (self.latest, self.bc) if p.exists()), None)

    def save(self, name: str, ln, p: Progress, update: int) -> None:
        """``ln``: the Learner (agent, policy, optimizer, adr)."""
        save_checkpoint(self.dir / name, dict(
            model=ln.policy.state_dict(), optimizer=ln.optimizer.state_dict(), update=update,
            global_step=p.global_step, rng=rng_state(), adr=ln.adr.state_dict() if ln.adr else None, best=p.best,
            ev_window=p.ev_window, tuning_updates=p.tuning_updates, surrogate_updates=p.surrogate_updates,
            config=to_dict(self.cfg), wall_time=p.wall_offset + time.time() - self.t_start,
            eval_success_rate=p.last_eval,
            **(dict(online=ln.agent.state_dict()) if ln.policy is not ln.agent else {})))

    def resume(self, ln, envs) -> Progress:
        """Load the resume point into the learner and return where the run stood."""
        path = self.resume_point()
        ckpt = self.resume_checkpoint()
        ln.agent.load_state_dict(ckpt.get("online", ckpt["model"]))
        ln.policy.load_state_dict(ckpt["model"])
        ln.optimizer.load_state_dict(ckpt["optimizer"])
        if ln.adr is not None and ckpt.get("adr"):
            ln.adr.load_state_dict(ckpt["adr"])
            envs.call("set_adr_state", ln.adr.state_dict())
        set_rng_state(ckpt["rng"])
        print(f"resumed {self.dir.parent} from {path.name} at update {ckpt['update']} (step {ckpt['global_step']})")
        return Progress(update=ckpt["update"], global_step=ckpt["global_step"], best=ckpt.get("best", -1.0),
                        ev_window=ckpt.get("ev_window", []), last_eval=ckpt.get("eval_success_rate"),
                        tuning_updates=ckpt.get("tuning_updates", 0), surrogate_updates=ckpt.get("surrogate_updates", 0),
                        wall_offset=ckpt["wall_time"])


def prepare(cfg: TrainConfig, ckpts: Checkpoints) -> None:
    """Refuse bad input before anything starts: a run dir that holds a run (or not, with --resume), a resumed
    run's settings that differ, a bad profile or count. A resumed run says in one line where it continues."""
    from s2r.randomizers import load_profile

    run_dir = ckpts.dir.parent
    point = ckpts.resume_point()
    chunks = demo_chunks_written(run_dir)
    demos = (run_dir / "demos.npz").exists()
    if cfg.resume and point is None and not demos and not chunks:
        raise UserError(f"--resume: {run_dir} holds no checkpoint and no demos; start the run without --resume")
    if not cfg.resume and (point is not None or chunks):
        what = point.name if point is not None else "demos/"
        raise UserError(f"{run_dir} already holds a run ({what}); pass --resume to continue it or choose "
                        "another --run-dir")
    load_profile(cfg.env.profile, axes=cfg.env.axes)
    if cfg.num_envs < 1 or cfg.total_steps < 1:
        raise UserError("--num-envs and --total-steps must be at least 1")
    if cfg.demo_episodes < 1 or cfg.bc_epochs < 0:
        raise UserError(f"--demo-episodes {cfg.demo_episodes} / --bc-epochs {cfg.bc_epochs}: need at least one demo "
                        "episode and no negative epoch count")
    if not cfg.resume:
        return
    if point is not None:
        check_resumable(ckpts.resume_checkpoint()["config"], cfg)
        return  # Checkpoints.resume says where
    if (run_dir / "config.json").exists():
        check_resumable(json.loads((run_dir / "config.json").read_text()), cfg)
    if demos:
        print(f"resuming {run_dir} from its demonstrations (demos.npz): behaviour cloning starts again")
    else:
        print(f"resuming {run_dir} during its demonstrations: {chunks} of {len(demo_chunks(cfg))} chunks written, "
              "the collection continues")


def demo_chunks(cfg: TrainConfig) -> list[int]:
    """Episodes per demo chunk: demo_chunk each, the rest in the last."""
    size = max(1, cfg.demo_chunk)
    full, rest = divmod(cfg.demo_episodes, size)
    return [size] * full + ([rest] if rest else [])


def demo_chunks_written(run_dir: Path) -> int:
    d = Path(run_dir) / "demos"
    return len(list(d.glob("chunk_*.npz"))) if d.is_dir() else 0


def check_resumable(saved: dict, cfg: TrainConfig) -> None:
    from s2r.config import saved_env

    now = to_dict(cfg)
    env = saved_env(saved)
    pairs = [(k, saved[k], now[k]) for k in RESUME_KEYS if k in saved]  # runs older than a key skip it
    pairs += [(k, env.get(k), now["env"][k]) for k in RESUME_ENV_KEYS]
    # the network's shape: a run from before the residual (2026-12-18) saved no residual_hidden, and had none
    was_residual = (saved.get("model") or {}).get("residual_hidden", 0)
    pairs.append(("residual_hidden", was_residual, now["model"]["residual_hidden"]))
    for k, was, is_ in pairs:
        if was != is_:
            raise UserError(f"--resume: --{k.replace('_', '-')} {is_} differs from the run's {was}")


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
