"""``s2r replay --rerun FILE.rrd``: the replay as a Rerun recording (open it with ``rerun FILE.rrd``).

Per image topic, on that topic's own frame timeline (and a shared ``log_time`` one): the real frame (a 320-pixel
JPEG thumbnail), the policy's input, the actor's Grad-CAM over it, the OOD score and every action dimension
as scalars; the simulated reference frames once, static. Written to a temporary name and moved into place.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from s2r.errors import UserError


class RerunLog:
    def __init__(self, path: Path, action_names: list[str], sim_frames: np.ndarray):
        try:
            import rerun as rr
        except ImportError:
            raise UserError("--rerun needs rerun-sdk: pip install rerun-sdk (or pip install 's2r[viz]')") from None
        self.rr, self.names = rr, list(action_names)
        self.path = Path(path)
        self.tmp = self.path.with_name("." + self.path.name + ".tmp")
        self.rec = rr.RecordingStream("s2r_replay", recording_id=f"s2r-replay-{self.path.stem}")
        self.rec.save(str(self.tmp))
        self.counts: dict[str, int] = {}
        if len(sim_frames):
            from .figures import _tile  # the report's own tiles

            row = np.concatenate([_tile(f) for f in sim_frames[:8]], axis=1)
            self.rec.log("sim_reference", rr.Image(row), static=True)

    def frames(self, topic: str, stamps, originals, inputs: np.ndarray, actions: np.ndarray, ood: np.ndarray,
               cams: np.ndarray) -> None:
        from .figures import overlay

        rr, rec = self.rr, self.rec
        base = topic.strip("/") or "camera"
        timeline = f"frame {topic}"
        for k in range(len(inputs)):
            i = self.counts.get(topic, 0)
            self.counts[topic] = i + 1
            rec.reset_time()
            rec.set_time(timeline, sequence=i)
            rec.set_time("log_time", timestamp=int(stamps[k]) * 1e-9)
            if originals[k] is not None:
                rec.log(f"{base}/real", rr.Image(originals[k]).compress(jpeg_quality=80))
            rec.log(f"{base}/policy_input", rr.Image(inputs[k]))
            rec.log(f"{base}/grad_cam", rr.Image(overlay(inputs[k], cams[k])))
            rec.log(f"{base}/ood", rr.Scalars(float(ood[k])))
            for name, v in zip(self.names, actions[k]):
                rec.log(f"{base}/action/{name}", rr.Scalars(float(v)))

    def close(self, keep: bool = True) -> None:
        self.rec.flush()
        self.rec.disconnect()
        if keep and self.tmp.exists():
            os.replace(self.tmp, self.path)
        else:
            self.tmp.unlink(missing_ok=True)
