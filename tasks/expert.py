"""Scripted GraspDice expert from privileged state: look at the dice, slide onto it, close, lift.

The wrist camera sits 5 cm beside the gripper axis and sees 35 degrees: straight above the dice it is at the
image's edge, and gone once the fingers are around it. So the expert first goes to a *look* pose, where the
camera is right above the dice (dice centred and large in the image: the decision a vision policy must copy is
made on its best view), then slides the tcp sideways and down onto the dice in one waypoint (the fingers open
across the slide, so they straddle it), closes and lifts. The moves are a function of what the policy sees.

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

    def __init__(self, env, pre_height: float = 0.05, lift_to: float = 0.12, gain: float = 0.8,
                 max_step: float | None = None, look: bool = True, align_yaw: bool = True):
        """``look``: approach through the camera-centred look pose (else straight above the dice);
        ``align_yaw``: turn the fingers square to the dice's faces (closing on a corner fails one grasp in ten)."""
        self.env = env.unwrapped
        mode = self.env.agent.control_mode
        if mode not in EE_MODES:
            raise ValueError(f"DiceExpert needs an end-effector control mode ({', '.join(EE_MODES)}), got {mode!r}")
        arm = self.env.agent.controller.controllers["arm"].config
        self.pos_bound = float(np.max(arm.pos_upper))
        self.rot_bound = float(abs(np.max(np.abs(arm.rot_lower))))
        self.waypoint = mode == "pd_ee_waypoint"
        self.pre_height, self.lift_to = pre_height, lift_to
        # the look pose is for a learner deciding from one image a waypoint; at 20 Hz the expert servos on the
        # state and goes straight down (a slide would take several steps, half of them out of view)
        self.look, self.align_yaw = look and self.waypoint, align_yaw
        self.search_height = 0.24  # the start pose's height above the dice: the whole spawn region in view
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
        if not self.align_yaw:
            delta = torch.zeros_like(delta)
        yaw_target = yaw_now + delta
        # where the camera looks from, beside the tcp (the look pose puts it over the dice)
        cam_off = (env.agent.camera_link.pose.p - p)[:, :2] if self.look else torch.zeros_like(p[:, :2])

        grasp_z = d[:, 2] + 0.002
        xy_err = torch.linalg.norm(p[:, :2] - d[:, :2], dim=1)
        dist = torch.linalg.norm(p - d, dim=1)
        holding = (dist < size) & (opening < size * 1.2) & (opening > size * 0.6)
        # at the bottom, close whenever the dice is roughly between the fingers: the camera cannot see it here,
        # so a label that depended on a few millimetres (or on the yaw) would be noise to a vision learner
        at_grasp = (xy_err < 0.02) & ((p[:, 2] - grasp_z).abs() < 0.01)
        closing = (dist < size) & (opening < 0.08) & (opening >= size * 1.2)
        failed = (opening < size * 0.6)
        look_err = torch.linalg.norm(p[:, :2] + cam_off - d[:, :2], dim=1)
        # the yaw turns on the way (0.5 rad a waypoint) but never holds the approach up: a learner that has not
        # got the yaw yet still reaches the slide and the grasp
        # at the look height with the dice well inside the view: slide. The slide's target is the dice itself, so
        # the look pose need not be precise; the decision hangs on coarse, visible facts (height, dice in view),
        # never on a millimetre threshold a learner would have to guess from pixels
        at_look = (look_err < 0.025) & ((p[:, 2] - d[:, 2] - self.pre_height).abs() < 0.02)
        # part-way down the slide (or right above the dice): keep going
        sliding = (xy_err < 0.015) & (p[:, 2] < d[:, 2] + self.pre_height + 0.01)

        target = d.clone()
        target[:, :2] = d[:, :2] - cam_off
        target[:, 2] = d[:, 2] + self.pre_height
        grip = torch.ones(n, device=p.device)
        descend = (at_look | sliding) & ~failed
        target[descend, :2] = d[descend, :2]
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
        # lost: the dice is out of the camera's view (and not under the fingers): rise straight up until the
        # view is wide enough to find it again -- what a policy that sees no dice can do, too
        lost = ~env.dice_in_camera() & ~(holding | closing | at_grasp | sliding | failed) & self.look
        target[lost] = torch.stack([p[:, 0], p[:, 1], d[:, 2] + self.search_height], 1)[lost]
        grip[lost] = 1.0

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
