"""Scripted GraspDice expert from privileged state: look at the dice, slide onto it, close, lift.

The wrist camera sits 5 cm beside the gripper axis and sees 35 degrees: straight above the dice it is at the
image's edge, and gone once the fingers are around it. So the expert approaches through a *look* pose, where the
camera is right above the dice (dice centred and large in the image: the decision a vision policy must copy is
made on its best view), then slides the tcp sideways and down onto the dice in one waypoint (the fingers open
across the slide, so they straddle it), closes and lifts.

Written to be imitated from the camera, not only to succeed (DAgger queries it on the states a learner visits):
- the approach is a *funnel*, a continuous function of the tcp's distance from the slide (look pose -> grasp):
  on it, go on to the grasp; a little off it, a blend of the grasp and the look pose; further off, the look pose.
  A learner's few-centimetre error gives a few-centimetre different label, never a switch between two moves it
  cannot tell apart (a threshold switch made cloned policies hover, averaging "go down" and "go back up");
- near the bottom (tcp under 3 cm above the grasp, within 3.5 cm of it) the target is the grasp itself: the
  open fingers straddle the dice's row, so a short miss is corrected sideways, not by backing up the funnel
  (there its blend of grasp and look pose cancelled to a ~0 label: cloned policies stalled short of the dice);
- at the bottom the dice is out of view, so what the expert does there hangs on proprioception and on the dice
  being out of view: low, open, no dice in view -> close in place (yaw held); closed on nothing (or blocked) ->
  open and rise; holding -> lift;
- the dice out of the camera's view (and off the funnel) -> rise straight up until the view finds it again.

Stateless: each call reads the simulator and decides, so it can take over mid-episode (teacher interventions)
and works batched (GPU sim) as well as on one CPU env.
"""

from __future__ import annotations

import numpy as np
import torch
from mani_skill.utils.geometry.rotation_conversions import matrix_to_euler_angles, quaternion_to_matrix

from s2r import contract

EE_MODES = tuple(contract.EE_BOUNDS)


