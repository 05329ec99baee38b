"""The contract between the simulator and the robot: what the policy sees, what it commands, and what that means.

numpy only, so it imports on a robot's computer. The Gen3 agent builds its controllers from these constants, the
task enforces the workspace limits, the expert, wrappers, trainer, export, record and replay read the layouts by
field name, and ``policy.json`` is generated from here (``policy_contract``). A test compares them with the live
controller.

Frames: positions in the robot's base frame (the base sits on the table, z up), metres; quaternions wxyz.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Field:
    name: str
    unit: str
    doc: str = ""


class Layout:
    """An ordered vector of named fields; groups (``qpos``, ``tcp_pose``...) are the prefixes before the dot."""

    def __init__(self, name: str, fields: list[Field]):
        self.name, self.fields = name, tuple(fields)
        self.names = [f.name for f in self.fields]

    def __len__(self) -> int:
        return len(self.fields)

    def index(self, name: str) -> int:
        return self.names.index(name)

    def slice(self, group: str) -> slice:
        """The contiguous fields of a group, e.g. ``PRIV.slice("tcp_to_dice")`` -> slice(7, 10)."""
        idx = [i for i, n in enumerate(self.names) if n == group or n.startswith(group + ".")]
        if not idx or idx != list(range(idx[0], idx[-1] + 1)):
            raise KeyError(f"{self.name}: no contiguous group {group!r}")
        return slice(idx[0], idx[-1] + 1)

    def units(self) -> list[str]:
        return [f.unit for f in self.fields]

    def as_json(self) -> dict:
        return {"dim": len(self), "layout": self.names, "units": self.units()}


# ---------------------------------------------------------------------------------------------- the robot
ARM_JOINTS = [f"joint_{i}" for i in range(1, 8)]
GRIPPER_JOINTS = ["left_finger_joint", "right_finger_joint"]
JOINTS = ARM_JOINTS + GRIPPER_JOINTS
# Names real Gen3 drivers publish for the same joints (ros2_kortex; Kinova's Kortex API's actuator ids)
JOINT_ALIASES = {
    **{f"joint_{i}": [f"gen3_joint_{i}", f"Actuator{i}", f"actuator_{i}"] for i in range(1, 8)},
    "left_finger_joint": ["robotiq_85_left_knuckle_joint", "finger_joint", "gen3_robotiq_85_left_knuckle_joint"],
    "right_finger_joint": ["robotiq_85_right_knuckle_joint", "gen3_robotiq_85_right_knuckle_joint"],
}

_POSE = ("x", "y", "z", "qw", "qx", "qy", "qz")


def _pose(group: str, doc: str) -> list[Field]:
    return [Field(f"{group}.{k}", "m" if k in "xyz" else "quaternion", doc) for k in _POSE]


STATE = Layout("state", [Field(f"qpos.{j}", "rad", "arm joint angle") for j in ARM_JOINTS]
               + [Field(f"qpos.{j}", "m", "finger joint (0 closed, 0.0425 open)") for j in GRIPPER_JOINTS]
               + _pose("tcp_pose", "tool centre point (between the finger pads) in the base frame"))
PRIV = Layout("privileged", _pose("dice_pose", "the dice in the base frame")
              + [Field(f"tcp_to_dice.{k}", "m", "dice centre minus tcp, base frame") for k in "xyz"]
              + [Field("dice_size", "m", "edge length"), Field("is_grasped", "bool", "both fingers push on it"),
                 Field("gripper_opening", "m", "distance between the finger pads"),
                 # the critic's clock: without it a value target near the time limit cannot be told from one
                 # mid-episode (the returns left differ, the inputs do not)
                 Field("time_left", "1", "share of the episode's decisions left: 1 at reset, 0 at the time limit")])
ACTION = Layout("action", [Field(f"ee.d{k}", "m", "tcp translation, base frame") for k in "xyz"]
                + [Field(f"ee.dr{k}", "rad", "tcp rotation, XYZ Euler, root-aligned body frame") for k in "xyz"]
                + [Field("gripper", "command", "-1 closed .. +1 open; see GRIPPER")])

# ---------------------------------------------------------------------------------------------- actions
# Per end-effector control mode: the largest translation (m) and rotation (rad) one normalized action commands.
EE_BOUNDS = {"pd_ee_waypoint": (0.15, 0.5), "pd_ee_delta_pose": (0.05, 0.2), "pd_ee_target_delta_pose": (0.05, 0.2)}
WAYPOINT_MODE = "pd_ee_waypoint"
# ManiSkill's end-effector controller scales rotation by its *lower* bound (negative): a normalized +1 on drx
# turns by -rot_bound. The sign lives here, once.
ROT_SIGN = -1.0


def action_scale(control_mode: str = WAYPOINT_MODE, dtype=np.float32) -> np.ndarray:
    """Normalized action [-1, 1] -> controller units (m, rad, gripper command), per dimension."""
    pos, rot = EE_BOUNDS[control_mode]
    return np.array([pos] * 3 + [ROT_SIGN * rot] * 3 + [1.0], dtype)


def normalize_ee_delta(dpos: np.ndarray, drot: np.ndarray, control_mode: str = WAYPOINT_MODE):
    """A tcp delta (m, rad) -> the normalized translation and rotation the controller takes (rotation clipped by
    its norm to 1, as the controller clips it). Works on numpy arrays and torch tensors of shape [N, 3]."""
    pos, rot = EE_BOUNDS[control_mode]
    a_pos = (dpos / pos).clip(-1, 1)
    a_rot = drot / (ROT_SIGN * rot)
    norm = (a_rot * a_rot).sum(-1, keepdims=True) ** 0.5 if isinstance(a_rot, np.ndarray) else \
        a_rot.norm(dim=-1, keepdim=True)
    return a_pos, a_rot / norm.clip(min=1.0)


# ---------------------------------------------------------------------------------------------- the gripper
@dataclass(frozen=True)
class GripperMap:
    """The command g in [-1, 1] maps linearly to a per-finger joint target; the fingers stop at [0, stroke / 2].

    target(g) = low + (g + 1) / 2 * (high - low); the pads' opening is 2 * clip(target, 0, stroke / 2).
    ``low`` lies past closed on purpose: -1 keeps force on a thin object (the URDF stops the fingers at 0).
    """

    low: float = -0.01
    high: float = 0.0425
    stroke: float = 0.085

    def finger_target(self, g):
        return self.low + (np.clip(g, -1.0, 1.0) + 1.0) / 2.0 * (self.high - self.low)

    def opening(self, g):
        """The pads' distance (m) the command g settles at with nothing between the fingers."""
        return 2.0 * np.clip(self.finger_target(g), 0.0, self.stroke / 2)

    def closure(self, g):
        """The command as a normalized gripper position, 0 fully open .. 1 closed: the form a Robotiq 2F-85's
        driver (and the Kortex API's gripper command) takes."""
        return 1.0 - self.opening(g) / self.stroke

    def command_for_opening(self, opening_m: float) -> float:
        """The command whose free opening is ``opening_m`` (0 < opening <= stroke)."""
        return float(2.0 * (opening_m / 2 - self.low) / (self.high - self.low) - 1.0)

    def text(self) -> str:
        closed_g = self.command_for_opening(0.0)
        return (f"gripper g in [-1, 1]: per-finger target = {self.low * 1000:g} + (g + 1) / 2 * "
                f"{(self.high - self.low) * 1000:g} mm; pad opening = 2 * clip(target, 0, {self.stroke * 500:g} mm) "
                f"(g = -1: closed with force, {self.low * -1000:g} mm per finger past contact; g <= {closed_g:.3f}: "
                f"closed; g = 0: {self.opening(0.0) * 1000:.1f} mm; g = +1: {self.opening(1.0) * 1000:.0f} mm open)")


