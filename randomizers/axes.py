"""The five axes: texture, lighting, camera (mounting, intrinsics, sensor model), object, dynamics.

Texture, lighting and camera changes are applied to the running scene at reset (no rebuild): materials get new
textures and values, pre-made lights are re-aimed, re-coloured or switched off, the camera's local pose and FOV
are set. The dice's size and the distractors' sizes change collision shapes, so they are drawn at
reconfiguration (``reconfigure_every`` episodes, see the object axis).
"""

from __future__ import annotations

import cv2
import numpy as np
import sapien
import torch

from .core import Randomizer, Range
from .textures import PATTERNS, dice_atlas, kelvin_to_rgb, procedural


def _materials(entity_or_actor) -> list:
    objs = getattr(entity_or_actor, "_objs", [entity_or_actor])
    out = []
    for obj in objs:
        ent = getattr(obj, "entity", obj)
        body = ent.find_component_by_type(sapien.render.RenderBodyComponent)
        if body is None:
            continue
        for shape in body.render_shapes:
            for part in shape.parts:
                out.append(part.material)
    return out


def _texture(rgba: np.ndarray) -> sapien.render.RenderTexture2D:
    return sapien.render.RenderTexture2D(np.ascontiguousarray(rgba), "R8G8B8A8Unorm", srgb=True, filter_mode="linear")


def _rgb(rng, r: Range) -> list[float]:
    return [float(x) for x in r.sample(rng, 3)]


# ------------------------------------------------------------------------------------------------------------ #
class TextureRandomizer(Randomizer):
    """Table, floor and robot paint: procedural or image textures and PBR material values."""

    name = "texture"
    defaults = dict(
        table_pattern={"choice": list(PATTERNS[:5])},
        floor_pattern={"choice": list(PATTERNS[:5])},
        color=[0.05, 0.95],
        pattern_scale=[2.0, 12.0],
        pattern_angle=[0.0, 3.1416],
        roughness=[0.3, 1.0],
        metallic=[0.0, 0.3],
        specular=[0.0, 0.7],
        robot_grey=[0.45, 0.95],
        robot_tint=[-0.06, 0.06],
        texture_size=128,
        image_dir="",
    )

    def on_scene_built(self, env):
        self._table = _materials(env.table)[:1]  # the top; legs stay
        self._floor = _materials(env.floor)
        links = env.agent.robot.links
        self._robot = [m for link in links if link.name not in ("left_inner_finger", "right_inner_finger")
                       for m in _materials(link) if m.base_color[0] > 0.5]  # the grey shells, not the dark rings

    def sample(self, rng):
        r = self.ranges
        out = {}
        for surf in ("table", "floor"):
            out[f"{surf}_pattern"] = str(r[f"{surf}_pattern"].sample(rng))
            out[f"{surf}_colors"] = [_rgb(rng, r["color"]), _rgb(rng, r["color"])]
            out[f"{surf}_scale"] = float(r["pattern_scale"].sample(rng))
            out[f"{surf}_angle"] = float(r["pattern_angle"].sample(rng))
            out[f"{surf}_seed"] = int(rng.integers(2**31))
        for k in ("roughness", "metallic", "specular"):
            out[k] = float(r[k].sample(rng))
        g, t = float(r["robot_grey"].sample(rng)), _rgb(rng, r["robot_tint"])
        out["robot_rgb"] = [float(np.clip(g + x, 0, 1)) for x in t]
        return out

    def apply(self, env, i, p):
        size = self.settings["texture_size"]
        for surf, mats in (("table", self._table), ("floor", self._floor)):
            tex = _texture(procedural(p[f"{surf}_pattern"], *p[f"{surf}_colors"], p[f"{surf}_scale"],
                                      p[f"{surf}_angle"], p[f"{surf}_seed"], size, self.settings["image_dir"]))
            for m in _scene_slice(mats, env, i):
                m.set_base_color_texture(tex)
                m.set_base_color([1, 1, 1, 1])
                m.set_roughness(p["roughness"])
                m.set_metallic(p["metallic"])
                m.set_specular(p["specular"])
        for m in _scene_slice(self._robot, env, i):
            m.set_base_color(p["robot_rgb"] + [1.0])


