"""The replayer: per image topic, decode and adapt each frame, run the bundle in batches, accumulate what the gap
report needs; ``OutputLog`` writes replay.mcap (the camera messages as they were, beside the policy's actions)."""

from __future__ import annotations

import json
import os
import re
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

import numpy as np
import torch

from s2r import contract
from s2r.gap import ColorStats, OODScorer
from s2r.progress import tqdm

from .adapt import CropPlan, plan_for, policy_view, thumbnail
from .bundle import BundleError, Policy
from .decode import UnsupportedEncoding, frame_id, stamp_ns
from .joints import JointTrack, object_report
from .reader import LogError, camera_info, classify, info_topic_for, iter_messages, pair_calibration, scan

ACTION_TOPIC = "/s2r/policy_action"
OOD_TOPIC = "/s2r/ood_score"
VIRTUAL_LOOP_MAX_FRAMES = 8192
MOUNT_MAX_FRAMES = 600
"""depth frames kept for the camera mount's reading (at most 128 wide: under 40 MB)"""
"""the frames a topic keeps for the virtual loop (s2r.gap.virtual_loop; 12 KB each at 64 px, 100 MB at most): a
longer log's episodes are re-driven on its first ones"""


@dataclass
class TopicSettings:
    """What is known of a topic before its frames: its schema, decoder kind, calibration topic, crop."""

    topic: str
    schema: str
    kind: str
    info_topic: Optional[str] = None
    paired_by: str = ""
    """how the calibration was paired with the image topic: namespace, frame_id, the log's only calibration"""
    plan: Optional[CropPlan] = None
    encoding: str = ""
    frame_kind: str = ""


@dataclass
class TopicAccumulators:
    """What the report is computed from, growing with each batch."""

    frames: int = 0
    failed_frames: int = 0
    errors: list = field(default_factory=list)
    unsupported: Optional[str] = None
    times: list = field(default_factory=list)
    feats: list = field(default_factory=list)
    actions: list = field(default_factory=list)
    color: ColorStats = field(default_factory=ColorStats)
    depth: list = field(default_factory=list)
    mount: list = field(default_factory=list)
    """per depth frame with intrinsics (up to MOUNT_MAX_FRAMES), (stamp, depth [h, w] m at most 128 wide, 3x3 K at
    that size): the camera mount's reading (s2r.deploy.mount)"""
    samples: list = field(default_factory=list)  # (original, adapted, scale) for figures
    reasons: dict = field(default_factory=dict)
    """why frames failed: reason -> count"""
    state_lags: list = field(default_factory=list)
    """per frame, ns between it and the JointState that gave the policy its state (-1: none; sim mean used)"""
    tcp_quat: list = field(default_factory=list)
    """per frame, the tcp orientation (w x y z) that state holds; NaN where the sim mean was used"""
    tta_actions: list = field(default_factory=list)
    """per batch, [frames, views, action]: the actions on the perturbed copies (s2r.gap.metrics.tta_views)"""
    kept: list = field(default_factory=list)
    """per batch, (the adapted frames, the states fed with them, their lags): the virtual loop's input, where the log
    has commanded actions and joint states (up to VIRTUAL_LOOP_MAX_FRAMES)"""
    kept_frames: int = 0

    def fail(self, e: Exception) -> None:
        self.failed_frames += 1
        why = f"{type(e).__name__}: {str(e).splitlines()[0][:120] if str(e) else ''}"
        self.reasons[why] = self.reasons.get(why, 0) + 1
        if len(self.errors) < 5:
            self.errors.append(f"{type(e).__name__}: {e}")


@dataclass
class TopicState:
    """One image topic of one log: settings, the frames waiting for the next batch, the accumulators."""

    settings: TopicSettings
    pending: list = field(default_factory=list)
    pending_bytes: int = 0
    acc: TopicAccumulators = field(default_factory=TopicAccumulators)

    @property
    def topic(self) -> str:
        return self.settings.topic


