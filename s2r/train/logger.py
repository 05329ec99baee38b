"""What a run shows and keeps of itself: metrics.csv (one row per update), TensorBoard, the progress bar."""

from __future__ import annotations

from pathlib import Path

from s2r.progress import tqdm

from .checkpoint import MetricsLog
from .config import TrainConfig

FIELDS = ["global_step", "update", "wall_time", "sps", "rollout_sps", "eval_time", "success_rate", "episode_return",
          "episode_length", "episodes", "eval_success_rate", "policy_loss", "value_loss", "entropy", "approx_kl",
          "clipfrac", "explained_variance", "explained_variance_window", "eval_explained_variance", "pg_weight",
          "surrogate_share", "critic_warmup", "bc_loss", "bc_coef",
          "context_loss", "learning_rate", "adr_progress"]


class Logger:
    def __init__(self, cfg: TrainConfig, run_dir: Path, resume_step: int | None):
        self.metrics = MetricsLog(Path(run_dir) / "metrics.csv", FIELDS, resume_step=resume_step)
        self.writer = None
        if cfg.tensorboard:
            from torch.utils.tensorboard import SummaryWriter

            self.writer = SummaryWriter(str(Path(run_dir) / "tb"))
        self._bar = None
        self.last_eval = None

    def bar(self, first: int, last: int):
        self._bar = tqdm(range(first, last + 1), desc="ppo", unit="update", initial=first - 1, total=last)
        return self._bar

    def bc_row(self, wall_time: float, eval_success_rate: float, bc_mse: float) -> None:
        self.last_eval = eval_success_rate
        self.metrics.write(dict(global_step=0, update=0, wall_time=wall_time, eval_success_rate=eval_success_rate,
                                bc_loss=bc_mse))

    def update_row(self, row: dict) -> None:
        self.metrics.write(row)
        if self.writer is not None:
            for k, v in row.items():
                if isinstance(v, (int, float)) and k not in ("global_step", "update"):
                    self.writer.add_scalar(f"train/{k}", v, row["global_step"])
        if row.get("eval_success_rate") != "":
            self.last_eval = row["eval_success_rate"]
        if self._bar is not None:
            last = self.last_eval if self.last_eval is not None else float("nan")
            self._bar.set_postfix(success=f"{row['success_rate']:.2f}", eval=f"{last:.2f}", sps=f"{row['sps']:.0f}")

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()