GRIPPER = GripperMap()

# ---------------------------------------------------------------------------------------------- the object
DICE_EDGE_M = 0.02
"""the dice's edge where the object axis is off (the task's default; the training profiles sample around it)"""
PAD_SQUEEZE_M = 0.0023
"""a grasped dice's edge minus the pads' opening on it: the finger target lies past contact (GripperMap.low) and the
pads give (the expert's grasps under ``full``: docs/decisions.md, 2026-12-23)"""
HOLDING_OPENING_M = (0.003, GRIPPER.stroke - 0.01)
"""the pads' openings read as holding something: below, closed on air; above, open or opening"""

# ---------------------------------------------------------------------------------------------- the workspace
TABLE_Z = 0.0
"""the table top in the base frame (the base sits on it)"""
TCP_FLOOR = 0.0146
"""lowest tcp height above the table: the fingertips, 13.6 mm below the tcp, stay 1 mm above it (a cell's
protection zone; fingers pressed onto the table cannot close)"""
FLOOR_Z = TABLE_Z + TCP_FLOOR
REACH = 0.902
"""Kinova's published reach of the 7-DoF Gen3 (m): tcp targets further from the base than this are pulled in"""


def workspace_json() -> dict:
    return {"frame": "robot base (z up, the table top at z = 0)", "tcp_floor_z_m": FLOOR_Z,
            "reach_m": REACH,
            "rule": "a commanded tcp target below tcp_floor_z_m is raised to it (forward() applies this from the "
                    "state's tcp_pose.z, as the simulator did in training); targets beyond reach_m from the base "
                    "origin are pulled back along the ray"}


