"""``s2r record``: the simulated wrist camera as a ROS 2 MCAP, in the format a real robot logs.

Topics: ``/hand_camera/color/image_raw/compressed`` (sensor_msgs/msg/CompressedImage, JPEG),
``/hand_camera/color/camera_info`` (sensor_msgs/msg/CameraInfo), ``/joint_states`` (sensor_msgs/msg/JointState)
and ``/s2r/action`` (std_msgs/msg/Float64MultiArray: the action taken, controller units); with ``--depth``, the
depth registered to the colour camera as an RGB-D camera's driver publishes it
(``/hand_camera/aligned_depth_to_color/image_raw``, sensor_msgs/msg/Image 16UC1 in millimetres, with its
CameraInfo). Episodes are driven by the scripted expert, or by an exported bundle with ``--policy``.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Optional

import cv2
import numpy as np

from s2r import contract
from s2r.config import EnvConfig, EnvFlags
from s2r.io import atomic_write
from s2r.progress import tqdm

IMAGE_TOPIC = "/hand_camera/color/image_raw/compressed"
INFO_TOPIC = "/hand_camera/color/camera_info"
JPEG_FORMAT = "rgb8; jpeg compressed bgr8"
DEPTH_TOPIC = "/hand_camera/aligned_depth_to_color/image_raw"
DEPTH_INFO_TOPIC = "/hand_camera/aligned_depth_to_color/camera_info"


@dataclass
class RecordConfig:
    """Record simulated episodes as a ROS 2 MCAP log."""

    out: Path
    """the .mcap file to write"""
    episodes: int = 4
    seed: int = 0
    env: EnvFlags = field(default_factory=EnvConfig)
    """the env recorded in (its image_size is the policy's; the log's frames are rendered at log_size)"""
    policy: Optional[Path] = None
    """drive the episodes with this bundle (default: the scripted expert)"""
    log_size: int = 256
    """rendered size of the logged frames (a real camera logs more pixels than the policy takes)"""
    jpeg_quality: int = 90
    depth: bool = False
    """also log the wrist camera's depth, registered to the colour frames (16UC1, mm; DEPTH_TOPIC): the Gen3's
    camera is RGB-D. The colour frames are the same bytes with or without it"""
    compression: str = "zstd"
    torch_threads: int = 2
    """threads of the bundle's inference (with --policy)"""


def run(cfg: RecordConfig) -> dict:
    import torch

    from s2r.deploy import BundleError, load_policy
    from s2r.envs import make_env
    from s2r.errors import UserError
    from s2r.tasks import DiceExpert

    if cfg.episodes < 1:
        raise UserError(f"--episodes {cfg.episodes}: need at least one")
    policy = None
    torch.set_num_threads(cfg.torch_threads)
    if cfg.policy is not None:
        try:
            policy = load_policy(cfg.policy, with_reference=False)
        except BundleError as e:
            raise UserError(str(e)) from None
    env = make_env(replace(cfg.env, obs_mode="rgbd" if cfg.depth else "rgb", image_size=cfg.log_size))
    out, written = Path(cfg.out), {}
    # a temporary file of its own (mkstemp), renamed over OUT when whole: two `s2r transfer` runs sharing a folder
    # may record one domain's log at once, and each then writes the same bytes instead of both into one file
    atomic_write(out, lambda tmp: written.update(_write_episodes(tmp, env, DiceExpert(env), policy, cfg)))
    env.close()
    wins = written["successes"]
    return dict(out=str(out), episodes=cfg.episodes, frames=written["frames"], bytes=out.stat().st_size,
                driver="policy" if policy is not None else "expert", success_rate=sum(wins) / len(wins),
                successes=wins)


