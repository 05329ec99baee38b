"""GraspDice-v1: grasp a dice from the Kinova Gen3's wrist camera."""

from __future__ import annotations

import contextlib
from typing import Any

import numpy as np
import sapien
import torch
from mani_skill.envs.sapien_env import BaseEnv
from mani_skill.sensors.camera import CameraConfig
from mani_skill.utils import sapien_utils
from mani_skill.utils.registration import register_env
from mani_skill.utils.structs.actor import Actor
from mani_skill.utils.structs.pose import Pose
from mani_skill.utils.structs.types import SimConfig
from transforms3d.euler import euler2quat

from s2r import contract
from s2r.config import EnvConfig
from s2r.models import keep_in_workspace

from .kinova_gen3 import ASSET_DIR, OPTICAL_TO_SAPIEN, KinovaGen3
from .shaders import camera_override

# Seed-table rewards (the real robot's first trials), by (dice in sight, grasp air, grasped).
SEED_REWARDS = dict(off_sight=-100.0, off_sight_air=-120.0, on_sight=-10.0, on_sight_air=-30.0, grasped=300.0)
OBS_MODES = ("state", "state_dict", "none", "sensor_data", "rgb", "depth", "rgbd", "rgb+segmentation",
             "rgbd+segmentation")
REWARD_MODES = ("normalized_dense", "dense", "sparse", "seed", "none")
WAYPOINT_MODE = contract.WAYPOINT_MODE
FLOORED_MODES = ("pd_ee_waypoint", "pd_ee_delta_pose")  # translation actions relative to the current tcp