def _scene_slice(items: list, env, i: int) -> list:
    """The items that belong to sub-scene i (lists are built scene by scene, equal parts)."""
    n = env.num_envs
    k = len(items) // n if n > 1 else len(items)
    return items[i * k:(i + 1) * k] if n > 1 else items


# ------------------------------------------------------------------------------------------------------------ #
class LightingRandomizer(Randomizer):
    """Ambient colour and intensity; directional, point and spot lights; shadows."""

    name = "lighting"
    MAX = dict(directional=2, point=2, spot=1)
    defaults = dict(
        ambient=[0.1, 0.5],
        ambient_tint=[0.85, 1.15],
        directional_count={"choice": [1, 2]},
        point_count={"choice": [0, 1, 2]},
        spot_count={"choice": [0, 1]},
        azimuth=[-3.1416, 3.1416],
        elevation=[0.5, 1.5],
        temperature=[2700.0, 7500.0],
        directional_intensity=[0.3, 1.6],
        point_intensity=[0.5, 3.0],
        spot_intensity=[1.0, 5.0],
        spot_fov=[0.5, 1.4],
        light_x=[0.0, 0.9],
        light_y=[-0.7, 0.7],
        light_z=[0.5, 1.4],
        shadow_prob=0.3,
    )

    def on_load_lighting(self, env):
        # Pre-made, switched by colour at reset; shadows are allocated now so toggling them costs no rebuild.
        # The task adds no lights of its own when this axis is on (the shader holds few directional lights);
        # removing ManiSkill-made light entities here instead corrupted memory when the scene was destroyed.
        known = []  # keep the wrappers alive while comparing: pybind returns the same object for a live one
        self._lights = {k: [] for k in self.MAX}
        for kind, n in self.MAX.items():
            for _ in range(n):
                if kind == "directional":
                    env.scene.add_directional_light([0, 0, -1], [0, 0, 0], shadow=False)
                elif kind == "point":
                    env.scene.add_point_light([0.4, 0, 1], [0, 0, 0], shadow=False)
                else:
                    env.scene.add_spot_light([0.4, 0, 1], [0, 0, -1], 0.0, 1.0, [0, 0, 0], shadow=False)
                new = [c for c in _light_components(env) if not any(c is k for k in known)]
                known.extend(new)
                self._lights[kind].append(new)  # one component per sub-scene
        # A shadow-casting light costs its shadow pass every frame on lavapipe, even switched off, so the one
        # that casts shadows is an entity added to the scene only in episodes that sample shadows.
        # A fresh entity each time: re-adding a removed light entity corrupted memory once the scene was rebuilt.
        self._shadow = [[None, None, scene, False] for scene in env.scene.sub_scenes]

    @staticmethod
    def _shadow_entity():
        ent = sapien.Entity()
        light = sapien.render.RenderDirectionalLightComponent()
        light.shadow = True
        light.shadow_map_size = 256
        light.shadow_half_size = 0.6
        light.shadow_near, light.shadow_far = -5.0, 5.0
        ent.add_component(light)
        return ent, light

    def on_clear(self, env):
        # The shadow twin is ours, not ManiSkill's: left in a scene that is destroyed, freeing it later wrote
        # into freed memory (heap corruption that surfaced as segfaults in h5py after a reconfiguration).
        for ent, _, scene, added in getattr(self, "_shadow", []):
            if added:
                scene.remove_entity(ent)
        self._shadow, self._lights = [], {}

    def sample(self, rng):
        r = self.ranges
        out = dict(ambient=float(r["ambient"].sample(rng)), ambient_tint=_rgb(rng, r["ambient_tint"]))
        shadow = bool(rng.random() < self.settings["shadow_prob"])
        for kind in ("directional", "point", "spot"):
            n = min(int(r[f"{kind}_count"].sample(rng)), self.MAX[kind])
            lights = []
            for _ in range(n):
                light = dict(color=kelvin_to_rgb(float(r["temperature"].sample(rng))).tolist(),
                             intensity=float(r[f"{kind}_intensity"].sample(rng)))
                if kind == "directional":
                    az, el = float(r["azimuth"].sample(rng)), float(r["elevation"].sample(rng))
                    light["direction"] = [-np.cos(el) * np.cos(az), -np.cos(el) * np.sin(az), -np.sin(el)]
                else:
                    light["position"] = [float(r[f"light_{a}"].sample(rng)) for a in "xyz"]
                if kind == "spot":
                    light["fov"] = float(r["spot_fov"].sample(rng))
                lights.append(light)
            out[kind] = lights
        out["shadows"] = shadow
        return out

    def apply(self, env, i, p):
        scene = env.scene.sub_scenes[i]
        scene.render_system.ambient_light = [p["ambient"] * t for t in p["ambient_tint"]]
        for kind, handles in self._lights.items():
            for j, h in enumerate(handles):
                comp = _component(h, i)
                if j >= len(p[kind]):
                    comp.set_color([0, 0, 0])
                    if kind == "directional" and j == 0:
                        self._set_shadow_light(i, None)
                    continue
                light = p[kind][j]
                comp.set_color([c * light["intensity"] for c in light["color"]])
                if kind == "directional":
                    comp.set_entity_pose(sapien.Pose(q=_dir_quat(light["direction"])))
                    if j == 0:
                        self._set_shadow_light(i, light if p["shadows"] else None)
                        if p["shadows"]:
                            comp.set_color([0, 0, 0])  # the shadow-casting twin shines instead
                else:
                    target = np.array([0.5, 0.0, 0.0])
                    pos = np.array(light["position"])
                    comp.set_entity_pose(sapien.Pose(p=pos, q=_dir_quat(target - pos)))
                    if kind == "spot":
                        comp.set_outer_fov(light["fov"])


    def _set_shadow_light(self, i: int, light) -> None:
        slot = self._shadow[i] if len(self._shadow) > 1 else self._shadow[0]
        ent, comp, scene, added = slot
        if light is None:
            if added:
                scene.remove_entity(ent)
                slot[:] = [None, None, scene, False]
            return
        if not added:
            ent, comp = self._shadow_entity()
        comp.set_color([c * light["intensity"] for c in light["color"]])
        ent.set_pose(sapien.Pose(q=_dir_quat(light["direction"])))
        if not added:
            scene.add_entity(ent)
            slot[:] = [ent, comp, scene, True]