def segment_distance(p: torch.Tensor, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Distance of points p [N, 3] from the segments a-b [N, 3]."""
    ab = b - a
    t = ((p - a) * ab).sum(1) / (ab * ab).sum(1).clamp(min=1e-12)
    return torch.linalg.norm(p - (a + t.clamp(0, 1)[:, None] * ab), dim=1)


class DiceExpert:
    """``act()`` returns a normalized action batch ``[num_envs, 7]`` for the env's current state."""

    hold_opening = (0.6, 1.45)
    """finger opening over the dice edge that counts as holding it: across two faces ~1.0, across a corner up to
    sqrt 2 (= 1.41), and a corner grasp holds nine lifts in ten (docs/decisions.md); above it the expert opens and
    rises to try again. At 1.2 it told a cloned policy to drop the corner grasps it had made"""

    def __init__(self, env, pre_height: float = 0.05, lift_to: float = 0.12, gain: float = 0.8,
                 max_step: float | None = None, look: bool = True, align_yaw: bool = True,
                 funnel: tuple[float, float] = (0.01, 0.03)):
        """``look``: approach through the camera-centred look pose (else straight above the dice);
        ``align_yaw``: turn the fingers square to the dice's faces (closing on a corner slips; docs/decisions.md);
        ``funnel``: distances (m) from the slide within which the target is the grasp, beyond which the look pose."""
        self.env = env.unwrapped
        mode = self.env.agent.control_mode
        if mode not in EE_MODES:
            raise ValueError(f"DiceExpert needs an end-effector control mode ({', '.join(EE_MODES)}), got {mode!r}")
        self.mode = mode
        self.pos_bound = contract.EE_BOUNDS[mode][0]
        self.waypoint = mode == contract.WAYPOINT_MODE
        self.pre_height, self.lift_to, self.funnel = pre_height, lift_to, funnel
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
        cam_off = (env.agent.camera_link.pose.p - p)[:, :2] if self.look else torch.zeros_like(p[:, :2])

        grasp = torch.stack([d[:, 0], d[:, 1], (d[:, 2] + 0.002).clamp(min=env.floor_z)], 1)
        look = torch.cat([d[:, :2] - cam_off, (d[:, 2] + self.pre_height)[:, None]], 1)
        above = grasp.clone()
        above[:, 2] = look[:, 2]
        dist = torch.linalg.norm(p - d, dim=1)
        lo, hi = self.hold_opening
        holding = (dist < size) & (opening < size * hi) & (opening > size * lo)
        failed = opening < size * lo  # closed on nothing (or squeezed off the dice)
        if self.waypoint:  # a waypoint closes the gripper fully: part-closed and not holding is blocked (a distractor)
            failed |= ~holding & (opening < 0.07)
        low = (p[:, 2] - grasp[:, 2]) < 0.01  # the tcp's height: proprioception
        visible = env.dice_in_camera()
        # the funnel: distance from the slide (look -> grasp) or from the vertical right above the dice
        r = torch.minimum(segment_distance(p, look, grasp), segment_distance(p, above, grasp))
        beta = ((r - self.funnel[0]) / (self.funnel[1] - self.funnel[0])).clamp(0, 1)
        # ... except at the bottom, where the open fingers already straddle the dice's row: there a few cm off
        # is corrected sideways at grasp height. The funnel's blend of grasp and look pose nearly cancelled there
        # (a 2 cm miss got a ~0 label): cloned policies stalled short and closed beside the dice
        h = torch.linalg.norm(p[:, :2] - grasp[:, :2], dim=1)
        dz = p[:, 2] - grasp[:, 2]
        bottom = ((0.03 - dz) / 0.01).clamp(0, 1) * ((0.035 - h) / 0.01).clamp(0, 1)
        beta = (beta * (1 - bottom))[:, None]
        target = (1 - beta) * grasp + beta * look
        grip = torch.ones(n, device=p.device)
        # low and the dice out of view (it is, once between the fingers): close; low with the dice in view is beside
        # it (after a latency step, say), unless the tcp is right over it (within the pads' half width)
        close = low & ~failed & ~holding & (~visible | (h < 0.012))
        target[close] = torch.cat([p[:, :2], grasp[:, 2:]], 1)[close]
        grip[close] = -1.0
        target[holding] = torch.cat([p[:, :2], (env.dice_start_z.to(p.device) + self.lift_to)[:, None]], 1)[holding]
        grip[holding] = -1.0
        target[failed] = torch.cat([p[:, :2], look[:, 2:]], 1)[failed]
        # lost: off the funnel and the dice out of the camera's view: rise straight up until the view is wide
        # enough to find it again -- what a policy that sees no dice can do, too
        lost = ~visible & (beta[:, 0] >= 1) & ~(close | holding | failed) & self.look
        target[lost] = torch.cat([p[:, :2], (d[:, 2] + self.search_height)[:, None]], 1)[lost]

        dpos = (target - p) * self.gain
        norm = torch.linalg.norm(dpos, dim=1, keepdim=True).clamp(min=1e-9)
        dpos = dpos * torch.clamp(self.max_step / norm, max=1.0)

        # rotation: tcp pointing down (its z along -world z); yaw square to the dice's faces, nearest to now, turned
        # on the way and held at the bottom (the dice is out of view there)
        R_tcp = quaternion_to_matrix(tcp.q)
        yaw_now = torch.atan2(R_tcp[:, 1, 0], R_tcp[:, 0, 0])
        R_d = quaternion_to_matrix(dice.q)
        k = torch.argmin(R_d[:, 2, :].abs(), dim=1)  # the dice axis that is most horizontal gives its face yaw
        ax = R_d[torch.arange(n), :, k]
        delta = torch.remainder(torch.atan2(ax[:, 1], ax[:, 0]) - yaw_now + np.pi / 4, np.pi / 2) - np.pi / 4
        if not self.align_yaw:
            delta = torch.zeros_like(delta)
        # ... and only where the dice is big enough in the image to show its faces (below 12 cm, 8+ px): from the
        # start view (5 px) the face yaw is noise to a learner, and those labels dominated its BC error
        delta[close | holding | failed | ~visible | ((p[:, 2] - d[:, 2]) > 0.12)] = 0.0
        yaw_target = yaw_now + delta
        cy, sy = torch.cos(yaw_target), torch.sin(yaw_target)
        R_t = torch.zeros((n, 3, 3), device=p.device)
        R_t[:, 0, 0], R_t[:, 0, 1] = cy, sy
        R_t[:, 1, 0], R_t[:, 1, 1] = sy, -cy
        R_t[:, 2, 2] = -1.0
        R_delta = R_t @ R_tcp.transpose(1, 2)  # delta in the root-aligned frame
        drot = matrix_to_euler_angles(R_delta, "XYZ") * (self.gain if not self.waypoint else 1.0)

        a_pos, a_rot = contract.normalize_ee_delta(dpos, drot, self.mode)
        return torch.cat([a_pos, a_rot, grip[:, None]], dim=1)