@register_env("GraspDice-v1", max_episode_steps=EnvConfig.max_episode_steps)
class GraspDiceEnv(BaseEnv):
    """
    **Task Description:**
    Grasp a dice lying on a table with a Kinova Gen3 arm and lift it, seeing the scene through the wrist camera
    (``hand_camera``, 64x64 RGB-D by default). The arm starts above the spawn region looking down.

    **Randomizations (built in; ``s2r.randomizers`` adds texture, lighting, camera, object and dynamics):**
    - the dice's xy position is uniform in a ``spawn_half_size`` square (default 5 cm) under the wrist camera
    - the dice's yaw is uniform in [0, 2 pi); it lies flat on one of its six faces (the face up is random)
    - the arm's joints get Gaussian noise (``robot_init_qpos_noise``, default 0.02 rad) around the ``rest`` keyframe
    - a domain's ``render.shader`` (``minimal``, ``default``, ``rt-fast``) sets the wrist camera's shader

    **Success Conditions:**
    - the dice is grasped (both fingers push on it) and its bottom is lifted at least ``lift_height`` (5 cm)
      above the table

    **Also in ``info``:** ``is_grasped``, ``dice_visible`` (the dice centre lies in the wrist camera's frustum),
    ``grasp_air`` (the gripper closed on nothing), ``lift`` (m), and ``privileged_state`` for critics and experts.

    **Reward modes:** ``normalized_dense`` / ``dense`` (reach, grasp, lift; 5 on success), ``sparse`` (success),
    ``seed`` (the real robot's table: off-sight -100, off-sight and grasp air -120, on-sight -10, on-sight and
    grasp air -30, grasped +300).

    **Waypoint mode:** ``control_mode="pd_ee_waypoint"``: each action is an end-effector target (up to 15 cm and
    0.5 rad from the current pose) tracked for ``waypoint_time`` seconds; use ``max_episode_steps`` 5 to 16.
    In the end-effector delta modes a target under the workspace floor (``s2r.contract.FLOOR_Z``: the fingertips
    1 mm above the table) is raised to it, and one beyond the arm's reach (``contract.REACH``) is pulled in.
    """

    SUPPORTED_ROBOTS = ["kinova_gen3"]
    SUPPORTED_OBS_MODES = OBS_MODES
    SUPPORTED_REWARD_MODES = REWARD_MODES
    agent: KinovaGen3

    lift_height = 0.05
    table_height = contract.TABLE_Z  # the robot base sits on the table top
    spawn_center = (0.50, -0.025)  # between the tcp (x 0.47) and the wrist camera (x 0.526) in the rest pose
    privileged_dim = len(contract.PRIV)

    def __init__(
        self,
        *args,
        robot_uids: str = "kinova_gen3",
        robot_init_qpos_noise: float = 0.02,
        dice_size: float = contract.DICE_EDGE_M,
        spawn_half_size: float = 0.05,
        waypoint_time: float = EnvConfig.waypoint_time,
        randomization=None,
        **kwargs,
    ):
        if robot_uids not in self.SUPPORTED_ROBOTS:
            raise ValueError(f"GraspDice-v1: unknown robot {robot_uids!r}; supported: {', '.join(self.SUPPORTED_ROBOTS)}")
        obs_mode, reward_mode = kwargs.get("obs_mode"), kwargs.get("reward_mode")
        if obs_mode is not None and obs_mode not in OBS_MODES:
            raise ValueError(f"GraspDice-v1: unknown obs_mode {obs_mode!r}; supported: {', '.join(OBS_MODES)}")
        if reward_mode is not None and reward_mode not in REWARD_MODES:
            raise ValueError(f"GraspDice-v1: unknown reward_mode {reward_mode!r}; supported: {', '.join(REWARD_MODES)}")
        if not 0.016 <= dice_size <= 0.025:
            raise ValueError(f"GraspDice-v1: dice_size {dice_size} m is outside a real dice's 0.016-0.025 m")
        if not 0.05 <= waypoint_time <= 2.0:
            raise ValueError(f"GraspDice-v1: waypoint_time {waypoint_time} s must be within 0.05-2.0 s")
        self.robot_init_qpos_noise = robot_init_qpos_noise
        self.spawn_half_size = spawn_half_size
        self.waypoint_time = waypoint_time
        self.waypoint_mode = kwargs.get("control_mode") == WAYPOINT_MODE
        # Per-env dice edge (m); the object randomizer changes it, applied at the next reconfiguration.
        self.dice_sizes = np.full(kwargs.get("num_envs", 1), dice_size, dtype=np.float32)
        # Domain randomization (s2r.randomizers): a profile name or file, {"profile": P, "axes": "a,b"}, a profile
        # mapping, or a RandomizerSet; None = off.
        if isinstance(randomization, (str, dict)):
            from s2r.randomizers import load_profile

            if isinstance(randomization, dict) and "profile" in randomization:
                randomization = load_profile(randomization["profile"], axes=randomization.get("axes"))
            else:
                randomization = load_profile(randomization)
        self.randomizer = randomization
        override = camera_override((getattr(randomization, "render", None) or {}).get("shader"))
        if override:  # a domain's render settings: the wrist camera's shader
            sensors = dict(kwargs.get("sensor_configs") or {})
            sensors["hand_camera"] = {**sensors.get("hand_camera", {}), **override}
            kwargs["sensor_configs"] = sensors
        self.episode_anchor, self.episode_index, self._scene = 0, 0, None
        super().__init__(*args, robot_uids=robot_uids, **kwargs)

    def reset(self, seed=None, options=None):
        """A seeded reset starts episode (seed, 0); the seedless resets after it (a vector env's auto-resets) are
        (seed, 1), (seed, 2), ... The scene (dice edge, distractor shapes) is a function of that key alone (see
        scene_key), so an episode's samples are the same whatever ran before it, whatever the worker count or order.
        (The physics engine's contact state is not: an evaluation builds each episode's scene afresh, s2r.evaluate.)"""
        self._seeded_reset = seed is not None
        if seed is not None:
            self.episode_anchor, self.episode_index = int(np.atleast_1d(seed)[0]), 0
        else:
            # a seedless reset is seeded from its key: ManiSkill would draw its start (joint noise, dice pose) from
            # the process's global torch RNG, whose state is this worker's whole history
            self.episode_index += 1
            seed = int(np.random.default_rng([self.episode_anchor & 0xFFFFFFFF, self.episode_index, 55]).integers(2**31))
        key = self.scene_key()
        options = dict(options or {})
        if key != self._scene:
            options["reconfigure"] = True
        self._scene = key  # before the reconfiguration: the randomizers' scene draws read it
        return super().reset(seed=seed, options=options)

    def scene_key(self) -> tuple[int, int]:
        """(seed // B, index // B), B = the object axis's reconfigure_every: the seeds of a block of B share one
        scene, and a long run of auto-resets moves to the next scene every B episodes (as ManiSkill's
        reconfiguration_freq would, but keyed by the episode instead of by the count of resets in this process).
        No scene-level randomization: one scene for every episode."""
        obj = self.randomizer.get("object") if self.randomizer is not None else None
        if obj is None or not obj.enabled:
            return (0, 0)
        b = max(1, int(obj.settings["reconfigure_every"]))
        return (self.episode_anchor // b, self.episode_index // b)

    def scene_seed(self) -> int:
        """The seed of this episode's scene draws (RandomizerSet.on_load_scene)."""
        block, sub = self._scene if self._scene is not None else (0, 0)
        return int(np.random.default_rng([block & 0xFFFFFFFF, sub, 91]).integers(2**31))

    # -------------------------------------------------------------------------- #
    # Configuration
    # -------------------------------------------------------------------------- #
    @property
    def _default_sim_config(self):
        sim_freq = 100
        control_freq = int(round(1.0 / self.waypoint_time)) if self.waypoint_mode else 20
        while sim_freq % control_freq:  # keep sim_freq a multiple of the control frequency
            sim_freq += 1
        return SimConfig(sim_freq=sim_freq, control_freq=control_freq)

    @property
    def _default_sensor_configs(self):
        return []  # the wrist camera comes with the agent (``hand_camera``)

    @property
    def _default_human_render_camera_configs(self):
        # framed on the spawn region and the lift, so a 2 cm dice spans ~6 px in the video
        pose = sapien_utils.look_at(eye=[0.85, 0.40, 0.46], target=[0.48, -0.02, 0.12])
        # 128 px: lavapipe's fill is most of a filmed frame's cost (docs/decisions.md, 2026-12-17)
        return CameraConfig("render_camera", pose, 128, 128, 0.9, 0.01, 10)

    def _load_agent(self, options: dict):
        super()._load_agent(options, sapien.Pose(p=[0, 0, self.table_height]))

    def _clear(self):
        if getattr(self, "randomizer", None) is not None and getattr(self, "scene", None) is not None:
            self.randomizer.on_clear(self)
        super()._clear()

    def _load_lighting(self, options: dict):
        self.scene.set_ambient_light([0.35, 0.35, 0.35])
        lighting = self.randomizer.get("lighting") if self.randomizer is not None else None
        if lighting is None or not lighting.enabled:  # else the randomizer's lights replace the task's
            self.scene.add_directional_light([0.3, 0.2, -1], [0.9, 0.9, 0.9], shadow=self.enable_shadow,
                                             shadow_scale=2, shadow_map_size=1024)
        if self.randomizer is not None:
            self.randomizer.on_load_lighting(self)

    def _load_scene(self, options: dict):
        # A few boxes instead of ManiSkill's table scene: its ground mesh alone is 20k triangles.
        table = self.scene.create_actor_builder()
        top_size, top_center = np.array([1.0, 1.2, 0.04]), np.array([0.35, 0.0, self.table_height - 0.02])
        table.add_box_collision(sapien.Pose(top_center), top_size / 2)
        table.add_box_visual(sapien.Pose(top_center), top_size / 2,
                             material=sapien.render.RenderMaterial(base_color=[0.55, 0.42, 0.3, 1], roughness=0.8))
        for sx in (-1, 1):
            for sy in (-1, 1):
                leg = top_center + [sx * 0.45, sy * 0.55, -0.38]
                table.add_box_visual(sapien.Pose(leg), [0.025, 0.025, 0.36],
                                     material=sapien.render.RenderMaterial(base_color=[0.3, 0.3, 0.3, 1]))
        table.initial_pose = sapien.Pose()
        self.table = table.build_kinematic(name="table")
        floor = self.scene.create_actor_builder()
        floor.add_plane_collision(sapien.Pose(p=[0, 0, -0.76], q=euler2quat(0, -np.pi / 2, 0)))
        floor.add_box_visual(sapien.Pose([0, 0, -0.77]), [3, 3, 0.01],
                             material=sapien.render.RenderMaterial(base_color=[0.62, 0.62, 0.6, 1], roughness=0.9))
        floor.initial_pose = sapien.Pose()
        self.floor = floor.build_static(name="floor")

        if self.randomizer is not None:
            self.randomizer.on_load_scene(self)
        # One dice per sub-scene so that each env can have its own size (merged into one Actor view).
        dice = []
        for i in range(self.num_envs):
            s = float(self.dice_sizes[i])
            b = self.scene.create_actor_builder()
            b.add_box_collision(half_size=[s / 2] * 3)
            b.add_visual_from_file(str(ASSET_DIR / "dice" / "dice.obj"), scale=[s] * 3)
            b.set_scene_idxs([i])
            b.initial_pose = sapien.Pose(p=[0.47, 0, s / 2])
            actor = b.build(name=f"dice-{i}")
            dice.append(actor)
            self.remove_from_state_dict_registry(actor)
        self.dice = Actor.merge(dice, name="dice")
        self.add_to_state_dict_registry(self.dice)
        self.dice_half_size = torch.as_tensor(self.dice_sizes / 2, device=self.device)
        if self.randomizer is not None:
            self.randomizer.on_scene_built(self)

    def _after_reconfigure(self, options):
        self.hand_camera = self.scene.sensors["hand_camera"]

    # -------------------------------------------------------------------------- #
    # Episode
    # -------------------------------------------------------------------------- #
    def _initialize_episode(self, env_idx: torch.Tensor, options: dict):
        with torch.device(self.device):
            b = len(env_idx)
            qpos = torch.as_tensor(self.agent.keyframes["rest"].qpos, dtype=torch.float32).repeat(b, 1)
            qpos[:, :7] += torch.randn((b, 7)) * self.robot_init_qpos_noise
            self.agent.reset(qpos)
            self.agent.robot.set_pose(sapien.Pose(p=[0, 0, self.table_height]))

            # the spawn's random numbers (the object axis, when on, places the dice again from its own stream)
            ox, oy = torch.rand(b), torch.rand(b)
            yaw, face = torch.rand(b) * 2 * np.pi, torch.randint(0, 6, (b,))
            self.dice_start_z = getattr(self, "dice_start_z", torch.zeros(self.num_envs))
        for k, i in enumerate(env_idx.tolist()):
            offset = ((float(ox[k]) * 2 - 1) * self.spawn_half_size, (float(oy[k]) * 2 - 1) * self.spawn_half_size)
            self.place_dice(i, offset, float(yaw[k]), int(face[k]))
        if self.randomizer is not None:
            self.randomizer.on_episode_start(self, env_idx)

    def place_dice(self, i: int, offset: tuple[float, float], yaw: float, face: int) -> None:
        """The one place the dice is put down in env ``i``: ``offset`` (m) from ``spawn_center``, resting on the
        table with ``face`` (0-5) up, turned by ``yaw`` (rad) about z, at rest."""
        half = float(self.dice_half_size[i])
        z = self.table_height + half
        pose = sapien.Pose(p=[self.spawn_center[0] + offset[0], self.spawn_center[1] + offset[1], z],
                           q=face_quat(yaw, face))
        objs = self.dice._objs
        ent = objs[i] if len(objs) > 1 else objs[0]
        ent.set_pose(pose)
        body = ent.find_component_by_type(sapien.physx.PhysxRigidDynamicComponent)
        body.set_linear_velocity([0, 0, 0])
        body.set_angular_velocity([0, 0, 0])
        self.dice_start_z[i] = z

    def _step_action(self, action):
        if self.randomizer is not None and action is not None and not isinstance(action, dict):
            action = self.randomizer.on_action(self, torch.as_tensor(action, device=self.device, dtype=torch.float32))
        if action is not None and not isinstance(action, dict) and self.control_mode in FLOORED_MODES:
            action = self.keep_above_floor(torch.as_tensor(action, device=self.device, dtype=torch.float32))
        return super()._step_action(action)

    floor_z = contract.FLOOR_Z
    """The lowest height (world z) a commanded tcp target may have."""

    def keep_above_floor(self, action: torch.Tensor) -> torch.Tensor:
        """The workspace limits on the normalized action: the tcp's target is not under ``floor_z`` nor beyond
        the reach (the same function ``policy.pt`` applies on the robot)."""
        bound = float(contract.EE_BOUNDS[self.control_mode][0])
        out = action.reshape(-1, action.shape[-1])
        out = keep_in_workspace(out, self.agent.tcp_pose.p.to(out.device), bound, contract.FLOOR_Z, contract.REACH)
        return out.reshape(action.shape)

    def _before_control_step(self):
        if self.randomizer is not None:
            self.randomizer.on_step(self)

    # -------------------------------------------------------------------------- #
    # Filming (s2r eval --video): frames inside each waypoint, not one per decision
    # -------------------------------------------------------------------------- #
    def film(self, fps: float) -> None:
        """Collect ``fps`` frames per simulated second into ``film_frames``: the wrist camera as the policy sees it
        (its sensor model included) and the third-person render camera, rendered between the sim steps of each
        waypoint; 0 stops. A frame at the end of a waypoint, where the policy's own observation is rendered next,
        has ``None`` for its wrist view: the caller puts that observation in (the frame the policy decided on,
        and one wrist render fewer)."""
        self._film_every = max(1, round(self.sim_freq / fps)) if fps else 0
        self._film_count, self.film_frames = 0, []

    def film_frame(self, render_wrist: bool = True) -> None:
        """One frame into ``film_frames``; ``render_wrist=False`` leaves its wrist view ``None`` (the caller puts the
        observation rendered at the same instant in)."""
        wrist = None
        if render_wrist:
            # the sensor model's noise for this frame leaves the episode's own draws untouched
            with self.randomizer.streams_kept() if self.randomizer is not None else contextlib.nullcontext():
                wrist = self._get_obs_sensor_data()["hand_camera"]["rgb"][0].cpu().numpy()
        third = self.render_rgb_array("render_camera")[0].cpu().numpy()
        self.film_frames.append((wrist, third))

    def _after_simulation_step(self):
        if getattr(self, "_film_every", 0):
            self._film_count += 1
            if self._film_count % self._film_every == 0:
                # at the waypoint's end the observation comes next: its frame is the wrist view
                self.film_frame(render_wrist=self._film_count % self._sim_steps_per_control != 0)

    def _get_obs_sensor_data(self, apply_texture_transforms: bool = True) -> dict:
        data = super()._get_obs_sensor_data(apply_texture_transforms)
        if self.randomizer is not None and "rgb" in data.get("hand_camera", {}):
            rgb = data["hand_camera"]["rgb"]  # the camera's image-level sensor model, after rendering
            data["hand_camera"]["rgb"] = torch.as_tensor(self.randomizer.on_rgb(self, rgb.cpu().numpy().copy()),
                                                         device=rgb.device)
        return data

    # -------------------------------------------------------------------------- #
    # Evaluation and reward
    # -------------------------------------------------------------------------- #
    def dice_in_camera(self) -> torch.Tensor:
        """Whether the dice centre projects inside the wrist camera's image and lies in front of it."""
        cam = self.agent.camera_link.pose * Pose.create(OPTICAL_TO_SAPIEN)
        rel = cam.inv() * self.dice.pose  # dice in the SAPIEN camera frame: x forward, y left, z up
        p = rel.p
        rc = self.hand_camera.camera._render_cameras[0]
        tan_y = float(np.tan(rc.fovy / 2))
        tan_x = float(np.tan(rc.fovx / 2))
        ahead = p[:, 0] > 0.02
        x = p[:, 0].clamp(min=1e-6)
        return ahead & (p[:, 1].abs() <= tan_x * x) & (p[:, 2].abs() <= tan_y * x)

    def evaluate(self):
        # no step since the reset: the contact buffer still holds the last episode's final step
        is_grasped = self.agent.is_grasping(self.dice) & (self.elapsed_steps > 0)
        lift = self.dice.pose.p[:, 2] - self.dice_start_z.to(self.device)
        lifted = lift >= self.lift_height
        # "grasp air": the fingers closed to less than half the dice without holding it
        grasp_air = (self.agent.gripper_opening() < self.dice_half_size) & ~is_grasped
        info = {
            "success": is_grasped & lifted,
            "is_grasped": is_grasped,
            "lift": lift,
            "dice_visible": self.dice_in_camera(),
            "grasp_air": grasp_air,
            "privileged_state": self.privileged_state(is_grasped),
        }
        if self.randomizer is not None:
            info["randomization"] = self.randomizer.info(self)
        return info

    def privileged_state(self, is_grasped: torch.Tensor) -> torch.Tensor:
        """What a critic or an expert may know and the actor may not (contract.PRIV): dice pose, tcp->dice, dice
        size, grasp, gripper opening, the share of the episode left."""
        tcp_to_dice = self.dice.pose.p - self.agent.tcp_pose.p
        limit = getattr(self.spec, "max_episode_steps", None) or EnvConfig.max_episode_steps
        time_left = (1.0 - self.elapsed_steps.float() / limit).clamp(0.0, 1.0)
        return torch.cat([
            self.dice.pose.raw_pose, tcp_to_dice, 2 * self.dice_half_size[:, None].float(),
            is_grasped[:, None].float(), self.agent.gripper_opening()[:, None], time_left[:, None],
        ], dim=1)

    def _get_obs_extra(self, info: dict):
        obs = dict(tcp_pose=self.agent.tcp_pose.raw_pose, gripper_opening=self.agent.gripper_opening()[:, None])
        if self.obs_mode_struct.use_state:
            obs.update(dice_pose=self.dice.pose.raw_pose, tcp_to_dice_pos=self.dice.pose.p - self.agent.tcp_pose.p,
                       is_grasped=info["is_grasped"])
        return obs

    def compute_dense_reward(self, obs: Any, action: torch.Tensor, info: dict):
        tcp_to_dice = torch.linalg.norm(self.dice.pose.p - self.agent.tcp_pose.p, axis=1)
        reward = 1 - torch.tanh(10 * tcp_to_dice)
        is_grasped = info["is_grasped"].float()
        reward = reward + is_grasped
        reward = reward + 2 * is_grasped * (info["lift"] / self.lift_height).clamp(0, 1)
        reward = reward - 0.5 * info["grasp_air"].float()
        reward[info["success"]] = 5.0
        return reward

    def compute_normalized_dense_reward(self, obs: Any, action: torch.Tensor, info: dict):
        return self.compute_dense_reward(obs=obs, action=action, info=info) / 5.0

    def compute_seed_reward(self, obs: Any, action: torch.Tensor, info: dict):
        visible, air, grasped = info["dice_visible"], info["grasp_air"], info["is_grasped"]
        r = torch.where(visible, SEED_REWARDS["on_sight"], SEED_REWARDS["off_sight"])
        r = torch.where(visible & air, SEED_REWARDS["on_sight_air"], r)
        r = torch.where(~visible & air, SEED_REWARDS["off_sight_air"], r)
        return torch.where(grasped, SEED_REWARDS["grasped"], r).to(torch.float32)

    def get_reward(self, obs: Any, action: torch.Tensor, info: dict):
        if self._reward_mode == "seed":
            return self.compute_seed_reward(obs=obs, action=action, info=info)
        return super().get_reward(obs=obs, action=action, info=info)


# Which face is up: (roll, pitch) tilts that put each of the six faces on top, before the yaw about z.
FACE_TILTS = [(0, 0), (np.pi, 0), (np.pi / 2, 0), (-np.pi / 2, 0), (0, np.pi / 2), (0, -np.pi / 2)]


def face_quat(yaw: float, face: int) -> np.ndarray:
    """wxyz quaternion of a dice resting with ``face`` (0-5) up, turned by ``yaw`` about z."""
    roll, pitch = FACE_TILTS[face]
    return _quat_zyx(torch.tensor([yaw]), torch.tensor([float(pitch)]), torch.tensor([float(roll)]))[0].numpy()


def _quat_zyx(yaw: torch.Tensor, pitch: torch.Tensor, roll: torch.Tensor) -> torch.Tensor:
    """wxyz quaternion of R = Rz(yaw) Ry(pitch) Rx(roll)."""
    cy, sy = torch.cos(yaw / 2), torch.sin(yaw / 2)
    cp, sp = torch.cos(pitch / 2), torch.sin(pitch / 2)
    cr, sr = torch.cos(roll / 2), torch.sin(roll / 2)
    return torch.stack([
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ], dim=1)
