"""DAgger's aggregate data set: the last rollouts' visited states, relabelled by the expert, beside the demos.

A ring of ``slots`` rollouts; each rollout is also a file under ``run_dir/dagger/``, so a resumed run rebuilds the
same ring (the update that wrote a file owns slot ``(update - 1) % slots``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from s2r.envs.vector import to_torch
from s2r.io import write_npz

KEYS = ("rgb", "state", "priv", "expert", "depth", "visible")


class AggregateSet:
    def __init__(self, demos: dict[str, torch.Tensor], folder: Path, slots: int, rollout_size: int):
        self.demos, self.folder, self.slots, self.size = demos, Path(folder), slots, rollout_size
        self.keys = [k for k in KEYS if k in demos]
        self.n_demo = len(demos["state"])
        self.data = {k: torch.zeros((slots * rollout_size,) + demos[k].shape[1:], dtype=demos[k].dtype)
                     for k in self.keys}
        self.filled = 0

    def _put(self, update: int, chunk: dict[str, torch.Tensor]) -> None:
        s0 = ((update - 1) % self.slots) * self.size
        for k in self.keys:
            self.data[k][s0:s0 + self.size] = chunk[k]

    def restore(self, start_update: int) -> None:
        """Refill the ring from the files of the updates before ``start_update`` (a resumed run)."""
        for u in range(max(1, start_update - self.slots), start_update):
            f = self.folder / f"{u:06d}.npz"
            if self.slots and f.exists():
                with np.load(f) as z:
                    self._put(u, to_torch({k: z[k] for k in z.files}, keys=self.keys))

    def add(self, update: int, rollout: dict[str, torch.Tensor]) -> None:
        """This update's rollout (flat, expert-labelled) into its slot and its file; the oldest file goes."""
        if not self.slots:
            return
        self._put(update, rollout)
        write_npz(self.folder / f"{update:06d}.npz", {k: rollout[k].numpy() for k in self.keys})
        (self.folder / f"{update - self.slots:06d}.npz").unlink(missing_ok=True)
        self.filled = min(update, self.slots) * self.size

    def sample(self, n: int, g: torch.Generator) -> dict[str, torch.Tensor]:
        """n samples from the demos and the aggregate set together, uniformly."""
        i = torch.randint(0, self.n_demo + self.filled, (n,), generator=g)
        d, a = i[i < self.n_demo], i[i >= self.n_demo] - self.n_demo
        return {k: torch.cat([self.demos[k][d], self.data[k][a]]) for k in self.keys}
