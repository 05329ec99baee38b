"""Scripted GraspDice expert from privileged state: approach above the dice, descend, close, lift.

Stateless: each call reads the simulator and decides the phase, so it can take over mid-episode (teacher
interventions) and works batched (GPU sim) as well as on one CPU env.
"""

from __future__ import annotations

import numpy as np
import torch
from mani_skill.utils.geometry.rotation_conversions import matrix_to_euler_angles, quaternion_to_matrix

EE_MODES = ("pd_ee_delta_pose", "pd_ee_target_delta_pose", "pd_ee_waypoint")


class DiceExpert:
    """``act()`` returns a normalized action batch ``[num_envs, 7]`` for the env's current state."""

    def __init__(self, env, pre_height: float = 0.07, lift_to: float = 0.12, gain: float = 0.8, max_step: float | None = None):
        self.env = env.unwrapped
        mode = self.env.agent.control_mode
        if mode not in EE_MODES:
            raise ValueError(f"DiceExpert needs an end-effector control mode ({', '.join(EE_MODES)}), got {mode!r}")
        arm = self.env.agent.controller.controllers["arm"].config
        self.pos_bound = float(np.max(arm.pos_upper))
        self.rot_bound = float(abs(np.max(np.abs(arm.rot_lower))))
        self.waypoint = mode == "pd_ee_waypoint"
        self.pre_height, self.lift_to = pre_height, lift_to
        # Per-decision reach: a waypoint is tracked to its end; a 20 Hz delta step moves part of the way.
        self.gain = 1.0 if self.waypoint else gain
        self.max_step = max_step if max_step is not None else (self.pos_bound if self.waypoint else 0.025)

    def act(self) -> torch.Tensor:
        env = self.env
        tcp = env.agent.tcp_pose
        dice = env.dice.pose
        size = 2 * env.dice_half_size.float()
        opening = env.agent.gripper_opening()
        p, d = tcp.p, dice.p
        n = p.shape[0]

        # Target yaw: fingers close along the tcp's y axis; align it with a dice face, nearest to now.
        R_tcp = quaternion_to_matrix(tcp.q)
        yaw_now = torch.atan2(R_tcp[:, 1, 0], R_tcp[:, 0, 0])
        R_d = quaternion_to_matrix(dice.q)
        # the dice axis that is most horizontal gives its face yaw (faces repeat every 90 degrees)
        horiz = R_d[:, :, :].clone()
        k = torch.argmin(horiz[:, 2, :].abs(), dim=1)
        ax = horiz[torch.arange(n), :, k]
        yaw_dice = torch.atan2(ax[:, 1], ax[:, 0])
        delta = torch.remainder(yaw_dice - yaw_now + np.pi / 4, np.pi / 2) - np.pi / 4
        yaw_target = yaw_now + delta
        yaw_err = delta.abs()

        grasp_z = d[:, 2] + 0.002
        xy_err = torch.linalg.norm(p[:, :2] - d[:, :2], dim=1)
        dist = torch.linalg.norm(p - d, dim=1)
        holding = (dist < size) & (opening < size * 1.2) & (opening > size * 0.6)
        at_grasp = (xy_err < 0.008) & ((p[:, 2] - grasp_z).abs() < 0.008) & (yaw_err < 0.12)
        closing = (dist < size) & (opening < 0.08) & (opening >= size * 1.2)
        failed = (opening < size * 0.6)
        aligned = (xy_err < 0.012) & (yaw_err < 0.15)

        target = d.clone()
        target[:, 2] = d[:, 2] + self.pre_height
        grip = torch.ones(n, device=p.device)
        descend = aligned & ~failed
        target[descend, 2] = grasp_z[descend]
        close = (at_grasp | closing) & ~failed
        target[close] = torch.stack([d[:, 0], d[:, 1], grasp_z], 1)[close]
        grip[close] = -1.0
        lift = holding
        target[lift, :2] = p[lift, :2]
        target[lift, 2] = env.dice_start_z.to(p.device)[lift] + self.lift_to
        grip[lift] = -1.0
        # failed: open and rise straight up before re-approaching
        target[failed] = torch.stack([p[:, 0], p[:, 1], d[:, 2] + self.pre_height], 1)[failed]

        dpos = (target - p) * self.gain
        norm = torch.linalg.norm(dpos, dim=1, keepdim=True).clamp(min=1e-9)
        dpos = dpos * torch.clamp(self.max_step / norm, max=1.0)

        # rotation: tcp pointing down (its z along -world z), yaw as chosen; delta in the root-aligned frame
        cy, sy = torch.cos(yaw_target), torch.sin(yaw_target)
        R_t = torch.zeros((n, 3, 3), device=p.device)
        R_t[:, 0, 0], R_t[:, 0, 1] = cy, sy
        R_t[:, 1, 0], R_t[:, 1, 1] = sy, -cy
        R_t[:, 2, 2] = -1.0
        R_delta = R_t @ R_tcp.transpose(1, 2)
        drot = matrix_to_euler_angles(R_delta, "XYZ") * (self.gain if not self.waypoint else 1.0)

        a_pos = (dpos / self.pos_bound).clamp(-1, 1)
        # ManiSkill scales the rotation action by rot_lower (negative), and clips it by norm
        a_rot = drot / -self.rot_bound
        rn = torch.linalg.norm(a_rot, dim=1, keepdim=True)
        a_rot = a_rot / rn.clamp(min=1.0)
        return torch.cat([a_pos, a_rot, grip[:, None]], dim=1)