def _safe(topic: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", topic.strip("/")) or "topic"


class HeapTrimmer:
    """Called after each batch: returns freed heap pages to the kernel (glibc's malloc_trim) once the RSS has grown
    ``slack_mb`` past the first batch's after the last trim; a no-op except on Linux with glibc. A batch frees its
    buffers (chunks, frames, activations) into a heap where each batch's kept results sit above them; untrimmed,
    those free pages stay resident and the peak RSS grows by about a JPEG per frame over a long log. Trimming after
    every batch costs 10-15% of the replay's speed (the next batch faults its pages in again), hence the slack
    (docs/decisions.md, 2026-12-22)."""

    def __init__(self, slack_mb: int = 32):
        import ctypes
        import platform

        self._malloc_trim = None
        if platform.system() == "Linux" and platform.libc_ver()[0] == "glibc":
            self._malloc_trim, self._page = ctypes.CDLL(None).malloc_trim, os.sysconf("SC_PAGE_SIZE")
        self.slack, self.working_set = slack_mb * 2**20, None

    def __call__(self) -> None:
        if self._malloc_trim is None:
            return
        with open("/proc/self/statm") as f:
            rss = int(f.read().split()[1]) * self._page
        if self.working_set is None:
            self.working_set = rss  # the first batch after a trim has faulted its pages in again
        elif rss > self.working_set + self.slack:
            self._malloc_trim(0)
            self.working_set = None


class Replayer:
    """Replays logs through one bundle; ``cfg`` is the ReplayConfig."""

    def __init__(self, policy: Policy, cfg):
        self.p, self.cfg = policy, cfg
        self.meta = policy.meta
        self.size = self.meta["observation"]["image"]["height"]
        self.pool = ThreadPoolExecutor(cfg.decode_threads)
        self.heap = HeapTrimmer()
        self.ref = policy.reference
        if self.ref is None:
            raise BundleError(f"bundle {policy.path}: sim_reference.npz is missing; re-run `s2r export`")
        self.ood = OODScorer(self.ref["feature_mean"], self.ref["feature_cov"], self.ref["feature_sample"])
        self.state = torch.as_tensor(self.ref["state_mean"], dtype=torch.float32)
        self.scale = np.asarray(self.meta["action"]["scale_from_normalized"], np.float32)
        self.csv_rows: list = []
        self.rerun = None
        """a RerunLog (--rerun), fed each batch"""
        self.joints = JointTrack()
        """the current log's JointState (a new one per file)"""
        self.keep_frames = False
        """whether the current log can be re-driven (it has commanded actions and joint states): its frames are kept"""

    # ------------------------------------------------------------------ per frame
    def _decode_adapt(self, st: TopicSettings, m, intr):
        """(Decoded, adapted image), (Decoded, None) for depth, or (the exception, None) for a frame that fails."""
        try:
            if st.plan is None or (intr is not None and st.plan.note.startswith("no CameraInfo")):
                st.plan = plan_for(st.kind, m.msg, self.meta["observation"]["image"], intr)
            return policy_view(st.kind, m.msg, st.plan, self.size)
        except Exception as e:  # noqa: BLE001  (a corrupt frame is counted and skipped; unsupported is named)
            return e, None

    def flush(self, ts: TopicState) -> list:
        """Decode and run the pending frames of a topic; returns (log_time, stamp, action) for the output log."""
        if not ts.pending:
            return []
        pend, ts.pending, ts.pending_bytes = ts.pending, [], 0
        st, acc = ts.settings, ts.acc
        # consumed as they come: each full-size frame is freed once adapted, not held for the whole batch
        results = self.pool.map(lambda a: self._decode_adapt(st, a[0], a[1]), [(m, i) for m, i, _ in pend])
        imgs, times, thumbs = [], [], []
        for (m, intr, t), (d, img) in zip(pend, results):
            if isinstance(d, UnsupportedEncoding):
                acc.unsupported = str(d)
                acc.failed_frames += 1
                continue
            if isinstance(d, Exception):
                acc.fail(d)
                continue
            st.encoding, st.frame_kind = d.encoding, d.kind
            if d.kind == "depth":
                v = d.image[np.isfinite(d.image) & (d.image > 0)]
                acc.depth.append((float(np.median(v)) if v.size else float("nan"), float(v.size) / d.image.size))
                if intr and "fx" in intr and len(acc.mount) < MOUNT_MAX_FRAMES:
                    acc.mount.append(_mount_frame(t, d.image, intr))
                acc.frames += 1
                acc.times.append(t)
                continue
            imgs.append(img)
            times.append((t, m.log_time))
            if self.rerun is not None:
                thumbs.append(thumbnail(d.image, 320)[0])
            if len(acc.samples) < 6 or (acc.frames % 97 == 0 and len(acc.samples) < 12):
                small, k = thumbnail(d.image)  # the figures' originals, not 12 full frames in memory
                acc.samples.append((small if small.shape[2] == 3 else np.repeat(small, 3, 2), img, d.scale * k))
        if not imgs:
            return []
        batch = np.stack(imgs)
        rows = self._run_policy(acc, batch, times)
        if self.rerun is not None:
            self._to_rerun(st.topic, batch, rows, thumbs)
        del batch, imgs, results  # freed before the trim, not at the return
        self.heap()
        return rows

    def _to_rerun(self, topic: str, imgs: np.ndarray, rows: list, thumbs: list) -> None:
        from .figures import grad_cam

        batch = torch.from_numpy(imgs)
        priv = torch.as_tensor(self.ref["priv_mean"], dtype=torch.float32).expand(len(imgs), -1)
        with torch.jit.optimized_execution(False):
            cams, _ = grad_cam(self.p.module, batch, self.state.expand(len(imgs), -1), priv)
        self.rerun.frames(topic, [t for _, t, _, _ in rows], thumbs, imgs, np.stack([a for _, _, a, _ in rows]),
                          np.array([o for *_, o in rows]), cams)

    def _run_policy(self, acc: TopicAccumulators, imgs: np.ndarray, times: list) -> list:
        batch = torch.from_numpy(imgs)
        # the robot's own state where the log's JointState gives it, else the sim reference's mean
        states, lags = self.joints.states([t for t, _ in times], self.state.numpy())
        acc.state_lags.extend(lags.tolist())
        qw = contract.STATE.index("tcp_pose.qw")
        quat = states[:, qw:qw + 4].astype(np.float64)
        quat[lags < 0] = np.nan
        acc.tcp_quat.extend(quat)
        # the plain interpreter: the profiling executor's first calls (per batch shape) cost more than a replay's
        # whole inference on a short log
        with torch.no_grad(), torch.jit.optimized_execution(False):
            feats, acts = self.p.module.features_and_action(batch, torch.from_numpy(states))
        feats, acts = feats.numpy(), acts.numpy()
        if self.cfg.tta:
            acc.tta_actions.append(self._tta(imgs, torch.from_numpy(states), [t for t, _ in times]))
        room = VIRTUAL_LOOP_MAX_FRAMES - acc.kept_frames if self.keep_frames else 0
        if room > 0:
            acc.kept.append((imgs[:room], states[:room], lags[:room]))  # the batch's own arrays, not copied
            acc.kept_frames += min(room, len(imgs))
        acc.feats.append(feats)
        acc.actions.append(acts)
        acc.color.update(imgs[..., :3])
        acc.frames += len(imgs)
        acc.times.extend(t for t, _ in times)
        ood = self.ood(feats)  # the scorer is the bundle's (sim reference), so each frame's score is final here
        return [(lt, t, a, o) for (t, lt), a, o in zip(times, acts, ood)]

    def _tta(self, imgs: np.ndarray, states, stamps: list) -> np.ndarray:
        """The policy's actions on the batch's perturbed copies, [frames, views, action] (views in TTA_VIEWS order).
        One pass per view, each the batch's own size: a pass over all the views at once needs buffers larger than
        the plain pass's, which the heap does not reuse, and the peak RSS then creeps up over a long log."""
        from s2r.gap.metrics import TTA_VIEWS, tta_views

        views = tta_views(imgs, stamps)
        with torch.no_grad(), torch.jit.optimized_execution(False):
            a = [self.p.module.features_and_action(torch.from_numpy(views[v]), states)[1].numpy() for v in TTA_VIEWS]
        return np.stack(a, axis=1)

    # ------------------------------------------------------------------ per file
    def _image_topics(self, path: Path, sc) -> dict:
        images = {t: s for t, s in sc.topics.items() if classify(s) in ("raw", "compressed")}
        if self.cfg.topic is not None:
            if self.cfg.topic not in sc.topics:
                raise LogError(f"{path}: no topic {self.cfg.topic!r}; image topics: {', '.join(images) or 'none'}")
            if self.cfg.topic not in images:
                raise LogError(f"{path}: topic {self.cfg.topic!r} is {sc.topics[self.cfg.topic]}, not an image; "
                               f"image topics: {', '.join(images) or 'none'}")
            images = {self.cfg.topic: images[self.cfg.topic]}
        if not images and sc.truncated and not sc.topics:
            raise LogError(f"{path}: truncated before its first message ({sc.error}); copy the log again")
        if not images:
            listing = ", ".join(f"{t} ({s})" for t, s in sorted(sc.topics.items())) or "none"
            raise LogError(f"{path}: no camera stream (no Image/CompressedImage/RawImage topic); topics found: {listing}")
        return images

    def run_file(self, path: Path, out_dir: Path, writer) -> dict:
        """One pass over the log: calibrations, joint states and actions as they come, frames in batches."""
        sc = scan(path)
        images = self._image_topics(path, sc)
        info_topics = [t for t, s in sc.topics.items() if classify(s) == "camera_info"]
        action_topics = [t for t, s in sc.topics.items() if classify(s) == "action"]
        joint_topics = [t for t, s in sc.topics.items() if classify(s) == "joint_state"]
        self.joints = JointTrack()
        self.keep_frames = bool((self.cfg.virtual_loop or self.cfg.reaim) and action_topics and joint_topics)
        states = {t: TopicState(TopicSettings(t, s, classify(s), info_topic=info_topic_for(t, info_topics)))
                  for t, s in images.items()}
        for ts in states.values():
            ts.settings.paired_by = "namespace" if ts.settings.info_topic else ""
        intr: dict[str, dict] = {}  # calibration topic -> intrinsics ({"uncalibrated": True} for an all-zero K)
        logged: dict[int, np.ndarray] = {}
        joint_state_msgs = 0
        bar = tqdm(total=sum(sc.counts.get(t, 0) for t in images) or None, desc=path.name, unit="frame", leave=False)
        wanted = set(images) | set(info_topics) | set(action_topics) | set(joint_topics)
        for m in iter_messages(path, topics=wanted, scan_result=sc):
            ok = m.msg is not None and not isinstance(m.msg, Exception)
            if m.kind == "camera_info" and ok:
                intr[m.topic] = camera_info(m.msg) or intr.get(m.topic) or {"uncalibrated": True}
            elif m.kind == "joint_state":
                joint_state_msgs += 1
                if ok:
                    self.joints.add(m.topic, stamp_ns(m.msg) or m.log_time, m.msg)
            elif m.kind == "action" and ok and getattr(m.msg, "data", None) is not None:
                logged[m.log_time] = np.asarray(list(m.msg.data), np.float32)
            ts = states.get(m.topic)
            if ts is None or (self.cfg.max_frames and ts.acc.frames + len(ts.pending) >= self.cfg.max_frames):
                continue
            if writer is not None and self.cfg.copy_camera:
                writer.copy(path, m)
            bar.update(1)
            if not ok:
                enc = getattr(m.channel, "message_encoding", "?")
                ts.acc.fail(m.msg if isinstance(m.msg, Exception) else
                            LookupError(f"no decoder for {enc!r} messages of schema {m.schema!r}"))
                continue
            if len(ts.pending) >= self.cfg.batch or ts.pending_bytes >= self.cfg.batch_mb * 2**20:
                # a full batch runs when the next frame comes, not as its last one does: the messages logged just
                # after that frame (its JointState) are read by then
                self._emit(writer, ts, self.flush(ts))
            ts.pending.append((m, self._calibration(ts.settings, m.msg, intr, info_topics), stamp_ns(m.msg) or m.log_time))
            ts.pending_bytes += 2 * len(m.raw)  # the message as read and as decoded
        for ts in states.values():
            self._emit(writer, ts, self.flush(ts))
        bar.close()
        self._count_skipped(sc, states)
        report = dict(file=str(path), truncated=sc.truncated, truncation=sc.error,
                      skipped=[{k: v for k, v in d.items() if k != "by_channel"} for d in sc.skipped],
                      topics_found=dict(sorted(sc.topics.items())), topics=[])
        for ts in states.values():
            info = intr.get(ts.settings.info_topic) if ts.settings.info_topic else None
            report["topics"].append(self.topic_report(ts, info, logged, joint_state_msgs, out_dir, path))
        _flag_mount(report["topics"], self.meta.get("camera_mount"))
        return report

    @staticmethod
    def _calibration(st: TopicSettings, msg, intr: dict, info_topics: list) -> Optional[dict]:
        """The intrinsics for this frame: its namespace's calibration, else paired by frame_id or as the only one."""
        if st.paired_by != "namespace":
            t, how = pair_calibration(frame_id(msg), {k: v for k, v in intr.items() if "fx" in v}, info_topics)
            if t is not None:
                st.info_topic, st.paired_by = t, how
        info = intr.get(st.info_topic) if st.info_topic else None
        if info is not None and info.get("uncalibrated"):
            return None
        return info

    @staticmethod
    def _count_skipped(sc, states: dict) -> None:
        """The messages of damaged chunks (bad compression, failed CRC) count as failed frames of their topic."""
        for d in sc.skipped:
            for cid, n in (d.get("by_channel") or {}).items():
                ts = states.get(sc.channel_topics.get(cid))
                if ts is not None and n:
                    ts.acc.failed_frames += n
                    why = f"damaged chunk ({d['reason'].split(':')[0]})"
                    ts.acc.reasons[why] = ts.acc.reasons.get(why, 0) + n
                    if len(ts.acc.errors) < 5:
                        ts.acc.errors.append(f"{n} messages in a damaged chunk at bytes {d['start']}-{d['end']} "
                                             f"({d['reason']})")

    def _emit(self, writer, ts: TopicState, rows: list) -> None:
        for lt, t, a, ood in rows:
            self.csv_rows.append([ts.topic, t, *[f"{x:.6g}" for x in a]])
            if writer is not None:
                writer.write_action(ts.topic, lt, t, a, ood)

    # ------------------------------------------------------------------ metrics and figures
    def topic_report(self, ts: TopicState, intr, logged, joint_state_msgs, out_dir: Path, path: Path) -> dict:
        from s2r.gap import action_gap, feature_gap
        from s2r.gap.calibration import predicted_success

        st, acc = ts.settings, ts.acc
        calibration = _calibration_note(st, intr)
        intr = intr if intr and "fx" in intr else None
        rep = dict(topic=st.topic, schema=st.schema, encoding=st.encoding, frames=acc.frames,
                   failed_frames=acc.failed_frames, kind=st.frame_kind or ("unsupported" if acc.unsupported else ""),
                   camera_info=st.info_topic if intr else None, calibration=calibration,
                   crop=st.plan.as_dict() if st.plan else None,
                   errors=acc.errors)
        if acc.unsupported and acc.frames == 0:
            return {**rep, "error": acc.unsupported}
        if st.frame_kind == "depth":
            med = [d[0] for d in acc.depth]
            rep["depth"] = dict(median_m=_finite(np.nanmedian(med)) if med else None,
                                valid_fraction=float(np.mean([d[1] for d in acc.depth])) if acc.depth else None,
                                note="depth stream: the policy takes RGB, so depth is reported, not evaluated")
            rep["camera_mount"] = self._mount(acc)
            return rep
        rep["failure_reasons"] = acc.reasons or None
        rep["state"] = self._state_note(acc)
        if acc.frames == 0:
            top = sorted(acc.reasons.items(), key=lambda kv: -kv[1])[:2]
            why = "; ".join(f"{n} x {r}" for r, n in top) if top else "the topic has no messages"
            return {**rep, "error": f"no frame could be decoded ({why})"}
        F, A = np.concatenate(acc.feats), np.concatenate(acc.actions)
        ood = self.ood(F)
        names = self.meta["action"]["layout"]
        gap = feature_gap(F, self.ref)
        gap["color"] = acc.color.gap_to(self.ref)
        gap["actions"] = action_gap(A / self.scale, self.ref["action_sample"], names)
        gap["ood"] = dict(mean=float(ood.mean()), max=float(ood.max()), fraction_over_1=float((ood > 1).mean()))
        V = np.concatenate(acc.tta_actions) if acc.tta_actions else None  # [frames, views, action], as A
        # the action logged with each frame, once for the open-loop scores and the virtual loop
        rows = _logged_rows(logged, acc.times[-len(A):], A.shape[1]) if logged else None
        gap["open_loop_error"] = self._open_loop(acc, A, V, rows, len(logged), joint_state_msgs, names)
        if acc.kept and rows is not None:
            kept = self._kept(acc, rows[0])
            if self.cfg.virtual_loop:
                gap["virtual_loop"] = self._virtual_loop(kept, acc.frames)
            if self.cfg.reaim:
                gap["reaim"] = self._reaim(kept, acc.frames)
        if V is not None:
            from s2r.gap.metrics import tta_frame_stats, tta_summary

            gap["tta"] = tta_summary(*tta_frame_stats(A, V))
        rep.update(gap=gap, action_mean=A.mean(0).tolist(), prediction=predicted_success(self.p.calibration, gap),
                   object=object_report(self.joints.grasp(), self.meta))
        _caution_object(rep)
        _refuse_camera(rep)
        if self.cfg.figures:
            rep["figures"] = self.figures(ts, F, A / self.scale, ood, out_dir, path)
        return rep

    def _state_note(self, acc: TopicAccumulators):
        """Where the policy's state came from, per topic: the log's JointState (time-synced) or the sim's mean."""
        lags = np.asarray(acc.state_lags)
        synced = lags[lags >= 0]
        if not len(synced):
            why = (f"JointState names {self.joints.unmatched[:9]} match no Gen3 joint" if self.joints.unmatched
                   else "no JointState in the log")
            return f"unknown, sim mean used ({why})"
        return dict(source=self.joints.topic, frames=int(len(synced)), frames_without=int((lags < 0).sum()),
                    max_lag_ms=float(synced.max()) / 1e6,
                    note="arm joints by name (contract.JOINT_ALIASES), tcp pose by contract.tcp_pose")

    def _open_loop(self, acc: TopicAccumulators, A: np.ndarray, V, rows, n_logged: int, joint_state_msgs: int,
                   names) -> dict:
        """The open-loop scores against the logged actions (``rows``: _logged_rows of the frames; None without any)."""
        if rows is None:
            note = (f"{joint_state_msgs} JointState messages but no logged action topic; open-loop action error "
                    "needs the commanded actions") if joint_state_msgs else "no logged action topic"
            return dict(note=note)
        L, near = rows
        if not near.any():
            return dict(note=f"{n_logged} logged actions, none within 50 ms of a frame")
        from s2r.gap.metrics import CLOSING_SLACK_M, MISS_TOLERANCE_M, REL_TOLERANCE, open_loop_agreement

        quat = np.asarray(acc.tcp_quat[-len(A):], np.float64)[near]
        ole = open_loop_agreement(A[near], L[near], self.scale, tcp_quat=quat, views=None if V is None else V[near])
        return {**ole, "per_dim": dict(zip(names, ole["per_dim"].tolist())), "frames": int(near.sum()),
                "note": "|policy - logged action| / action scale (normalized units: the range is 2); a miss: tcp "
                        f"target off by > {MISS_TOLERANCE_M * 100:g} cm or the gripper decision differs; slide_*: "
                        "the frames whose logged command keeps the gripper open and the next one closes it; "
                        "late_miss_fraction: the misses from the slide on (slide, close, lift); early_miss_fraction: "
                        "the misses before it (the approach); rel_miss_fraction: "
                        f"the tolerance grown by {REL_TOLERANCE:g} of the commanded move; pad_*: the same on the "
                        f"gripper's axes ({MISS_TOLERANCE_M * 100:g} cm across the pads and in height, "
                        f"{CLOSING_SLACK_M * 100:.2g} cm along the closing axis), on the frames with joint states; "
                        "premature_close_fraction: the frames the log keeps the gripper open on, the slide's "
                        "excepted, where the policy closes it (tta_: or a perturbed copy does)"}

    def _kept(self, acc: TopicAccumulators, logged_rows: np.ndarray) -> tuple:
        """The frames kept, the states fed with them, their stamps, and the action logged with each (NaN where none,
        or where the frame had no joint state: its state was the sim mean's, not a pose): the virtual loop's and
        the re-aim's input, concatenated once."""
        imgs, states, lags = (np.concatenate(x) for x in zip(*acc.kept))
        L = logged_rows[:len(imgs)].copy()
        L[lags < 0] = np.nan
        return imgs, states, np.asarray(acc.times[:len(imgs)], np.int64), L

    def _act(self, im: np.ndarray, st: np.ndarray) -> np.ndarray:
        with torch.no_grad(), torch.jit.optimized_execution(False):
            return self.p.module.features_and_action(torch.from_numpy(im), torch.from_numpy(st))[1].numpy()

    def _virtual_loop(self, kept: tuple, frames: int) -> dict:
        """The log's episodes re-driven by the policy (s2r.gap.virtual_loop) on the frames kept (_kept), each at the
        state it was given; an episode with a frame the log's joint states do not reach is left out."""
        from s2r.gap.virtual_loop import virtual_loop

        imgs, states, times, L = kept
        out = virtual_loop(self._act, imgs, states, L, times)
        if len(imgs) < frames:
            out["note"] = f"re-driven on the first {len(imgs)} of {frames} frames (VIRTUAL_LOOP_MAX_FRAMES)"
        return out

    def _mount(self, acc: TopicAccumulators) -> dict:
        """The camera's mount read from the depth frames that have a joint state (s2r.deploy.mount); the dice of
        each grasp the fingers' joint states show gives the move across the view."""
        from s2r.gap.virtual_loop import EPISODE_GAP_NS

        from .mount import dice_sightings, mount_error, spread

        if not acc.mount:
            return mount_error([]) | dict(note="no CameraInfo for the depth stream: the mount cannot be read")
        states, lags = self.joints.states([t for t, _, _ in acc.mount], self.state.numpy())
        keep = np.flatnonzero(np.asarray(lags) >= 0)
        i = contract.STATE.index("tcp_pose.x")
        frames = [(acc.mount[k][1], acc.mount[k][2], states[k, i:i + 7]) for k in keep]
        times = np.array([acc.mount[k][0] for k in keep], np.int64)
        seen = dice_sightings(times, states[keep], EPISODE_GAP_NS) if len(keep) else None
        out = mount_error(frames, seen)
        if out["tilt_rad"] is not None:
            out["uncertainty"] = spread(frames, seen or [], times, EPISODE_GAP_NS)
        return out

    def _reaim(self, kept: tuple, frames: int) -> dict:
        """The frames kept (_kept), re-aimed (s2r.gap.reaim), each at the state it was given; frames without a joint
        state are left out. The criterion's approach share is the bundle's calibrated phase mix where it has one."""
        from s2r.gap.calibration import mix_share
        from s2r.gap.reaim import camera_off, reaim

        imgs, states, times, L = kept
        out = reaim(lambda im: self._act(im, states), imgs, states, L, times, self.scale, mix_share(self.p.calibration))
        out["camera_off_px"] = camera_off(out, imgs.shape[2])
        if len(imgs) < frames:
            out["note"] = f"re-aimed on the first {len(imgs)} of {frames} frames (VIRTUAL_LOOP_MAX_FRAMES)"
        return out

    def figures(self, ts: TopicState, F, A, ood, out_dir: Path, path: Path) -> dict:
        from .figures import actions_figure, cam_figure, frames_figure, ood_figure

        acc, topic = ts.acc, ts.topic
        base = out_dir / f"{_safe(path.stem)}__{_safe(topic)}"
        t = np.asarray(acc.times[-len(ood):], np.float64)
        t = (t - t[0]) / 1e9
        figs = dict(
            frames=frames_figure(acc.samples, ts.settings.plan, self.ref["frames"], Path(f"{base}__frames.png"), topic),
            cam=cam_figure(self.p.module, [s[1] for s in acc.samples[:6]], self.state, self.ref["priv_mean"],
                           Path(f"{base}__cam.png"), topic),
            ood=ood_figure(t, ood, Path(f"{base}__ood.png"), topic),
            actions=actions_figure(t, A, self.ref["action_sample"], self.meta["action"]["layout"],
                                   Path(f"{base}__actions.png"), topic))
        return {k: Path(v).name for k, v in figs.items()}


def _mount_frame(t: int, depth: np.ndarray, intr: dict) -> tuple:
    """A depth frame for the mount's reading: every s-th pixel so that it is at most 128 wide, and K at that size
    (the decoded frame may already be reduced from the CameraInfo's size)."""
    img = depth[..., 0] if depth.ndim == 3 else depth
    s = max(1, -(-img.shape[1] // 128))
    k = img.shape[1] / (intr.get("width") or img.shape[1]) / s  # CameraInfo pixels -> kept pixels
    K = np.array([[intr["fx"] * k, 0, intr["cx"] * k], [0, intr["fy"] * k, intr["cy"] * k], [0, 0, 1]])
    return t, np.ascontiguousarray(img[::s, ::s], np.float32), K


def _logged_rows(logged: dict, times, width: int) -> tuple[np.ndarray, np.ndarray]:
    """The action logged with each frame (within 50 ms; an episode's last frame has none): ([frames, width], NaN
    where none; whether one was)."""
    keys = np.array(sorted(logged))
    t = np.asarray(times, np.int64)
    idx = np.clip(np.searchsorted(keys, t), 0, len(keys) - 1)
    near = np.abs(keys[idx] - t) <= 50_000_000
    rows = np.full((len(t), width), np.nan)
    if near.any():
        rows[near] = np.stack([logged[int(keys[i])] for i in idx[near]])[:, :width]
    return rows, near


def _caution_object(rep: dict) -> None:
    """A prediction for a log whose gripper held an object outside the training dice says so: the open-loop misses
    are counted with the training dice's tolerance, which a smaller object does not leave (docs/decisions.md,
    2026-12-23)."""
    pred, obj = rep["prediction"], rep["object"]
    if not obj.get("outside_training") or pred.get("predicted_success") is None:
        return
    lo, hi = obj["trained_edge_m"]
    why = (f"the log's gripper held an object of about {obj['edge_m'] * 1000:.0f} mm, outside the "
           f"{lo * 1000:g}-{hi * 1000:g} mm dice this policy was trained on: the misses are counted with the training "
           "dice's tolerance, so trust the level less (a smaller object needs more precision than they ask)")
    _add(pred, "caution", why)


def _add(pred: dict, key: str, why: str) -> None:
    """``why`` appended to a prediction's caution or note (after what it already says)."""
    pred[key] = f"{pred[key]}; {why}" if pred.get(key) else why


def _flag_mount(topics: list[dict], trained: dict | None) -> None:
    """A depth topic's mount reading set beside the offsets the bundle was trained on (policy.json's
    ``camera_mount``; a bundle exported before it has none); where it lies outside them, every prediction of the
    file's colour topics carries a caution that points to the matched camera: the offline scores misjudge such a
    camera (checks AA-AC), the matched camera predicted it within 10 points on 22 of 24 single mounts (AF, AG) and on
    the flagged looks of Table AH (docs/decisions.md, 2026-12-24)."""
    from .mount import outside_training, reading, training_bounds

    off = []
    for t in topics:
        m = t.get("camera_mount") or {}
        read = reading(m)
        if read is None or trained is None:
            continue
        m["outside_training"] = outside_training(read, training_bounds(trained))
        off += m["outside_training"]
    if not off:
        return
    why = (f"the depth reads the camera's mount outside the offsets this policy was trained on "
           f"({', '.join(sorted(set(off)))}), where the offline scores misjudge the closed loop: run the `s2r eval "
           "--camera-mount` command this report gives (the matched camera) for this policy's success so mounted")
    for t in topics:
        pred = t.get("prediction")
        if pred is not None:
            _add(pred, "caution", why)


def _refuse_camera(rep: dict) -> None:
    """A log whose frames read as a camera off its calibration (the re-aim's ``camera_off_px``) gets no predicted
    success, as a gap outside the calibrated range gets none: on eight such looks every score tried here, and the
    simulator run on frames moved by the re-aim's offset, missed the closed loop by up to 36 points either way
    (checks AA-AC, docs/decisions.md, 2026-12-24). The value the calibration gives stays under ``unvalidated``."""
    r = rep["gap"].get("reaim") or {}
    if not r.get("camera_off_px"):
        return
    pred, (du, dv) = rep["prediction"], r["shift_px"]
    why = (f"the frames read as a camera about {r['camera_off_px']} px (at 64 wide) off its calibration (the re-aim "
           f"moves them {du:+d}, {dv:+d} px), where no score here predicts the closed loop (it tolerates such an "
           "offset by its direction): check the camera's hand-eye calibration and log again, or log the aligned "
           "depth too and run the `s2r eval --camera-mount` command the report then gives (a matched camera in "
           "simulation; how well it predicts: README, \"Will my policy transfer?\")")
    if pred.get("predicted_success") is not None:
        rep["prediction"] = dict(predicted_success=None, note=why, unvalidated=pred)
    else:
        _add(pred, "note", why)


def _calibration_note(st: TopicSettings, intr: Optional[dict]) -> str:
    """Which calibration the topic used and how it was paired, or why it has none."""
    if intr is None:
        return ("no CameraInfo / CameraCalibration in its namespace, with its frame_id, or alone in the log"
                if st.info_topic is None else
                f"{st.info_topic} was never received")
    if "fx" not in intr:
        return f"{st.info_topic} is uncalibrated (K all zero): field of view unknown"
    note = f"{st.info_topic} (paired by {st.paired_by})"
    if st.plan is not None and st.plan.mismatch:
        note += f"; {st.plan.mismatch}"
    return note


def _finite(x) -> Optional[float]:
    x = float(x)
    return x if np.isfinite(x) else None


class OutputLog:
    """replay.mcap: the evaluated camera messages, copied as they were (their own schema and channel, keyed by
    source file and id, so same-named schemas of two logs stay apart), beside the policy's actions (JSON)."""

    def __init__(self, path: Path):
        from mcap.writer import Writer

        self.path = path
        self.tmp = path.with_name("." + path.name + ".tmp")
        self.f = open(self.tmp, "wb")
        self.w = Writer(self.f)
        self.w.start(profile="", library="s2r replay")
        self.action_schema = self.w.register_schema(name="s2r.PolicyAction", encoding="jsonschema", data=json.dumps({
            "type": "object", "properties": {"camera_topic": {"type": "string"}, "stamp_ns": {"type": "integer"},
                                             "action": {"type": "array", "items": {"type": "number"}}}}).encode())
        self.ood_schema = self.w.register_schema(name="s2r.OODScore", encoding="jsonschema", data=json.dumps({
            "type": "object", "properties": {"camera_topic": {"type": "string"}, "stamp_ns": {"type": "integer"},
                                             "ood": {"type": "number"}}}).encode())
        self.action_channel: dict = {}
        self.ood_channel: dict = {}
        self.cameras: dict = {}
        """camera topic -> (its action topic, its OOD topic): what the Foxglove layout shows"""
        self.schemas: dict = {}
        self.channels: dict = {}

    def copy(self, src: Path, m) -> None:
        """Copy a message with its channel and schema as the source log holds them (no second read)."""
        key = (str(src), m.channel_id)
        if key not in self.channels:
            sid = 0
            if m.schema_record is not None:
                skey = (str(src), m.schema_record.id)
                if skey not in self.schemas:
                    sc = m.schema_record
                    self.schemas[skey] = self.w.register_schema(name=sc.name, encoding=sc.encoding, data=sc.data)
                sid = self.schemas[skey]
            ch = m.channel
            self.channels[key] = self.w.register_channel(topic=ch.topic, message_encoding=ch.message_encoding,
                                                         schema_id=sid, metadata=dict(ch.metadata or {}))
        self.w.add_message(channel_id=self.channels[key], log_time=m.log_time, publish_time=m.log_time, data=m.raw)

    def write_action(self, camera_topic: str, log_time: int, stamp: int, action, ood: float) -> None:
        """The policy's action on one frame (/s2r/policy_action) and the frame's OOD score (/s2r/ood_score); a
        second camera's get their own channels, suffixed with its topic."""
        if camera_topic not in self.action_channel:
            suffix = "" if not self.action_channel else "/" + _safe(camera_topic)
            self.action_channel[camera_topic] = self.w.register_channel(
                topic=ACTION_TOPIC + suffix, message_encoding="json", schema_id=self.action_schema)
            self.ood_channel[camera_topic] = self.w.register_channel(
                topic=OOD_TOPIC + suffix, message_encoding="json", schema_id=self.ood_schema)
            self.cameras[camera_topic] = (ACTION_TOPIC + suffix, OOD_TOPIC + suffix)
        head = {"camera_topic": camera_topic, "stamp_ns": int(stamp)}
        for ch, body in ((self.action_channel, {"action": [float(x) for x in action]}),
                         (self.ood_channel, {"ood": float(ood)})):
            self.w.add_message(channel_id=ch[camera_topic], log_time=int(log_time), publish_time=int(log_time),
                               data=json.dumps({**head, **body}).encode())

    def close(self, keep: bool = True) -> None:
        """Finish the file and move it into place, or (a refused run) remove it."""
        import os

        self.w.finish()
        self.f.close()
        if keep:
            os.replace(self.tmp, self.path)
        else:
            self.tmp.unlink(missing_ok=True)