def _light_components(env) -> list:
    out = []
    for scene in env.scene.sub_scenes:
        for e in scene.entities:
            c = e.find_component_by_type(sapien.render.RenderLightComponent)
            if c is not None:
                out.append(c)
    return out


def _component(handle: list, i: int):
    return handle[i] if len(handle) > 1 else handle[0]


def _dir_quat(direction) -> np.ndarray:
    """Quaternion turning a light's +x axis (SAPIEN's light direction) onto ``direction``."""
    d = np.asarray(direction, float)
    d = d / np.linalg.norm(d)
    x = np.array([1.0, 0.0, 0.0])
    axis = np.cross(x, d)
    s, c = np.linalg.norm(axis), float(np.dot(x, d))
    if s < 1e-8:
        return np.array([1.0, 0, 0, 0]) if c > 0 else np.array([0.0, 0, 0, 1])
    axis /= s
    ang = np.arctan2(s, c)
    return np.array([np.cos(ang / 2), *(axis * np.sin(ang / 2))])


# ------------------------------------------------------------------------------------------------------------ #
class CameraRandomizer(Randomizer):
    """Wrist camera mounting offset and FOV, and an image-level sensor model on each rendered frame."""

    name = "camera"
    defaults = dict(
        offset_xyz=[-0.01, 0.01],
        offset_rpy=[-0.05, 0.05],
        fov_delta=[-0.052, 0.052],  # the vision module's published +/-3 degrees
        exposure={"loguniform": [0.7, 1.4]},
        gamma=[0.8, 1.25],
        white_balance=[0.9, 1.1],
        noise_std=[0.0, 0.03],
        blur_sigma=[0.0, 0.8],
        jpeg_prob=0.5,
        jpeg_quality=[40.0, 95.0],
    )

    def on_scene_built(self, env):
        self._base = None

    def _cams(self, env):
        cam = env.scene.sensors["hand_camera"]
        if self._base is None:
            rc = cam.camera._render_cameras[0]
            self._base = (rc.get_local_pose(), float(cam.config.fov))
        return cam.camera._render_cameras

    def sample(self, rng):
        r = self.ranges
        return dict(
            offset_xyz=_rgb(rng, r["offset_xyz"]),
            offset_rpy=_rgb(rng, r["offset_rpy"]),
            fov_delta=float(r["fov_delta"].sample(rng)),
            exposure=float(r["exposure"].sample(rng)),
            gamma=float(r["gamma"].sample(rng)),
            white_balance=_rgb(rng, r["white_balance"]),
            noise_std=float(r["noise_std"].sample(rng)),
            blur_sigma=float(r["blur_sigma"].sample(rng)),
            jpeg_quality=int(r["jpeg_quality"].sample(rng)) if rng.random() < self.settings["jpeg_prob"] else 0,
        )

    def apply(self, env, i, p):
        cams = self._cams(env)
        base_pose, base_fov = self._base
        from transforms3d.euler import euler2quat

        # offsets are in the optical frame (x right, y down, z forward), composed before the base mount pose
        off = sapien.Pose(p=p["offset_xyz"], q=euler2quat(*p["offset_rpy"]))
        rc = cams[i] if len(cams) > 1 else cams[0]
        rc.set_local_pose(off * base_pose)
        rc.set_fovy(base_fov + p["fov_delta"], compute_x=True)

    def on_rgb(self, rgb, p, rng):
        if not p:
            return rgb
        x = rgb.astype(np.float32) / 255.0
        x = x * p["exposure"] * np.asarray(p["white_balance"], np.float32)[None, None]
        x = np.clip(x, 0, 1) ** (1.0 / p["gamma"])
        if p["blur_sigma"] > 0.3:
            x = cv2.GaussianBlur(x, (0, 0), p["blur_sigma"])
        if p["noise_std"] > 0:
            x = x + rng.normal(0, p["noise_std"], x.shape).astype(np.float32)
        out = np.clip(x * 255 + 0.5, 0, 255).astype(np.uint8)
        if p["jpeg_quality"]:
            ok, buf = cv2.imencode(".jpg", out[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, p["jpeg_quality"]])
            out = cv2.imdecode(buf, cv2.IMREAD_COLOR)[..., ::-1]
        return out


