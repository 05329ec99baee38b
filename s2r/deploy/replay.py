"""``s2r replay``: MCAP camera logs -> the exported policy -> actions, features and the domain-gap report.

For each file and each image topic (or the one ``--topic`` picks): decode every frame, adapt it to the policy
camera (s2r.deploy.adapt), run the bundle (its own preprocessing inside), and compare against the bundle's
sim_reference.npz (s2r.gap). Writes report.json, report.md, PNG figures, actions.csv and replay.mcap (the camera
messages copied beside a new /s2r/policy_action channel, so Foxglove shows them together).
"""

from __future__ import annotations

import csv
import io
import json
import re
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

import numpy as np
import torch
from s2r.progress import tqdm

from s2r.io import write_json, write_text

from .adapt import CropPlan, adapt, plan_crop
from .bundle import BundleError, Policy, load_policy
from .decode import UnsupportedEncoding, compressed_size_hint, decode, stamp_ns
from .reader import LogError, camera_info, check_file, info_topic_for, iter_messages, scan

ACTION_TOPIC = "/s2r/policy_action"


@dataclass
class ReplayConfig:
    """Replay logged camera streams through an exported policy and measure the sim-to-real gap."""

    policy: Path
    """bundle folder from `s2r export`"""
    mcap: Path
    """an .mcap file, or a folder of them"""
    out: Path
    """report folder"""
    topic: Optional[str] = None
    """evaluate only this image topic (default: every image topic, each on its own)"""
    batch: int = 64
    copy_camera: bool = True
    """copy the camera messages into replay.mcap beside the action channel"""
    figures: bool = True
    max_frames: int = 0
    """stop each topic after this many frames (0: all)"""
    decode_threads: int = 2


@dataclass
class TopicState:
    topic: str
    schema: str
    kind: str
    encoding: str = ""
    frames: int = 0
    failed_frames: int = 0
    errors: list = field(default_factory=list)
    unsupported: Optional[str] = None
    plan: Optional[CropPlan] = None
    info_topic: Optional[str] = None
    times: list = field(default_factory=list)
    feats: list = field(default_factory=list)
    actions: list = field(default_factory=list)
    hist: np.ndarray = field(default_factory=lambda: np.zeros((3, 32), np.int64))
    csum: np.ndarray = field(default_factory=lambda: np.zeros(3))
    csq: np.ndarray = field(default_factory=lambda: np.zeros(3))
    npix: int = 0
    samples: list = field(default_factory=list)  # (original, adapted) for figures
    depth: list = field(default_factory=list)
    pending: list = field(default_factory=list)
    frame_kind: str = ""