def _write_episodes(tmp: Path, env, expert, policy, cfg: RecordConfig) -> dict:
    """The episodes, expert- or policy-driven, as one MCAP at ``tmp``; returns the frames written and each
    episode's success (a policy-driven log's closed loop through the path the robot runs it by)."""
    from mcap_ros2.writer import Writer

    from s2r.deploy.ros2msgs import SCHEMAS

    u = env.unwrapped
    scale = contract.action_scale(cfg.env.control_mode, np.float64)
    rc = u.hand_camera.camera._render_cameras[0]
    frames, successes = 0, []
    t_ns = 1_700_000_000 * 1_000_000_000  # a fixed epoch: the same seed writes the same bytes
    period_ns = int(1e9 / u.control_freq)
    with open(tmp, "wb") as f:
        w = Writer(f, compression=cfg.compression)
        sch = {k: w.register_msgdef(k, v) for k, v in SCHEMAS.items()}
        bar = tqdm(range(cfg.episodes), desc="record", unit="ep")
        for ep in bar:
            obs, info = env.reset(seed=cfg.seed + ep)
            won = False
            K = rc.get_intrinsic_matrix()  # the episode's camera: its field of view is drawn at reset
            runner = None if policy is None else onboard(policy, K, cfg.log_size)
            for step in range(cfg.env.max_episode_steps + 1):
                rgb = obs["sensor_data"]["hand_camera"]["rgb"][0].cpu().numpy()
                jpg, q = write_observation(w, sch, t_ns, rgb, K, u.agent.robot, cfg)
                if cfg.depth:
                    write_depth(w, sch, t_ns, obs["sensor_data"]["hand_camera"]["depth"][0].cpu().numpy(), K, cfg)
                frames += 1
                if step == cfg.env.max_episode_steps:
                    break
                if runner is not None:
                    # through the path a robot runs the bundle by (s2r.deploy.Onboard: the replay's decoder,
                    # adapter and joint matching) on the JPEG as written: `s2r replay` of the log then reproduces it
                    a_ctrl = runner.step({"format": JPEG_FORMAT, "data": jpg}, contract.JOINTS, q).action
                    action = a_ctrl / scale
                else:
                    action = expert.act()[0].cpu().numpy()
                    a_ctrl = action * scale
                w.write_message("/s2r/action", sch["std_msgs/msg/Float64MultiArray"], {
                    "layout": {"dim": [{"label": "action", "size": len(a_ctrl), "stride": len(a_ctrl)}],
                               "data_offset": 0}, "data": [float(x) for x in a_ctrl]},
                    log_time=t_ns, publish_time=t_ns)
                obs, _, term, trunc, info = env.step(action.astype(np.float32))
                won = won or bool(info["success"].any())
                t_ns += period_ns
                if bool(term.any() or trunc.any()):
                    break
            successes.append(int(won))
            t_ns += 10 * period_ns  # a gap between episodes
        w.finish()
    return dict(frames=frames, successes=successes)


def write_observation(w, sch: dict, t_ns: int, rgb, K, robot, cfg: RecordConfig) -> tuple[bytes, np.ndarray]:
    """One frame of the log: CameraInfo, the JPEG CompressedImage and the JointState, all stamped t_ns. Returns
    the JPEG and the joint angles as logged."""
    from s2r.deploy.ros2msgs import header

    h = header(t_ns, contract.CAMERA_FRAME)
    w.write_message(INFO_TOPIC, sch["sensor_msgs/msg/CameraInfo"], camera_info(h, K, cfg.log_size),
                    log_time=t_ns, publish_time=t_ns)
    ok, jpg = cv2.imencode(".jpg", rgb[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, cfg.jpeg_quality])
    jpg = jpg.tobytes()
    w.write_message(IMAGE_TOPIC, sch["sensor_msgs/msg/CompressedImage"],
                    {"header": h, "format": JPEG_FORMAT, "data": jpg}, log_time=t_ns, publish_time=t_ns)
    q = robot.get_qpos()[0].cpu().numpy().astype(float)
    w.write_message("/joint_states", sch["sensor_msgs/msg/JointState"], {
        "header": header(t_ns, "base_link"), "name": contract.JOINTS, "position": q.tolist(),
        "velocity": robot.get_qvel()[0].cpu().numpy().astype(float).tolist(), "effort": []},
        log_time=t_ns, publish_time=t_ns)
    return jpg, q


def camera_info(h: dict, K: np.ndarray, size: int) -> dict:
    """A CameraInfo of an undistorted ``size`` x ``size`` camera with intrinsics K."""
    return {"header": h, "height": size, "width": size, "distortion_model": "plumb_bob",
            "d": [0.0] * 5, "k": K.reshape(-1).tolist(), "r": np.eye(3).reshape(-1).tolist(),
            "p": np.hstack([K, np.zeros((3, 1))]).reshape(-1).tolist(), "binning_x": 0, "binning_y": 0,
            "roi": {"x_offset": 0, "y_offset": 0, "height": 0, "width": 0, "do_rectify": False}}


def write_depth(w, sch: dict, t_ns: int, depth, K, cfg: RecordConfig) -> None:
    """The frame's depth (``depth`` [H, W, 1] millimetres) as a 16UC1 Image in the colour camera's frame, and its
    CameraInfo (the colour camera's: the depth is registered to it), stamped t_ns."""
    from s2r.deploy.ros2msgs import header

    mm = np.clip(np.asarray(depth)[..., 0], 0, 65535).astype("<u2")
    h = header(t_ns, contract.CAMERA_FRAME)
    w.write_message(DEPTH_INFO_TOPIC, sch["sensor_msgs/msg/CameraInfo"], camera_info(h, K, cfg.log_size),
                    log_time=t_ns, publish_time=t_ns)
    w.write_message(DEPTH_TOPIC, sch["sensor_msgs/msg/Image"], {
        "header": h, "height": mm.shape[0], "width": mm.shape[1], "encoding": "16UC1", "is_bigendian": 0,
        "step": 2 * mm.shape[1], "data": mm.tobytes()}, log_time=t_ns, publish_time=t_ns)


def onboard(policy, K: np.ndarray, size: int):
    """The bundle as a robot runs it (s2r.deploy.Onboard), with the intrinsics the log's CameraInfo carries."""
    from s2r.deploy import Onboard

    return Onboard(policy, dict(fx=float(K[0, 0]), fy=float(K[1, 1]), cx=float(K[0, 2]), cy=float(K[1, 2]),
                                width=size, height=size))

