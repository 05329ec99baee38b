"""``s2r replay``: MCAP camera logs -> the exported policy -> actions, features and the domain-gap report.

For each file and each image topic (or the one ``--topic`` picks): decode every frame, adapt it to the policy
camera (s2r.deploy.adapt), run the bundle (its own preprocessing inside), and compare against the bundle's
sim_reference.npz (s2r.gap). Writes report.json, report.md, PNG figures, actions.csv and replay.mcap (the camera
messages copied beside a new /s2r/policy_action channel, so Foxglove shows them together).

The inputs are checked before torch is imported: a wrong path or an empty log is refused in about a second.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Optional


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
    """frames per policy batch, at most"""
    batch_mb: int = 64
    """... and at most this many MB of messages waiting for it (memory stays bounded whatever the frame size)"""
    copy_camera: bool = True
    """copy the camera messages into replay.mcap beside the action channel"""
    figures: bool = True
    tta: bool = True
    """ask the policy again on two perturbed copies of each frame (pixel noise, a dimmer exposure) and report how
    often its action moves (the gap's ``tta``: label-free, policy-sensitive); three times the inference"""
    virtual_loop: bool = True
    """where the log has commanded actions and joint states, re-drive its episodes with the policy on frames warped
    to where it would have gone (the gap's ``virtual_loop``: s2r.gap.virtual_loop); a few seconds a 600-frame log"""
    reaim: bool = True
    """where the log has commanded actions and joint states, ask the policy again on the frames moved as a whole by
    the offset that best explains its disagreement with them (the gap's ``reaim``: s2r.gap.reaim): a camera off its
    calibration, which the closed loop re-aims around; about 30 policy passes over the log"""
    max_frames: int = 0
    """stop each topic after this many frames (0: all)"""
    rerun: Optional[Path] = None
    """also write the replay as a Rerun recording (FILE.rrd; open with `rerun FILE.rrd`): real frames, the policy's
    input, Grad-CAM, the OOD score and the actions, on one timeline per topic (needs rerun-sdk)"""
    decode_threads: int = 2
    torch_threads: int = 2
    """threads of the policy's inference"""
    ray: Optional[str] = None
    """replay the logs on Ray (s2r/deploy/fleet.py): `local` (a cluster on this machine), `auto` (the running
    cluster, else a local one) or a cluster's HOST:PORT; one actor per CPU, the bundle loaded once per actor;
    the same report.json, plus fleet.json / fleet.png (needs `pip install 's2r[ray]'`)"""
    ray_cpus: int = 0
    """CPUs of a local Ray cluster (0: all)"""


def _inputs(cfg: ReplayConfig) -> list[Path]:
    """The logs to replay, and the bundle's files, checked without torch (fast refusals)."""
    from s2r.errors import UserError

    from .bundle import check_bundle_files
    from .reader import LogError, check_file

    if cfg.ray:
        from .fleet import check_ray

        check_ray()
        if cfg.rerun is not None:
            raise UserError("--rerun writes one recording in one process; drop --ray or --rerun")
    try:
        check_bundle_files(Path(cfg.policy))
    except ValueError as e:
        raise UserError(str(e)) from None
    src = Path(cfg.mcap)
    if src.is_dir():
        files = sorted(src.glob("*.mcap"))  # folders, FIFOs and dangling links among them are reported per entry
        if not files:
            raise UserError(f"{src}: no .mcap files in this folder")
    elif src.exists():
        files = [src]
        try:
            check_file(src)
        except LogError as e:
            raise UserError(str(e)) from None
    else:
        raise UserError(f"{src}: no such file or folder")
    return files


def run(cfg: ReplayConfig) -> dict:
    from s2r.errors import UserError

    files = _inputs(cfg)
    import torch

    from .bundle import BundleError, load_policy
    from .reader import LogError
    from .replayer import OutputLog, Replayer

    torch.set_num_threads(cfg.torch_threads)
    try:
        policy = load_policy(cfg.policy)
        rp = Replayer(policy, cfg)
    except BundleError as e:
        raise UserError(str(e)) from None
    out = Path(cfg.out)
    made = not out.exists()
    out.mkdir(parents=True, exist_ok=True)
    if cfg.ray:
        from .fleet import replay_on_ray

        rp.pool.shutdown()  # the actors decode; this process only writes the report
        files_out, errors, rows, cameras, dt = replay_on_ray(cfg, files)
        return _write_reports(cfg, policy, rows, out, files_out, errors, dt, cameras)
    writer = OutputLog(out / "replay.mcap")
    if cfg.rerun is not None:
        from .rerun_log import RerunLog

        rp.rerun = RerunLog(Path(cfg.rerun), policy.meta["action"]["layout"], rp.ref["frames"])
    t0 = time.time()
    files_out, errors = [], []
    try:
        for f in files:
            try:
                rep = rp.run_file(f, out, writer)  # scan() checks the file first
                files_out.append(rep)
                unsupported = [t for t in rep["topics"] if t.get("error") and t["frames"] == 0]
                if len(files) == 1 and rep["topics"] and len(unsupported) == len(rep["topics"]):
                    raise LogError(f"{f}: {unsupported[0]['topic']}: {unsupported[0]['error']}")
            except LogError as e:
                if len(files) == 1:
                    raise UserError(str(e)) from None
                errors.append(dict(file=str(f), error=str(e)))
    except BaseException:  # a refused run leaves nothing behind
        writer.close(keep=False)
        if rp.rerun is not None:
            rp.rerun.close(keep=False)
        rp.pool.shutdown()
        if made and not any(out.iterdir()):
            out.rmdir()
        raise
    writer.close(keep=bool(files_out))
    if rp.rerun is not None:
        rp.rerun.close(keep=bool(files_out))
    rp.pool.shutdown()
    return _write_reports(cfg, policy, rp.csv_rows, out, files_out, errors, time.time() - t0, writer.cameras)


def _write_reports(cfg: ReplayConfig, policy, csv_rows: list, out: Path, files_out: list, errors: list, dt: float,
                   cameras: dict) -> dict:
    import csv
    import io

    from s2r.errors import UserError
    from s2r.io import write_json, write_text

    from .figures import markdown_report
    from .foxglove import layout as foxglove_layout

    if not files_out:
        raise UserError("; ".join(e["error"] for e in errors))
    frames = sum(t["frames"] for r in files_out for t in r["topics"])
    report = dict(policy=str(cfg.policy), policy_sha256=policy.meta["policy_sha256"], files=files_out, errors=errors,
                  frames=frames, seconds=dt, frames_per_s=frames / dt if dt > 0 else None,
                  action_layout=policy.meta["action"]["layout"])
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(["topic", "stamp_ns"] + policy.meta["action"]["layout"])
    w.writerows(csv_rows)
    write_text(out / "actions.csv", buf.getvalue())
    write_json(out / "report.json", report)
    write_text(out / "report.md", markdown_report(report))
    if cfg.copy_camera and cameras:  # the layout for this replay.mcap's own topics
        write_json(out / "foxglove_layout.json", foxglove_layout(cameras, len(policy.meta["action"]["layout"])))
    if cfg.ray or len(files_out) + len(errors) > 1:  # many logs: one line each
        from .fleet import fleet_figure, fleet_summary

        fleet = fleet_summary(report)
        write_json(out / "fleet.json", fleet)
        if cfg.figures:
            fleet_figure(fleet, out / "fleet.png")
    return dict(report=str(out / "report.json"), frames=frames, frames_per_s=report["frames_per_s"],
                files=len(files_out), errors=len(errors))