# ------------------------------------------------------------------------------------------------------------ #
DISTRACTOR_SHAPES = ("box", "sphere", "cylinder", "capsule")


class ObjectRandomizer(Randomizer):
    """The dice (size, mass, friction, colours, spawn pose) and 0-N distractor objects."""

    name = "object"
    defaults = dict(
        dice_size=[0.016, 0.025],
        mass={"loguniform": [0.003, 0.012]},
        friction=[0.4, 1.2],
        spawn_x=[-0.05, 0.05],
        spawn_y=[-0.05, 0.05],
        yaw=[0.0, 6.2832],
        body_rgb=[0.45, 1.0],
        pip_rgb=[0.0, 0.3],
        inverted_prob=0.25,
        distractors={"choice": [0, 1, 2, 3, 4]},
        distractor_size=[0.012, 0.03],
        distractor_rgb=[0.0, 1.0],
        distractor_min_dist=0.045,
        distractor_spread=0.12,
        reconfigure_every=25,
    )

    def on_load_scene(self, env, rng):
        r = self.ranges
        env.dice_sizes[:] = r["dice_size"].sample(rng, env.num_envs)
        n = int(max(r["distractors"].choices)) if r["distractors"].dist == "choice" else int(r["distractors"].high)
        self._distractors = []
        self._distractor_half = []
        for k in range(n):
            kind = DISTRACTOR_SHAPES[k % len(DISTRACTOR_SHAPES)]
            s = float(r["distractor_size"].sample(rng)) / 2
            b = env.scene.create_actor_builder()
            mat = sapien.render.RenderMaterial(base_color=[0.5, 0.5, 0.5, 1])
            if kind == "box":
                b.add_box_collision(half_size=[s, s * 1.3, s]); b.add_box_visual(half_size=[s, s * 1.3, s], material=mat)
            elif kind == "sphere":
                b.add_sphere_collision(radius=s); b.add_sphere_visual(radius=s, material=mat)
            elif kind == "cylinder":
                pose = sapien.Pose(q=[0.7071068, 0, 0.7071068, 0])  # upright
                b.add_cylinder_collision(pose, radius=s, half_length=s * 1.2)
                b.add_cylinder_visual(pose, radius=s, half_length=s * 1.2, material=mat)
            else:
                b.add_capsule_collision(radius=s * 0.7, half_length=s); b.add_capsule_visual(radius=s * 0.7, half_length=s, material=mat)
            b.initial_pose = sapien.Pose(p=[3 + k, 3, -0.7])
            self._distractors.append(b.build(name=f"distractor-{k}"))
            half_z = {"box": s, "sphere": s, "cylinder": s * 1.2, "capsule": s * 0.7}[kind]
            self._distractor_half.append(half_z)

    def on_scene_built(self, env):
        self._dice_mats = _materials(env.dice)
        self._dice_bodies = [o.find_component_by_type(sapien.physx.PhysxRigidDynamicComponent) for o in env.dice._objs]

    def sample(self, rng):
        r = self.ranges
        body, pips = _rgb(rng, r["body_rgb"]), _rgb(rng, r["pip_rgb"])
        inverted = bool(rng.random() < self.settings["inverted_prob"])  # a dark dice with light pips
        n = int(r["distractors"].sample(rng))
        n = min(n, len(self._distractors))
        d = dict(
            mass=float(r["mass"].sample(rng)), friction=float(r["friction"].sample(rng)),
            spawn_xy=[float(r["spawn_x"].sample(rng)), float(r["spawn_y"].sample(rng))],
            yaw=float(r["yaw"].sample(rng)), face=int(rng.integers(6)),
            body_rgb=body, pip_rgb=pips, inverted=inverted, distractors=n,
            distractor_xy=[], distractor_rgb=[],
        )
        for _ in range(n):
            for _try in range(20):  # keep clear of the dice
                xy = (rng.uniform(-1, 1, 2) * self.settings["distractor_spread"]).tolist()
                if np.hypot(xy[0] - d["spawn_xy"][0], xy[1] - d["spawn_xy"][1]) >= self.settings["distractor_min_dist"]:
                    break
            d["distractor_xy"].append([float(v) for v in xy])
            d["distractor_rgb"].append(_rgb(rng, r["distractor_rgb"]))
        return d

    def apply(self, env, i, p):
        body = self._dice_bodies[i] if len(self._dice_bodies) > 1 else self._dice_bodies[0]
        body.mass = p["mass"]
        for shape in body.collision_shapes:
            mat = shape.physical_material
            mat.static_friction = p["friction"]
            mat.dynamic_friction = p["friction"] * 0.9
        env.place_dice(i, p["spawn_xy"], p["yaw"], p["face"])  # the task owns the placement, this axis the numbers
        cx, cy = env.spawn_center
        body, pips = (p["pip_rgb"], p["body_rgb"]) if p["inverted"] else (p["body_rgb"], p["pip_rgb"])
        tex = _texture(dice_atlas(body, pips))
        for m in _scene_slice(self._dice_mats, env, i):
            m.set_base_color_texture(tex)
        for k, actor in enumerate(self._distractors):
            if k < p["distractors"]:
                x, y = p["distractor_xy"][k]
                pose = sapien.Pose(p=[cx + x, cy + y, env.table_height + self._distractor_half[k] + 1e-3])
                for m in _scene_slice(_materials(actor), env, i):
                    m.set_base_color(p["distractor_rgb"][k] + [1.0])
            else:
                pose = sapien.Pose(p=[3 + k, 3, -0.7])  # parked on the floor, out of sight
            _set_pose(actor, i, pose)