# ---------------------------------------------------------------------------------------------- the camera
# Kinova Gen3 vision module (Omnivision OV5640 colour, Intel RealSense D410 depth), as published: colour 65 deg
# diagonal FOV at 16:9, depth 72 deg diagonal. The simulated camera renders the centre square of the colour
# sensor (its vertical FOV), the view a policy sees after `s2r.deploy` crops a real frame the same way.
COLOR_DIAG_FOV_DEG = 65.0
DEPTH_DIAG_FOV_DEG = 72.0
COLOR_ASPECT = 16 / 9
CAMERA = "hand_camera"
CAMERA_FRAME = "camera_color_frame"


def vertical_fov(diag_fov_deg: float, aspect: float) -> float:
    """Vertical field of view (rad) of a sensor given its diagonal FOV and width/height aspect."""
    t = np.tan(np.deg2rad(diag_fov_deg) / 2)
    return float(2 * np.arctan(t / np.hypot(aspect, 1.0)))


HAND_CAMERA_FOVY = vertical_fov(COLOR_DIAG_FOV_DEG, COLOR_ASPECT)  # ~0.605 rad (34.7 deg)
CAMERA_MOUNT = ((0.0, 0.05639, -0.00305), (3.14159, 3.14159, 0.0))
"""the colour camera's optical frame (x right, y down, z along the view) on the end effector link, as the URDF
states it (``camera_color_frame_joint``); the agent mounts the simulated camera on that link"""


# ---------------------------------------------------------------------------------------------- kinematics
# The arm's chain as the agent's URDF (tasks/assets/kinova_gen3/gen3_2f85.urdf) states it, so that a robot can
# compute the state's tcp_pose from its joint angles without the simulator: per arm joint, its origin (xyz, rpy)
# in the parent link, each turning about its own z; then the fixed end_effector and tcp offsets.
ARM_CHAIN = (
    ((0.0, 0.0, 0.15643), (3.14159, 0.0, 0.0)),
    ((0.0, 0.005375, -0.12838), (1.5708, 0.0, 0.0)),
    ((0.0, -0.21038, -0.006375), (-1.5708, 0.0, 0.0)),
    ((0.0, 0.006375, -0.21038), (1.5708, 0.0, 0.0)),
    ((0.0, -0.20843, -0.006375), (-1.5708, 0.0, 0.0)),
    ((0.0, 0.00017505, -0.10593), (1.5708, 0.0, 0.0)),
    ((0.0, -0.10593, -0.00017505), (-1.5708, 0.0, 0.0)),
)
TCP_CHAIN = (((0.0, 0.0, -0.061525), (3.141592653589793, 0.0, 0.0)), ((0.0, 0.0, 0.128), (0.0, 0.0, 1.5708)))


