"""Kinova Gen3 7-DoF with a Robotiq 2F-85-stroke parallel gripper and the wrist vision module's camera."""

from __future__ import annotations

from copy import deepcopy
from importlib.resources import files

import numpy as np
import sapien
import torch
from mani_skill.agents.base_agent import BaseAgent, Keyframe
from mani_skill.agents.controllers import (
    PDEEPoseControllerConfig,
    PDJointPosControllerConfig,
    PDJointPosMimicControllerConfig,
    deepcopy_dict,
)
from mani_skill.agents.registration import register_agent
from mani_skill.sensors.camera import CameraConfig
from mani_skill.utils import common
from mani_skill.utils.structs.actor import Actor
from transforms3d.quaternions import mat2quat

from s2r import contract
from s2r.contract import HAND_CAMERA_FOVY

# found through the package (a wheel or a zip install has no source tree around it)
ASSET_DIR = files("s2r.tasks") / "assets"

# ROS optical frame (z forward, x right, y down) -> SAPIEN camera frame (x forward, y left, z up).
OPTICAL_TO_SAPIEN = sapien.Pose(q=mat2quat(np.array([[0, -1, 0], [0, 0, -1], [1, 0, 0]], dtype=float)))


@register_agent()
class KinovaGen3(BaseAgent):
    """Kinova Gen3 7-DoF arm, parallel gripper (0-85 mm), wrist RGB-D ``hand_camera``.

    Controllers: ``pd_joint_delta_pos``, ``pd_joint_pos``, ``pd_ee_delta_pose`` (6-D end-effector delta in the
    base frame + gripper), ``pd_ee_target_delta_pose`` and ``pd_ee_waypoint`` (one action = an end-effector
    target up to 15 cm / 0.5 rad away, tracked for the env's ``waypoint_time``; see GraspDice-v1).
    Gripper action: -1 closes, +1 opens (ManiSkill's convention).
    """

    uid = "kinova_gen3"
    urdf_path = str(ASSET_DIR / "kinova_gen3" / "gen3_2f85.urdf")
    urdf_config = dict(
        _materials=dict(gripper=dict(static_friction=2.0, dynamic_friction=2.0, restitution=0.0)),
        link=dict(
            left_inner_finger=dict(material="gripper", patch_radius=0.1, min_patch_radius=0.1),
            right_inner_finger=dict(material="gripper", patch_radius=0.1, min_patch_radius=0.1),
        ),
    )
    disable_self_collisions = True

    arm_joint_names = list(contract.ARM_JOINTS)
    gripper_joint_names = list(contract.GRIPPER_JOINTS)
    ee_link_name = "tcp"
    gripper_stroke = contract.GRIPPER.stroke

    # Looking straight down: tcp 0.25 m above the table at x 0.47 m, camera at x 0.526 m (planar IK; see tests).
    keyframes = dict(
        rest=Keyframe(
            qpos=np.array([0.0, 0.4405, 0.0, 1.5217, 0.0, 1.1793, -np.pi / 2, 0.0425, 0.0425]),
            pose=sapien.Pose(),
        ),
        zero=Keyframe(qpos=np.zeros(9), pose=sapien.Pose()),
    )

    arm_stiffness = 1e3
    arm_damping = 1e2
    arm_force_limit = [39.0] * 4 + [9.0] * 3  # Kinova's published efforts (N m)
    arm_friction = 0.0
    gripper_stiffness = 1e3
    gripper_damping = 1e2
    gripper_force_limit = 60.0  # 2F-85 grip force 20-235 N; per finger drive

    @property
    def _sensor_configs(self):
        return [
            CameraConfig(
                uid=contract.CAMERA,
                pose=OPTICAL_TO_SAPIEN,
                width=64,
                height=64,
                fov=HAND_CAMERA_FOVY,
                near=0.01,
                far=3.0,
                mount=self.robot.links_map[contract.CAMERA_FRAME],
            )
        ]

    @property
    def _controller_configs(self):
        common_arm = dict(
            stiffness=self.arm_stiffness,
            damping=self.arm_damping,
            force_limit=self.arm_force_limit,
            friction=self.arm_friction,
        )
        ee = dict(ee_link=self.ee_link_name, urdf_path=self.urdf_path, **common_arm)
        arm_pd_joint_delta_pos = PDJointPosControllerConfig(
            self.arm_joint_names, lower=-0.1, upper=0.1, use_delta=True, **common_arm
        )
        arm_pd_joint_pos = PDJointPosControllerConfig(
            self.arm_joint_names, lower=None, upper=None, normalize_action=False, **common_arm
        )
        pos, rot = contract.EE_BOUNDS["pd_ee_delta_pose"]
        arm_pd_ee_delta_pose = PDEEPoseControllerConfig(
            self.arm_joint_names, pos_lower=-pos, pos_upper=pos, rot_lower=-rot, rot_upper=rot, **ee
        )
        arm_pd_ee_target_delta_pose = deepcopy(arm_pd_ee_delta_pose)
        arm_pd_ee_target_delta_pose.use_target = True
        # Waypoint: a large delta solved by IK once, the joint PD drives there within the (long) control period
        # (time constant damping / stiffness = 0.1 s, so a 0.5 s waypoint settles).
        pos, rot = contract.EE_BOUNDS[contract.WAYPOINT_MODE]
        arm_pd_ee_waypoint = PDEEPoseControllerConfig(
            self.arm_joint_names, pos_lower=-pos, pos_upper=pos, rot_lower=-rot, rot_upper=rot, **ee
        )
        gripper = PDJointPosMimicControllerConfig(
            self.gripper_joint_names,
            lower=contract.GRIPPER.low,  # past closed: keeps force on a thin object
            upper=contract.GRIPPER.high,
            stiffness=self.gripper_stiffness,
            damping=self.gripper_damping,
            force_limit=self.gripper_force_limit,
            mimic={"right_finger_joint": {"joint": "left_finger_joint"}},
        )
        configs = dict(
            pd_joint_delta_pos=dict(arm=arm_pd_joint_delta_pos, gripper=gripper),
            pd_joint_pos=dict(arm=arm_pd_joint_pos, gripper=gripper),
            pd_ee_delta_pose=dict(arm=arm_pd_ee_delta_pose, gripper=gripper),
            pd_ee_target_delta_pose=dict(arm=arm_pd_ee_target_delta_pose, gripper=gripper),
            pd_ee_waypoint=dict(arm=arm_pd_ee_waypoint, gripper=gripper),
        )
        return deepcopy_dict(configs)

    def _after_init(self):
        links = self.robot.links_map
        self.finger1_link = links["left_inner_finger"]
        self.finger2_link = links["right_inner_finger"]
        self.tcp = links[self.ee_link_name]
        self.camera_link = links[contract.CAMERA_FRAME]

    def is_grasping(self, object: Actor, min_force: float = 0.5, max_angle: float = 85.0):
        """Both fingers push on ``object`` with at least ``min_force`` N, roughly along their closing axes."""
        l_forces = self.scene.get_pairwise_contact_forces(self.finger1_link, object)
        r_forces = self.scene.get_pairwise_contact_forces(self.finger2_link, object)
        # Finger i opens along +/- its link's y axis; contact forces on it point the same way.
        l_dir = self.finger1_link.pose.to_transformation_matrix()[..., :3, 1]
        r_dir = -self.finger2_link.pose.to_transformation_matrix()[..., :3, 1]
        l_ok = (torch.linalg.norm(l_forces, axis=1) >= min_force) & (
            torch.rad2deg(common.compute_angle_between(l_dir, l_forces)) <= max_angle
        )
        r_ok = (torch.linalg.norm(r_forces, axis=1) >= min_force) & (
            torch.rad2deg(common.compute_angle_between(r_dir, r_forces)) <= max_angle
        )
        return l_ok & r_ok

    def gripper_opening(self) -> torch.Tensor:
        """Distance between the finger pads (m)."""
        return self.robot.get_qpos()[..., -2:].sum(-1)

    def is_static(self, threshold: float = 0.2):
        return torch.max(torch.abs(self.robot.get_qvel()[..., :-2]), 1)[0] <= threshold

    @property
    def tcp_pose(self):
        return self.tcp.pose

    @property
    def tcp_pos(self):
        return self.tcp.pose.p
