"""The bundle on the robot: one camera frame and the arm's joint state in, the next waypoint out.

The frame takes the replay's own path (`adapt.policy_view`: decoded, cropped to the policy camera's field of view
by the camera's intrinsics, resized), the state the replay's joint matching and the contract's forward
kinematics, so what runs on the robot is what `s2r replay` measured on its logs. Beside the action (controller
units), a step gives the pose the tcp is to reach and the fingers' target, which a Cartesian controller (the Kortex
API's, say) takes: one waypoint per decision period (policy.json's `decision_period_s`).

    from s2r.deploy import Onboard
    robot = Onboard("bundle/", camera_info=camera_info_msg)
    cmd = robot.step(image_msg, joint_state.name, joint_state.position)
    send_cartesian_pose(cmd.tcp_target); set_finger_target(cmd.finger_target_m)
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import numpy as np

from s2r import contract
from s2r.gap import OODScorer

from .adapt import CropPlan, adapt, plan_crop, plan_for, policy_view
from .bundle import Policy, load_policy
from .decode import Decoded, compressed_size_hint, field, raw_size
from .joints import joint_positions, robot_state
from .reader import camera_info as info_of


@dataclass(frozen=True)
class Command:
    """One decision for the robot."""

    action: np.ndarray
    """controller units, contract.ACTION's layout: the tcp's move (m, rad) and the gripper command (-1 .. 1)"""
    tcp_target: np.ndarray
    """x y z qw qx qy qz in the base frame: where the action sends the tcp (contract.target_pose)"""
    finger_target_m: float
    """each finger joint's target (contract.GRIPPER; below 0 keeps force on the object)"""
    opening_m: float
    """the pads' distance that target settles at with nothing between them"""
    closure: float
    """the same as a normalized gripper position, 0 open .. 1 closed (contract.GRIPPER.closure)"""
    ood: Optional[float] = None
    """the frame's OOD score as `s2r replay` reports it (Mahalanobis distance to the sim reference's features, in
    units of its 99th percentile): above 1 the frame lies further out than 99% of what the policy trained on, a
    moment to hold the arm and look (None for a bundle without sim_reference.npz)"""

    def as_dict(self) -> dict:
        return dict(action=dict(zip(contract.ACTION.names, map(float, self.action))),
                    tcp_target=[float(x) for x in self.tcp_target], finger_target_m=self.finger_target_m,
                    opening_m=self.opening_m, closure=self.closure, ood=self.ood)


class Onboard:
    """A bundle run frame by frame. ``camera_info``: a CameraInfo message (or dict with its ``k``, ``width``,
    ``height``), or intrinsics as ``fx fy cx cy width height``; without it the frame's centre square is taken, as
    the replay does, and ``crop_note`` says so."""

    def __init__(self, bundle: str | Path | Policy, camera_info=None):
        self.policy = bundle if isinstance(bundle, Policy) else load_policy(bundle)
        given = isinstance(camera_info, dict) and "fx" in camera_info
        self.intrinsics = camera_info if camera_info is None or given else info_of(camera_info)
        if camera_info is not None and self.intrinsics is None:
            raise ValueError("camera_info: no usable K (fx, fy > 0) in it; pass the camera's CameraInfo, or None "
                             "for a centre square crop")
        self.size = self.policy.image_shape[0]
        self.control_mode = self.policy.meta["env"]["control_mode"]
        ref = self.policy.reference
        self.fallback = None if ref is None else np.asarray(ref["state_mean"], np.float32)
        self.ood = None if ref is None else OODScorer(ref["feature_mean"], ref["feature_cov"], ref["feature_sample"])
        self.plans: dict[tuple, CropPlan] = {}
        self.plan: Optional[CropPlan] = None
        """the crop the last frame took"""

    @property
    def crop_note(self) -> Optional[str]:
        """How the last frame's crop was made (with the camera's intrinsics, or a centre square without)."""
        return self.plan.note if self.plan else None

    def frame(self, image) -> np.ndarray:
        """The policy's input (uint8 RGB [size, size, 3]) from an RGB or mono uint8 array as the driver gives it, or
        from an Image / CompressedImage message (ROS 2 or Foxglove fields, as `s2r replay` reads them)."""
        meta = self.policy.meta["observation"]["image"]
        if isinstance(image, np.ndarray):
            channels = image.shape[2] if image.ndim == 3 else 1
            if image.dtype != np.uint8 or image.ndim not in (2, 3) or channels not in (1, 3):
                raise ValueError(f"image: an array of {image.dtype} {image.shape}; pass uint8 RGB [H, W, 3] or mono "
                                 "[H, W] as the camera gives it")
            h, w = image.shape[:2]
            plan = self._plan(("array", w, h), lambda: plan_crop(w, h, meta, self.intrinsics))
            return adapt(Decoded(image, "color" if channels == 3 else "mono", "rgb8"), plan, self.size)
        kind = "compressed" if field(image, "format") is not None else "raw"
        hint = compressed_size_hint(image) if kind == "compressed" else raw_size(image)
        plan = self._plan((kind, hint), lambda: plan_for(kind, image, meta, self.intrinsics))
        decoded, view = policy_view(kind, image, plan, self.size)
        if view is None:
            raise ValueError(f"image: a {decoded.encoding} depth frame; the policy takes the colour stream")
        return view

    def state(self, joint_names, positions) -> np.ndarray:
        """The policy's state (contract.STATE) from a JointState's names and positions (the simulator's names or a
        driver's aliases, contract.JOINT_ALIASES)."""
        q = joint_positions(joint_names, positions)
        if q is None:
            raise ValueError(f"joint state: names {list(joint_names)} lack one of the arm's joints "
                             f"{list(contract.ARM_JOINTS)} (or their aliases in contract.JOINT_ALIASES), or give "
                             "fewer positions than names; pass the arm's JointState")
        if np.isnan(q).any() and self.fallback is None:
            raise ValueError("joint state: no finger joints in it, and the bundle has no sim_reference.npz to stand "
                             "in for them; pass the gripper's joints too")
        return robot_state(q, self.fallback if self.fallback is not None else np.zeros(len(contract.STATE)))

    def step(self, image, joint_names, positions) -> Command:
        """One decision: the frame and the joint state at its time in, the command out."""
        import torch

        state = self.state(joint_names, positions)
        with torch.no_grad():  # one pass gives the action and the features the OOD score is of, as in the replay
            feats, act = self.policy.module.features_and_action(torch.from_numpy(self.frame(image))[None],
                                                                torch.from_numpy(state)[None])
        action, g = act[0].numpy().astype(np.float64), float(act[0, -1])
        target = contract.target_pose(state[contract.STATE.slice("tcp_pose")], action, self.control_mode)
        grip = contract.GRIPPER
        ood = None if self.ood is None else float(self.ood(feats.numpy())[0])
        return Command(action, target, float(grip.finger_target(g)), float(grip.opening(g)), float(grip.closure(g)),
                       ood)

    def _plan(self, key: tuple, make) -> CropPlan:
        if key not in self.plans:
            self.plans[key] = make()
        self.plan = self.plans[key]
        return self.plan