def _origin(xyz, rpy) -> np.ndarray:
    """URDF origin -> 4x4: rotation Rz(yaw) Ry(pitch) Rx(roll), then the translation."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    t = np.eye(4)
    t[:3, :3] = [[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                 [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                 [-sp, cp * sr, cp * cr]]
    t[:3, 3] = xyz
    return t


def _quat_wxyz(m: np.ndarray) -> np.ndarray:
    """Rotation matrix -> unit quaternion (w, x, y, z), w >= 0."""
    w = np.sqrt(max(0.0, 1.0 + m[0, 0] + m[1, 1] + m[2, 2])) / 2
    x = np.copysign(np.sqrt(max(0.0, 1.0 + m[0, 0] - m[1, 1] - m[2, 2])) / 2, m[2, 1] - m[1, 2])
    y = np.copysign(np.sqrt(max(0.0, 1.0 - m[0, 0] + m[1, 1] - m[2, 2])) / 2, m[0, 2] - m[2, 0])
    z = np.copysign(np.sqrt(max(0.0, 1.0 - m[0, 0] - m[1, 1] + m[2, 2])) / 2, m[1, 0] - m[0, 1])
    q = np.array([w, x, y, z])
    return q / np.linalg.norm(q)


def _joint_turns(q: np.ndarray) -> np.ndarray:
    """[N] angles -> [N, 4, 4] turns about z."""
    c, s = np.cos(q), np.sin(q)
    t = np.zeros((len(q), 4, 4))
    t[:, 0, 0], t[:, 0, 1], t[:, 1, 0], t[:, 1, 1], t[:, 2, 2], t[:, 3, 3] = c, -s, s, c, 1.0, 1.0
    return t


def tcp_transforms(arm_q) -> np.ndarray:
    """[N, 4, 4] tcp poses in the base frame for [N, 7] arm joint angles (rad): the chain, batched."""
    q = np.asarray(arm_q, np.float64).reshape(-1, len(ARM_CHAIN))
    t = np.broadcast_to(np.eye(4), (len(q), 4, 4))
    for i, (xyz, rpy) in enumerate(ARM_CHAIN):
        t = t @ _origin(xyz, rpy) @ _joint_turns(q[:, i])
    for xyz, rpy in TCP_CHAIN:
        t = t @ _origin(xyz, rpy)
    return t


def tcp_pose(arm_q) -> np.ndarray:
    """The tcp pose (x y z qw qx qy qz, base frame; w >= 0) for the 7 arm joint angles (rad)."""
    t = tcp_transforms(arm_q)[0]
    return np.concatenate([t[:3, 3], _quat_wxyz(t[:3, :3])]).astype(np.float32)


def quat_matrix(q) -> np.ndarray:
    """[N, 4] quaternions (w, x, y, z) -> [N, 3, 3] rotation matrices."""
    q = np.asarray(q, np.float64).reshape(-1, 4)
    w, x, y, z = (q / np.linalg.norm(q, axis=1, keepdims=True)).T
    return np.stack([np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
                     np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
                     np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1)], 1)


def camera_poses(tcp_poses) -> tuple[np.ndarray, np.ndarray]:
    """The wrist camera's optical frame for [N, 7] tcp poses: ([N, 3, 3] rotations base <- optical, [N, 3] centres),
    the mount as the URDF states it (CAMERA_MOUNT on the end effector link, the tcp TCP_CHAIN's last step beyond it)."""
    p = np.asarray(tcp_poses, np.float64).reshape(-1, 7)
    tcp_cam = np.linalg.inv(_origin(*TCP_CHAIN[-1])) @ _origin(*CAMERA_MOUNT)
    r = quat_matrix(p[:, 3:])
    return r @ tcp_cam[:3, :3], p[:, :3] + r @ tcp_cam[:3, 3]


def camera_matrix(size: int, fovy: float = HAND_CAMERA_FOVY) -> np.ndarray:
    """The pinhole intrinsics of the square wrist image the policy sees (pixel centres at integer coordinates)."""
    f = size / 2 / np.tan(fovy / 2)
    c = (size - 1) / 2
    return np.array([[f, 0.0, c], [0.0, f, c], [0.0, 0.0, 1.0]])


def state_vector(qpos: np.ndarray, tcp_pose: np.ndarray) -> np.ndarray:
    """The policy's state (STATE) from the 9 joint positions and the tcp pose (x y z qw qx qy qz). The quaternion
    is taken with w >= 0 (q and -q are one rotation; SAPIEN returns either, a robot's driver or tcp_pose() one)."""
    pose = np.asarray(tcp_pose, np.float32).reshape(-1, 7).copy()
    pose[:, 3:] *= np.where(pose[:, 3:4] < 0, -1.0, 1.0).astype(np.float32)
    out = np.concatenate([np.asarray(qpos, np.float32).reshape(-1, len(JOINTS)), pose], axis=1)
    return out[0] if np.ndim(qpos) == 1 else out


def euler_xyz_matrix(angles) -> np.ndarray:
    """XYZ Euler angles (rad) -> the rotation R = Rx @ Ry @ Rz, the convention of ManiSkill's end-effector
    controllers (its euler_angles_to_matrix(..., "XYZ"))."""
    turns = []
    for axis, a in enumerate(np.asarray(angles, np.float64)):
        c, s = np.cos(a), np.sin(a)
        i, j = ((1, 2), (2, 0), (0, 1))[axis]  # cyclic, so that every turn is right-handed
        m = np.eye(3)
        m[i, i], m[i, j], m[j, i], m[j, j] = c, -s, s, c
        turns.append(m)
    return turns[0] @ turns[1] @ turns[2]


def target_pose(tcp_pose, action, control_mode: str = WAYPOINT_MODE) -> np.ndarray:
    """Where one action in controller units (policy.pt's forward) sends the tcp: x y z qw qx qy qz in the base
    frame (w >= 0). As the controller reads it: the translation added in the base frame, the rotation turned in the
    root-aligned frame at the tcp (R_target = R_delta @ R_tcp), each clipped as the controller clips it (the
    rotation by its norm). A robot's Cartesian controller tracks this pose for one decision period."""
    tcp, a = np.asarray(tcp_pose, np.float64), np.asarray(action, np.float64)
    pos, rot = EE_BOUNDS[control_mode]
    a_pos, a_rot = normalize_ee_delta(a[None, :3], a[None, 3:6], control_mode)
    r = euler_xyz_matrix(a_rot[0] * ROT_SIGN * rot) @ quat_matrix(tcp[3:7])[0]
    return np.concatenate([tcp[:3] + a_pos[0] * pos, _quat_wxyz(r)])


def action_json(control_mode: str, decision_period_s: float) -> dict:
    scale = action_scale(control_mode)
    return {
        **ACTION.as_json(),
        "bounds": {"low": (-np.abs(scale)).tolist(), "high": np.abs(scale).tolist()},
        "scale_from_normalized": scale.tolist(),
        "meaning": "end-effector (tcp) delta in the base frame: translation, then XYZ-Euler rotation "
                   "(ManiSkill's root-aligned body rotation; its sign convention), applied as one waypoint "
                   f"tracked for {decision_period_s:.2f} s",
        "gripper": {"meaning": GRIPPER.text(), "finger_target_low_m": GRIPPER.low,
                    "finger_target_high_m": GRIPPER.high, "stroke_m": GRIPPER.stroke},
    }


__all__ = ["ACTION", "CAMERA", "CAMERA_MOUNT", "DICE_EDGE_M", "EE_BOUNDS", "FLOOR_Z", "GRIPPER", "HOLDING_OPENING_M",
           "JOINTS", "JOINT_ALIASES", "Layout", "PAD_SQUEEZE_M", "PRIV", "REACH", "STATE", "TCP_FLOOR", "action_json",
           "action_scale", "camera_matrix", "camera_poses", "euler_xyz_matrix", "normalize_ee_delta", "quat_matrix",
           "state_vector", "target_pose", "tcp_pose", "tcp_transforms", "workspace_json"]