def _safe(topic: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", topic.strip("/")) or "topic"


class Replayer:
    def __init__(self, policy: Policy, cfg: ReplayConfig):
        self.p, self.cfg = policy, cfg
        self.meta = policy.meta
        self.size = self.meta["observation"]["image"]["height"]
        self.state_dim = self.meta["observation"]["state"]["dim"]
        self.pool = ThreadPoolExecutor(cfg.decode_threads)
        self.ref = policy.reference
        if self.ref is None:
            raise BundleError(f"bundle {policy.path}: sim_reference.npz is missing; re-run `s2r export`")
        from s2r.gap import OODScorer

        self.ood = OODScorer(self.ref["feature_mean"], self.ref["feature_cov"], self.ref["feature_sample"])
        self.state = torch.as_tensor(self.ref["state_mean"], dtype=torch.float32)

    # ------------------------------------------------------------------ per frame
    def _decode_adapt(self, ts: TopicState, m, intr):
        try:
            if ts.plan is None or (intr is not None and ts.plan.note.startswith("no CameraInfo")):
                hint = compressed_size_hint(m.msg) if ts.kind == "compressed" else None
                if hint is None:
                    d0 = decode(ts.kind, m.msg, 1)
                    h, w = d0.image.shape[:2]
                else:
                    w, h = hint
                ts.plan = plan_crop(w, h, self.meta["observation"]["image"], intr)
            d = decode(ts.kind, m.msg, ts.plan.reduce)
            if d.kind == "depth":
                return d, None
            return d, adapt(d, ts.plan, self.size)
        except UnsupportedEncoding as e:
            return e, None
        except Exception as e:  # noqa: BLE001  (a corrupt frame is counted and skipped)
            return e, None

    def flush(self, ts: TopicState) -> list:
        """Decode and run the pending frames of a topic; returns (log_time, action) for the output log."""
        if not ts.pending:
            return []
        pend, ts.pending = ts.pending, []
        results = list(self.pool.map(lambda a: self._decode_adapt(ts, a[0], a[1]), [(m, i) for m, i, _ in pend]))
        imgs, times, out = [], [], []
        for (m, _, t), (d, img) in zip(pend, results):
            if isinstance(d, UnsupportedEncoding):
                ts.unsupported = str(d)
                ts.failed_frames += 1
                continue
            if isinstance(d, Exception):
                ts.failed_frames += 1
                if len(ts.errors) < 5:
                    ts.errors.append(f"{type(d).__name__}: {d}")
                continue
            ts.encoding = d.encoding
            ts.frame_kind = d.kind
            if d.kind == "depth":
                v = d.image[np.isfinite(d.image) & (d.image > 0)]
                ts.depth.append((float(np.median(v)) if v.size else float("nan"), float(v.size) / d.image.size))
                ts.frames += 1
                ts.times.append(t)
                continue
            imgs.append(img)
            times.append((t, m.log_time))
            if len(ts.samples) < 6 or (ts.frames % 97 == 0 and len(ts.samples) < 12):
                ts.samples.append((d.image if d.image.shape[2] == 3 else np.repeat(d.image, 3, 2), img, d.scale))
        if not imgs:
            return []
        batch = torch.from_numpy(np.stack(imgs))
        st = self.state.expand(len(imgs), -1)
        with torch.no_grad():
            feats = self.p.module.features(batch).numpy()
            acts = self.p.module(batch, st).numpy()
        ts.feats.append(feats)
        ts.actions.append(acts)
        for c in range(3):
            ch = batch[..., c].numpy()
            ts.hist[c] += np.bincount((ch.reshape(-1) // 8).astype(np.int64), minlength=32)
            ts.csum[c] += ch.sum() / 255.0
            ts.csq[c] += ((ch / 255.0) ** 2).sum()
        ts.npix += batch.shape[0] * batch.shape[1] * batch.shape[2]
        for (t, lt), a in zip(times, acts):
            ts.times.append(t)
            out.append((lt, t, a))
        ts.frames += len(imgs)
        return out

    # ------------------------------------------------------------------ per file
    def run_file(self, path: Path, out_dir: Path, writer) -> dict:
        sc = scan(path)
        images = {t: s for t, s in sc.topics.items() if _kind(s) in ("raw", "compressed")}
        if self.cfg.topic is not None:
            if self.cfg.topic not in sc.topics:
                raise LogError(f"{path}: no topic {self.cfg.topic!r}; image topics: {', '.join(images) or 'none'}")
            if self.cfg.topic not in images:
                raise LogError(f"{path}: topic {self.cfg.topic!r} is {sc.topics[self.cfg.topic]}, not an image; "
                               f"image topics: {', '.join(images) or 'none'}")
            images = {self.cfg.topic: images[self.cfg.topic]}
        if not images:
            listing = ", ".join(f"{t} ({s})" for t, s in sorted(sc.topics.items())) or "none"
            raise LogError(f"{path}: no camera stream (no Image/CompressedImage/RawImage topic); topics found: {listing}")
        info_topics = [t for t, s in sc.topics.items() if _kind(s) == "camera_info"]
        action_topics = [t for t, s in sc.topics.items() if _kind(s) == "action"]
        states = {t: TopicState(t, s, _kind(s), info_topic=info_topic_for(t, info_topics)) for t, s in images.items()}
        intr: dict[str, dict] = {}
        logged: dict[int, np.ndarray] = {}
        joint_state_msgs = 0
        total = sum(sc.counts.get(t, 0) for t in images) or None
        bar = tqdm(total=total, desc=path.name, unit="frame", leave=False)
        wanted = set(images) | set(info_topics) | set(action_topics)
        channel_ids = {}
        for m in iter_messages(path, topics=wanted, scan_result=sc):
            if m.kind == "camera_info" and m.msg is not None and not isinstance(m.msg, Exception):
                ci = camera_info(m.msg)
                if ci:
                    intr[m.topic] = ci
            elif m.kind == "joint_state":
                joint_state_msgs += 1
            elif m.kind == "action" and m.msg is not None and not isinstance(m.msg, Exception):
                data = getattr(m.msg, "data", None)
                if data is not None:
                    logged[m.log_time] = np.asarray(list(data), np.float32)
            ts = states.get(m.topic)
            if ts is None:
                continue
            if self.cfg.max_frames and ts.frames + len(ts.pending) >= self.cfg.max_frames:
                continue
            if writer is not None and self.cfg.copy_camera:
                if m.topic not in channel_ids:
                    channel_ids[m.topic] = writer.copy_channel(path, m)
                writer.write_raw(channel_ids[m.topic], m)
            if isinstance(m.msg, Exception) or m.msg is None:
                ts.failed_frames += 1
                if isinstance(m.msg, Exception) and len(ts.errors) < 5:
                    ts.errors.append(f"{type(m.msg).__name__}: {m.msg}")
                bar.update(1)
                continue
            t = stamp_ns(m.msg) or m.log_time
            ts.pending.append((m, intr.get(ts.info_topic) if ts.info_topic else None, t))
            if len(ts.pending) >= self.cfg.batch:
                self._emit(writer, ts, self.flush(ts))
                bar.update(self.cfg.batch)
        for ts in states.values():
            n = len(ts.pending)
            self._emit(writer, ts, self.flush(ts))
            bar.update(n)
        bar.close()
        report = dict(file=str(path), truncated=sc.truncated, truncation=sc.error,
                      topics_found=dict(sorted(sc.topics.items())), topics=[])
        for ts in states.values():
            report["topics"].append(self.topic_report(ts, intr.get(ts.info_topic) if ts.info_topic else None,
                                                      logged, joint_state_msgs, out_dir, path))
        return report

    def _emit(self, writer, ts: TopicState, rows: list) -> None:
        for lt, t, a in rows:
            self.csv_rows.append([ts.topic, t, *[f"{x:.6g}" for x in a]])
            if writer is not None:
                writer.write_action(ts.topic, lt, t, a)

    # ------------------------------------------------------------------ metrics and figures
    def topic_report(self, ts: TopicState, intr, logged, joint_state_msgs, out_dir: Path, path: Path) -> dict:
        from s2r.gap import action_gap, color_gap, feature_gap

        rep = dict(topic=ts.topic, schema=ts.schema, encoding=ts.encoding, frames=ts.frames,
                   failed_frames=ts.failed_frames, kind=ts.frame_kind or ("unsupported" if ts.unsupported else ""),
                   camera_info=ts.info_topic if intr else None, crop=ts.plan.as_dict() if ts.plan else None,
                   errors=ts.errors)
        if ts.unsupported and ts.frames == 0:
            rep["error"] = ts.unsupported
            return rep
        if ts.frame_kind == "depth":
            med = [d[0] for d in ts.depth]
            rep["depth"] = dict(median_m=float(np.nanmedian(med)) if med else None,
                                valid_fraction=float(np.mean([d[1] for d in ts.depth])) if ts.depth else None,
                                note="depth stream: the policy takes RGB, so depth is reported, not evaluated")
            return rep
        if ts.frames == 0:
            rep["error"] = "no frame could be decoded"
            return rep
        F = np.concatenate(ts.feats)
        A = np.concatenate(ts.actions)
        ood = self.ood(F)
        mean = ts.csum / max(ts.npix, 1)
        std = np.sqrt(np.maximum(ts.csq / max(ts.npix, 1) - mean ** 2, 0))
        gap = feature_gap(F, self.ref)
        gap["color"] = color_gap(ts.hist, self.ref["color_hist"], mean, std, self.ref["color_mean"], self.ref["color_std"])
        names = self.meta["action"]["layout"]
        scale = np.asarray(self.meta["action"]["scale_from_normalized"], np.float32)
        gap["actions"] = action_gap(A / scale, self.ref["action_sample"], names)
        gap["ood"] = dict(mean=float(ood.mean()), max=float(ood.max()), fraction_over_1=float((ood > 1).mean()))
        if logged:
            keys = np.array(sorted(logged))
            times = np.asarray(ts.times[-len(A):], np.int64)
            idx = np.clip(np.searchsorted(keys, times), 0, len(keys) - 1)
            L = np.stack([logged[int(keys[i])] for i in idx])[:, :A.shape[1]]
            err = np.abs(A / scale - L / scale).mean(0)
            gap["open_loop_error"] = dict(per_dim=dict(zip(names, err.tolist())), mean=float(err.mean()),
                                          note="|policy - logged action| / action scale")
        elif joint_state_msgs:
            gap["open_loop_error"] = dict(note=f"{joint_state_msgs} JointState messages but no logged action topic; "
                                               "open-loop action error needs the commanded actions")
        rep["gap"] = gap
        rep["action_mean"] = A.mean(0).tolist()
        if self.cfg.figures:
            rep["figures"] = self.figures(ts, F, A / scale, ood, out_dir, path)
        return rep

    def figures(self, ts: TopicState, F, A, ood, out_dir: Path, path: Path) -> dict:
        from .figures import actions_figure, cam_figure, frames_figure, ood_figure

        base = f"{_safe(path.stem)}__{_safe(ts.topic)}"
        figs = {}
        figs["frames"] = frames_figure(ts.samples, ts.plan, self.ref["frames"], out_dir / f"{base}__frames.png", ts.topic)
        figs["cam"] = cam_figure(self.p.module, [s[1] for s in ts.samples[:6]], self.state, self.ref["priv_mean"],
                                 out_dir / f"{base}__cam.png", ts.topic)
        t = np.asarray(ts.times[-len(ood):], np.float64)
        figs["ood"] = ood_figure((t - t[0]) / 1e9, ood, out_dir / f"{base}__ood.png", ts.topic)
        figs["actions"] = actions_figure((t - t[0]) / 1e9, A, self.ref["action_sample"], self.meta["action"]["layout"],
                                         out_dir / f"{base}__actions.png", ts.topic)
        return {k: Path(v).name for k, v in figs.items()}


def _kind(schema: str) -> str:
    from .reader import classify

    return classify(schema)


class OutputLog:
    """replay.mcap: the evaluated camera messages, copied as they were, beside the policy's actions (JSON)."""

    def __init__(self, path: Path):
        from mcap.writer import Writer

        self.path = path
        self.tmp = path.with_name("." + path.name + ".tmp")
        self.f = open(self.tmp, "wb")
        self.w = Writer(self.f)
        self.w.start(profile="", library="s2r replay")
        schema = self.w.register_schema(name="s2r.PolicyAction", encoding="jsonschema", data=json.dumps({
            "type": "object", "properties": {"camera_topic": {"type": "string"}, "stamp_ns": {"type": "integer"},
                                             "action": {"type": "array", "items": {"type": "number"}}}}).encode())
        self.action_channel = {}
        self.action_schema = schema
        self.schemas: dict = {}

    def copy_channel(self, src: Path, m) -> int:
        key = m.schema
        if key not in self.schemas:
            self.schemas[key] = self.w.register_schema(name=m.schema, encoding=self._schema_encoding(src, m),
                                                       data=self._schema_data(src, m))
        return self.w.register_channel(topic=m.topic, message_encoding=self._encoding(src, m),
                                       schema_id=self.schemas[key])

    def _summary(self, src: Path):
        if not hasattr(self, "_sums"):
            self._sums = {}
        if src not in self._sums:
            from mcap.reader import NonSeekingReader

            sch, chans = {}, {}
            with open(src, "rb") as f:
                try:
                    for schema, channel, _ in NonSeekingReader(f).iter_messages(log_time_order=False):
                        sch[channel.id] = schema
                        chans[channel.id] = channel
                        if len(chans) > 64:
                            break
                except Exception:  # noqa: BLE001
                    pass
            self._sums[src] = (sch, chans)
        return self._sums[src]

    def _schema_encoding(self, src, m) -> str:
        sch, _ = self._summary(src)
        s = sch.get(m.channel_id)
        return s.encoding if s else ""

    def _schema_data(self, src, m) -> bytes:
        sch, _ = self._summary(src)
        s = sch.get(m.channel_id)
        return s.data if s else b""

    def _encoding(self, src, m) -> str:
        _, ch = self._summary(src)
        c = ch.get(m.channel_id)
        return c.message_encoding if c else "cdr"

    def write_raw(self, channel_id: int, m) -> None:
        self.w.add_message(channel_id=channel_id, log_time=m.log_time, publish_time=m.log_time, data=m.raw)

    def write_action(self, camera_topic: str, log_time: int, stamp: int, action) -> None:
        if camera_topic not in self.action_channel:
            suffix = "" if not self.action_channel else "/" + _safe(camera_topic)
            self.action_channel[camera_topic] = self.w.register_channel(
                topic=ACTION_TOPIC + suffix, message_encoding="json", schema_id=self.action_schema)
        data = json.dumps({"camera_topic": camera_topic, "stamp_ns": int(stamp),
                           "action": [float(x) for x in action]}).encode()
        self.w.add_message(channel_id=self.action_channel[camera_topic], log_time=int(log_time),
                           publish_time=int(log_time), data=data)

    def close(self) -> None:
        import os

        self.w.finish()
        self.f.close()
        os.replace(self.tmp, self.path)


def run(cfg: ReplayConfig) -> dict:
    from s2r.errors import UserError

    torch.set_num_threads(2)
    try:
        policy = load_policy(cfg.policy)
        if policy.reference is None:
            raise BundleError(f"bundle {cfg.policy}: sim_reference.npz is missing; re-run `s2r export`")
    except BundleError as e:
        raise UserError(str(e)) from None
    src = Path(cfg.mcap)
    if src.is_dir():
        files = sorted(src.glob("*.mcap"))
        if not files:
            raise UserError(f"{src}: no .mcap files in this folder")
    elif src.exists():
        files = [src]
    else:
        raise UserError(f"{src}: no such file or folder")
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    rp = Replayer(policy, cfg)
    rp.csv_rows = []
    writer = OutputLog(out / "replay.mcap")
    t0 = time.time()
    files_out, errors = [], []
    try:
        for f in files:
            try:
                check_file(f)
                rep = rp.run_file(f, out, writer)
                files_out.append(rep)
                unsupported = [t for t in rep["topics"] if t.get("error") and t["frames"] == 0]
                if len(files) == 1 and rep["topics"] and len(unsupported) == len(rep["topics"]):
                    raise LogError(f"{f}: {unsupported[0]['topic']}: {unsupported[0]['error']}")
            except LogError as e:
                if len(files) == 1:
                    raise UserError(str(e)) from None
                errors.append(dict(file=str(f), error=str(e)))
    finally:
        writer.close()
        rp.pool.shutdown()
    frames = sum(t["frames"] for r in files_out for t in r["topics"])
    dt = time.time() - t0
    report = dict(policy=str(cfg.policy), policy_sha256=policy.meta["policy_sha256"], files=files_out, errors=errors,
                  frames=frames, seconds=dt, frames_per_s=frames / dt if dt > 0 else None,
                  action_layout=policy.meta["action"]["layout"])
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(["topic", "stamp_ns"] + policy.meta["action"]["layout"])
    w.writerows(rp.csv_rows)
    write_text(out / "actions.csv", buf.getvalue())
    write_json(out / "report.json", report)
    from .figures import markdown_report

    write_text(out / "report.md", markdown_report(report))
    if not files_out:
        raise UserError("; ".join(e["error"] for e in errors))
    return dict(report=str(out / "report.json"), frames=frames, frames_per_s=report["frames_per_s"],
                files=len(files_out), errors=len(errors))
