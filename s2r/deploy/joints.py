"""The robot's own state for each replayed frame: the log's JointState, matched to the contract's joints by name
(the simulator's names or a real driver's aliases), time-synced to the frame, the tcp pose from the contract's
forward kinematics."""

from __future__ import annotations

import bisect
from typing import Optional

import numpy as np

from s2r import contract

from .decode import field

MAX_LAG_NS = 200_000_000
"""a JointState more than this before a frame (or after it) is not that frame's state"""


def _index_of(names: list[str]) -> Optional[list[Optional[int]]]:
    """Per contract joint, its position in a JointState's name list (None where absent); None without the arm."""
    where = {n: i for i, n in enumerate(names)}
    out = []
    for j in contract.JOINTS:
        out.append(next((where[a] for a in [j, *contract.JOINT_ALIASES.get(j, [])] if a in where), None))
    return out if all(i is not None for i in out[:len(contract.ARM_JOINTS)]) else None


class JointTrack:
    """JointState messages as they are read, and the policy's state at a frame's time."""

    def __init__(self):
        self.stamps: list[int] = []
        self.q: list[np.ndarray] = []
        self.topic: Optional[str] = None
        self.unmatched: Optional[list[str]] = None

    def add(self, topic: str, stamp: int, msg) -> None:
        names, pos = list(field(msg, "name", []) or []), list(field(msg, "position", []) or [])
        idx = _index_of(names)
        if idx is None or len(pos) < len(names):
            self.unmatched = names
            return
        # finger joints the log lacks (or names another way) stay NaN: the sim's mean fills them in
        q = np.array([pos[i] if i is not None else np.nan for i in idx], np.float64)
        k = bisect.bisect(self.stamps, stamp)
        self.stamps.insert(k, stamp)
        self.q.insert(k, q)
        self.topic = self.topic or topic

    def states(self, stamps: list[int], fallback: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(states [n, STATE], lag in ns per frame, -1 where no JointState was close enough: fallback used)."""
        out = np.repeat(fallback[None].astype(np.float32), len(stamps), 0)
        lags = np.full(len(stamps), -1, np.int64)
        for k, t in enumerate(stamps):
            i = bisect.bisect(self.stamps, t)
            best = min((j for j in (i - 1, i) if 0 <= j < len(self.stamps)), key=lambda j: abs(self.stamps[j] - t),
                       default=None)
            if best is None or abs(self.stamps[best] - t) > MAX_LAG_NS:
                continue
            q = self.q[best]
            q9 = np.where(np.isnan(q), fallback[:len(contract.JOINTS)], q)
            out[k] = contract.state_vector(q9, contract.tcp_pose(q9[:len(contract.ARM_JOINTS)]))
            lags[k] = abs(self.stamps[best] - t)
        return out, lags