def _set_pose(actor, i, pose: sapien.Pose) -> None:
    objs = actor._objs
    ent = objs[i] if len(objs) > 1 else objs[0]
    ent.set_pose(pose)
    comp = ent.find_component_by_type(sapien.physx.PhysxRigidDynamicComponent)
    if comp is not None and not comp.kinematic:
        comp.set_linear_velocity([0, 0, 0])
        comp.set_angular_velocity([0, 0, 0])


# ------------------------------------------------------------------------------------------------------------ #
class DynamicsRandomizer(Randomizer):
    """Joint drive stiffness, damping and friction; gripper force; action noise and one-step latency."""

    name = "dynamics"
    defaults = dict(
        stiffness_scale={"loguniform": [0.7, 1.4]},
        damping_scale={"loguniform": [0.7, 1.4]},
        joint_friction=[0.0, 0.1],
        gripper_force_scale=[0.6, 1.2],
        action_noise_std=[0.0, 0.03],
        latency_prob=[0.0, 0.15],
    )

    def on_scene_built(self, env):
        self._prev_action = [None] * env.num_envs  # per env: the last executed command (latency)

    def sample(self, rng):
        return {k: float(r.sample(rng)) for k, r in self.ranges.items()}

    def apply(self, env, i, p):
        """Drive properties of env ``i``'s joints only (each sub-scene's articulation is its own)."""
        agent = env.agent
        arm = agent.controllers[agent.control_mode].controllers["arm"].config
        grip = agent.controllers[agent.control_mode].controllers["gripper"].config
        n = len(agent.arm_joint_names)
        st = np.broadcast_to(arm.stiffness, n) * p["stiffness_scale"]
        da = np.broadcast_to(arm.damping, n) * p["damping_scale"]
        fl = np.broadcast_to(arm.force_limit, n)
        joints = {j.name: _scene_joint(j, i) for j in agent.robot.active_joints}
        for k, name in enumerate(agent.arm_joint_names):
            joints[name].set_drive_properties(float(st[k]), float(da[k]), float(fl[k]))
            joints[name].friction = p["joint_friction"]
        for name in agent.gripper_joint_names:
            joints[name].set_drive_properties(grip.stiffness, grip.damping, grip.force_limit * p["gripper_force_scale"])
        self._prev_action[i] = None

    def on_action(self, env, action: torch.Tensor, params: list[dict], rng: list) -> torch.Tensor:
        """Noise on the normalized action, and with ``latency_prob`` the previous command is executed instead (in
        waypoint mode: the previous target, i.e. hold)."""
        out = action.clone()
        for i, p in enumerate(params):
            if not p:
                continue
            a = out[i] if out.ndim > 1 else out
            noise = torch.as_tensor(rng[i].normal(0, p["action_noise_std"], a.shape[-1]), dtype=a.dtype)
            late = rng[i].random() < p["latency_prob"]
            if late and self._prev_action[i] is not None:
                prev = self._prev_action[i]
                if getattr(env, "waypoint_mode", False):
                    # a waypoint is a pose target: a late robot keeps tracking the previous one, reached by now, so
                    # it holds (and keeps the previous grip). Re-applying the previous *delta* from the new pose
                    # ran a 5 cm slide twice and shoved the dice away
                    a.zero_()
                    a[-1] = prev[-1]
                else:
                    a.copy_(prev)
            a.add_(noise.to(a.device))
        for i in range(len(params)):
            self._prev_action[i] = (action[i] if action.ndim > 1 else action).clone()
        return out


def _scene_joint(joint, i: int):
    """The physx joint of sub-scene ``i`` behind ManiSkill's merged joint view."""
    objs = joint._objs
    return objs[i] if len(objs) > 1 else objs[0]


AXES = {cls.name: cls for cls in (TextureRandomizer, LightingRandomizer, CameraRandomizer, ObjectRandomizer,
                                  DynamicsRandomizer)}
