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


def joint_positions(names, positions) -> Optional[np.ndarray]:
    """A JointState's positions in the contract's joint order (contract.JOINTS), matched by name or alias; the
    finger joints it lacks are NaN. None where it lacks one of the arm's joints (or has fewer positions than
    names)."""
    names, positions = list(names), list(positions)
    idx = _index_of(names)
    if idx is None or len(positions) < len(names):
        return None
    return np.array([positions[i] if i is not None else np.nan for i in idx], np.float64)


def robot_state(q: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    """The policy's state (contract.STATE) from the contract's joint positions, NaN ones (finger joints a log or
    a driver lacks) taken from ``fallback`` (a state, the sim reference's mean), the tcp pose from the contract's
    forward kinematics."""
    q9 = np.where(np.isnan(q), fallback[:len(contract.JOINTS)], q)
    return contract.state_vector(q9, contract.tcp_pose(q9[:len(contract.ARM_JOINTS)]))


class JointTrack:
    """JointState messages as they are read, and the policy's state at a frame's time."""

    def __init__(self):
        self.stamps: list[int] = []
        self.q: list[np.ndarray] = []
        self.topic: Optional[str] = None
        self.unmatched: Optional[list[str]] = None

    def add(self, topic: str, stamp: int, msg) -> None:
        names = list(field(msg, "name", []) or [])
        # finger joints the log lacks (or names another way) stay NaN: the sim's mean fills them in
        q = joint_positions(names, field(msg, "position", []) or [])
        if q is None:
            self.unmatched = names
            return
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
            out[k] = robot_state(self.q[best], fallback)
            lags[k] = abs(self.stamps[best] - t)
        return out, lags

    def grasp(self) -> Optional[dict]:
        """The edge of what the log's gripper closed on: the median opening of the pads (the two finger joints'
        travel, contract units) over the JointStates whose opening reads as holding something
        (contract.HOLDING_OPENING_M), plus contract.PAD_SQUEEZE_M; None where the fingers never held anything or
        the log names no finger joints. A grasped object smaller than the training dice needs more precision than
        the pads' tolerance the open-loop misses are counted with."""
        if not self.q:
            return None
        opening = np.asarray(self.q)[:, len(contract.ARM_JOINTS):].sum(1)
        lo, hi = contract.HOLDING_OPENING_M
        held = np.isfinite(opening) & (opening > lo) & (opening < hi)
        if not held.any():
            return None
        return dict(edge_m=float(np.median(opening[held]) + contract.PAD_SQUEEZE_M), messages=int(held.sum()))


def object_report(grasp: Optional[dict], meta: dict) -> dict:
    """What a replay says of the object the log's gripper held, against the edges the bundle was trained on."""
    trained = (meta.get("object") or {}).get("dice_edge_m")
    if grasp is None:
        return dict(edge_m=None, messages=0, trained_edge_m=trained, outside_training=None,
                    note="the log's fingers never held anything (or it names no finger joints): size unknown")
    out = dict(**grasp, trained_edge_m=trained, outside_training=None)
    if trained is None:
        return dict(out, note="this bundle predates s2r recording its training dice (re-export it to compare)")
    lo, hi = trained
    # the estimate's own spread (about 1 mm a grasp) is no reason to call a log outside
    out["outside_training"] = not lo - 0.001 <= grasp["edge_m"] <= hi + 0.001
    return dict(out, note=f"an object of about {grasp['edge_m'] * 1000:.1f} mm: the pads' median opening on it over "
                          f"{grasp['messages']} joint states, plus the {contract.PAD_SQUEEZE_M * 1000:g} mm they "
                          f"squeeze; trained on {lo * 1000:g}-{hi * 1000:g} mm")
