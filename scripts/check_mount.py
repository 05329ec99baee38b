"""How well `s2r replay` reads the wrist camera's mount from a depth log (s2r.deploy.mount), episode by episode.

For each domain, `s2r record --depth` logs N expert episodes, and each episode's depth frames, with their joint
states and CameraInfo as the log holds them, are read by s2r.deploy.mount.mount_error, the move across the view from
the episode's grasp (dice_sightings). The readings' mean and spread are set beside the domain's camera ranges: a
domain samples each episode's offsets uniformly in its ranges, so the mean should sit at their centre and the
spread at a uniform's (width / sqrt(12)); each episode's error against the offsets its seed drew (the env's
``randomizer.last``) is kept too.

    python scripts/check_mount.py --domains full nudged_camera PATH.yaml ... --out DIR [--episodes 10] \
        [--results results/mount_<date>.json]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from s2r.io import write_json  # noqa: E402


def read_log(path: Path) -> list[tuple[list, list]]:
    """The log's depth frames as mount_error takes them, (depth m, K, tcp pose), with their dice sightings, grouped
    by episode (a gap of more than two frame periods between stamps)."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    from s2r import contract
    from s2r.record import DEPTH_INFO_TOPIC, DEPTH_TOPIC

    depth, info, joints = {}, {}, {}
    with open(path, "rb") as f:
        for _, ch, m, msg in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages(
                topics=[DEPTH_TOPIC, DEPTH_INFO_TOPIC, "/joint_states"]):
            if ch.topic == DEPTH_TOPIC:
                depth[m.log_time] = np.frombuffer(bytes(msg.data), "<u2").reshape(msg.height, msg.width) / 1000.0
            elif ch.topic == DEPTH_INFO_TOPIC:
                info[m.log_time] = np.array(msg.k).reshape(3, 3)
            else:
                joints[m.log_time] = np.array(msg.position)
    from s2r.deploy.mount import dice_sightings, episode_spans

    stamps = sorted(depth)
    period = min(np.diff(stamps)) if len(stamps) > 1 else 1
    out = []
    for a, b in episode_spans(np.array(stamps), 2 * period):
        ts = stamps[a:b]
        tcp = [np.asarray(contract.tcp_pose(joints[t][:len(contract.ARM_JOINTS)])) for t in ts]
        states = np.array([contract.state_vector(joints[t], p) for t, p in zip(ts, tcp)])
        out.append(([(depth[t], info[t], p) for t, p in zip(ts, tcp)],
                    dice_sightings(np.array(ts), states, 2 * period)))
    return out


def drawn(domain: str, seeds: range) -> np.ndarray:
    """The camera offsets each seed's episode drew: [N, 5] tilt x, tilt y, along, across x, across y."""
    from s2r.config import EnvConfig
    from s2r.envs import make_env

    env = make_env(EnvConfig(profile=domain))
    rows = []
    try:
        for s in seeds:
            env.reset(seed=s)
            c = env.unwrapped.randomizer.last[0].get("camera") or {}
            xyz, rpy = c.get("offset_xyz", [0.0] * 3), c.get("offset_rpy", [0.0] * 3)
            rows.append([rpy[0], rpy[1], xyz[2], xyz[0], xyz[1]])
    finally:
        env.close()
    return np.array(rows)


def check_domain(domain: str, out: Path, episodes: int, seed: int) -> dict:
    from s2r.deploy.mount import mount_error, reading

    log = out / f"{Path(domain).stem}.mcap"
    if not log.exists():
        subprocess.run([sys.executable, "-m", "s2r", "record", "--out", str(log), "--episodes", str(episodes),
                        "--seed", str(seed), "--log-size", "64", "--depth", "--profile", domain], check=True,
                       cwd=ROOT)
    reads = [mount_error(frames, sightings) for frames, sightings in read_log(log)]
    est = np.array([reading(r, np.nan) for r in reads if r["tilt_rad"] is not None])
    err = est - drawn(domain, range(seed, seed + len(reads)))[[r["tilt_rad"] is not None for r in reads]]
    mean, sd = np.nanmean(est, 0), np.nanstd(est, 0)
    return dict(domain=domain, episodes=len(reads), read=len(est),
                across_read=int(np.isfinite(est[:, 3]).sum()), mean=mean.tolist(), sd=sd.tolist(),
                error_mean=np.nanmean(err, 0).tolist(), error_sd=np.nanstd(err, 0).tolist(),
                per_episode=[[None if not np.isfinite(v) else round(float(v), 5) for v in row] for row in est],
                order=["tilt_x_rad", "tilt_y_rad", "along_view_m", "across_x_m", "across_y_m"])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--domains", nargs="+", required=True)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--episodes", type=int, default=10)
    ap.add_argument("--seed", type=int, default=4_000_000)
    ap.add_argument("--results", type=Path)
    a = ap.parse_args()
    a.out.mkdir(parents=True, exist_ok=True)
    rows = []
    for d in a.domains:
        rows.append(check_domain(d, a.out, a.episodes, a.seed))
        m, s, e = rows[-1]["mean"], rows[-1]["sd"], rows[-1]["error_mean"]
        print(f"{d}: tilt x {m[0]:+.4f} (sd {s[0]:.4f}), y {m[1]:+.4f} (sd {s[1]:.4f}) rad; along the view "
              f"{m[2] * 1000:+.1f} mm (sd {s[2] * 1000:.1f}); across {m[3] * 1000:+.1f} / {m[4] * 1000:+.1f} mm "
              f"(sd {s[3] * 1000:.1f} / {s[4] * 1000:.1f}; error against the draws {e[3] * 1000:+.1f} / "
              f"{e[4] * 1000:+.1f} mm); {rows[-1]['read']} of {rows[-1]['episodes']} episodes")
    if a.results:
        from provenance import git_commit

        write_json(a.results, dict(command="python scripts/check_mount.py " + " ".join(sys.argv[1:]),
                                   date=time.strftime("%Y-%m-%d"), commit=git_commit(), domains=rows))


if __name__ == "__main__":
    main()
