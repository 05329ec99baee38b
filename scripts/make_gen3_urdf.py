"""Write the Kinova Gen3 7-DoF + parallel-gripper URDF used by the ``kinova_gen3`` agent.

Kinematics, inertials and limits are Kinova's published Gen3 7-DoF description (kortex_description,
GEN3_URDF_V12 / gen3_macro.xacro); the wrist camera frame is the vision module's ``color_module`` joint.
Visuals and collisions are primitives (cylinders and boxes) so the whole robot renders with a few
thousand triangles on a CPU rasterizer; see ``scripts/bench_env.py`` for why that matters.

    python scripts/make_gen3_urdf.py   # rewrites tasks/assets/kinova_gen3/gen3_2f85.urdf
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

OUT = Path(__file__).resolve().parents[1] / "tasks" / "assets" / "kinova_gen3" / "gen3_2f85.urdf"

# (joint, parent, child, xyz, rpy, type, lower, upper, effort, velocity), from Kinova's Gen3 7-DoF URDF.
ARM = [
    ("joint_1", "base_link", "shoulder_link", (0, 0, 0.15643), (np.pi, 0, 0), "continuous", None, None, 39, 1.3963),
    ("joint_2", "shoulder_link", "half_arm_1_link", (0, 0.005375, -0.12838), (np.pi / 2, 0, 0), "revolute", -2.41, 2.41, 39, 1.3963),
    ("joint_3", "half_arm_1_link", "half_arm_2_link", (0, -0.21038, -0.006375), (-np.pi / 2, 0, 0), "continuous", None, None, 39, 1.3963),
    ("joint_4", "half_arm_2_link", "forearm_link", (0, 0.006375, -0.21038), (np.pi / 2, 0, 0), "revolute", -2.66, 2.66, 39, 1.3963),
    ("joint_5", "forearm_link", "spherical_wrist_1_link", (0, -0.20843, -0.006375), (-np.pi / 2, 0, 0), "continuous", None, None, 9, 1.2218),
    ("joint_6", "spherical_wrist_1_link", "spherical_wrist_2_link", (0, 0.00017505, -0.10593), (np.pi / 2, 0, 0), "revolute", -2.23, 2.23, 9, 1.2218),
    ("joint_7", "spherical_wrist_2_link", "bracelet_link", (0, -0.10593, -0.00017505), (-np.pi / 2, 0, 0), "continuous", None, None, 9, 1.2218),
]
# Kinova's published inertials: (mass, com, ixx, ixy, ixz, iyy, iyz, izz).
INERTIAL = {
    "base_link": (1.697, (-0.000648, -0.000166, 0.084487), 0.004622, 9e-06, 6e-05, 0.004495, 9e-06, 0.002079),
    "shoulder_link": (1.3773, (-2.3e-05, -0.010364, -0.07336), 0.00457, 1e-06, 2e-06, 0.004831, 0.000448, 0.001409),
    "half_arm_1_link": (1.1636, (-4.4e-05, -0.09958, -0.013278), 0.011088, 5e-06, 0, 0.001072, -0.000691, 0.011255),
    "half_arm_2_link": (1.1636, (-4.4e-05, -0.006641, -0.117892), 0.010932, 0, -7e-06, 0.011127, 0.000606, 0.001043),
    "forearm_link": (0.9302, (-1.8e-05, -0.075478, -0.015006), 0.008147, -1e-06, 0, 0.000631, -0.0005, 0.008316),
    "spherical_wrist_1_link": (0.6781, (1e-06, -0.009432, -0.063883), 0.001596, 0, 0, 0.001607, 0.000256, 0.000399),
    "spherical_wrist_2_link": (0.6781, (1e-06, -0.045483, -0.00965), 0.001641, 0, 0, 0.00041, -0.000278, 0.001641),
    "bracelet_link": (0.5006, (-0.000281, -0.011402, -0.029798), 0.000587, 3e-06, 3e-06, 0.000369, 0.000118, 0.000609),
}
EE_OFFSET = 0.061525  # bracelet_link -> end_effector_link, along -z, rpy (pi, 0, 0)
CAMERA_XYZ = (0.0, 0.05639, -0.00305)  # vision module color_module joint, in end_effector_link
DEPTH_XYZ = (0.0275, 0.066, -0.00305)  # vision module depth_module joint

# Robotiq 2F-85-like parallel gripper (primitives): 85 mm stroke, 42.5 mm per finger. The fingers open along
# end_effector_link's x axis, across the camera's offset (y), so the camera looks past the palm; the finger and
# tcp frames are turned 90 degrees so that, as in ManiSkill's grippers, they close along their own y axis.
GRIPPER_STROKE = 0.085
PALM_Z = 0.095  # end_effector_link -> palm face
FINGER_LEN = 0.045
TCP_Z = PALM_Z + FINGER_LEN - 0.012  # between the finger pads' centres

ACTUATOR_RADIUS = {"big": 0.046, "small": 0.036}


def fmt(v) -> str:
    return " ".join(f"{x:.6g}" for x in v)


def rpy_z_to(d: np.ndarray) -> tuple[float, float, float]:
    """rpy rotating +z onto direction d (URDF cylinders and capsules lie along z)."""
    d = d / np.linalg.norm(d)
    pitch = np.arctan2(np.hypot(d[0], d[1]), d[2])
    yaw = np.arctan2(d[1], d[0])
    return (0.0, float(pitch), float(yaw))


def inertial(name: str) -> str:
    m, c, ixx, ixy, ixz, iyy, iyz, izz = INERTIAL[name]
    return (f'    <inertial><origin xyz="{fmt(c)}" rpy="0 0 0"/><mass value="{m}"/>'
            f'<inertia ixx="{ixx}" ixy="{ixy}" ixz="{ixz}" iyy="{iyy}" iyz="{iyz}" izz="{izz}"/></inertial>\n')


def shape(kind: str, geom: str, xyz, rpy, material: str | None = None) -> str:
    mat = f'<material name="{material}"/>' if material else ""
    return f'    <{kind}><origin xyz="{fmt(xyz)}" rpy="{fmt(rpy)}"/><geometry>{geom}</geometry>{mat}</{kind}>\n'


def segment(start, end, radius, material) -> str:
    """A cylinder visual and a slightly thinner cylinder collision from start to end (link frame).

    Capsules would be cheaper for PhysX, but pinocchio's URDF parser (used by ManiSkill's IK) rejects them.
    """
    start, end = np.asarray(start, float), np.asarray(end, float)
    d = end - start
    length = float(np.linalg.norm(d))
    mid, rpy = (start + end) / 2, rpy_z_to(d)
    out = shape("visual", f'<cylinder radius="{radius}" length="{length:.6g}"/>', mid, rpy, material)
    out += shape("collision", f'<cylinder radius="{radius * 0.9:.4g}" length="{length * 0.8:.6g}"/>', mid, rpy)
    return out


def main() -> None:
    links, joints = {}, []
    links["base_link"] = inertial("base_link") + shape(
        "visual", f'<cylinder radius="{ACTUATOR_RADIUS["big"] + 0.004}" length="0.15643"/>', (0, 0, 0.0782), (0, 0, 0), "gen3_grey"
    ) + shape("collision", '<cylinder radius="0.05" length="0.15"/>', (0, 0, 0.075), (0, 0, 0))
    for i, (jn, parent, child, xyz, rpy, jtype, lo, hi, eff, vel) in enumerate(ARM):
        size = "big" if i < 4 else "small"
        r = ACTUATOR_RADIUS[size]
        body = inertial(child)
        # Each link: an actuator ring around its own joint axis, and a shell to the next joint.
        body += shape("visual", f'<cylinder radius="{r}" length="{2 * r:.4g}"/>', (0, 0, 0), (0, 0, 0), "gen3_dark")
        nxt = ARM[i + 1][3] if i + 1 < len(ARM) else (0, 0, -EE_OFFSET)
        body += segment((0, 0, 0), nxt, r * 0.92, "gen3_grey")
        links[child] = body
        limit = f'<limit effort="{eff}" velocity="{vel}"' + (f' lower="{lo}" upper="{hi}"/>' if lo is not None else "/>")
        joints.append(
            f'  <joint name="{jn}" type="{jtype}"><origin xyz="{fmt(xyz)}" rpy="{fmt(rpy)}"/>'
            f'<parent link="{parent}"/><child link="{child}"/><axis xyz="0 0 1"/>{limit}</joint>\n'
        )
    # end_effector_link carries the gripper body (a single rigid link keeps the articulation small).
    links["end_effector_link"] = (
        '    <inertial><origin xyz="0 0 0.05" rpy="0 0 0"/><mass value="0.725"/>'
        '<inertia ixx="0.0009" ixy="0" ixz="0" iyy="0.0009" iyz="0" izz="0.0005"/></inertial>\n'
        + shape("visual", '<cylinder radius="0.038" length="0.04"/>', (0, 0, 0.02), (0, 0, 0), "gen3_dark")
        + shape("visual", '<box size="0.098 0.04 0.055"/>', (0, 0, 0.0675), (0, 0, 0), "robotiq_black")
        + shape("visual", '<box size="0.024 0.03 0.018"/>', CAMERA_XYZ[:2] + (-0.012,), (0, 0, 0), "robotiq_black")
        + shape("collision", '<cylinder radius="0.038" length="0.04"/>', (0, 0, 0.02), (0, 0, 0))
        + shape("collision", '<box size="0.098 0.04 0.055"/>', (0, 0, 0.0675), (0, 0, 0))
    )
    joints.append(
        f'  <joint name="end_effector" type="fixed"><origin xyz="0 0 {-EE_OFFSET}" rpy="{np.pi} 0 0"/>'
        '<parent link="bracelet_link"/><child link="end_effector_link"/></joint>\n'
    )
    for side, sign in (("left", 1), ("right", -1)):
        name = f"{side}_inner_finger"
        links[name] = (
            '    <inertial><origin xyz="0 0 0.02" rpy="0 0 0"/><mass value="0.1"/>'
            '<inertia ixx="2e-05" ixy="0" ixz="0" iyy="2e-05" iyz="0" izz="1e-05"/></inertial>\n'
            + shape("visual", f'<box size="0.022 0.012 {FINGER_LEN}"/>', (0, sign * 0.006, FINGER_LEN / 2), (0, 0, 0), "robotiq_black")
            + shape("visual", '<box size="0.022 0.003 0.022"/>', (0, -sign * 0.0005, FINGER_LEN - 0.012), (0, 0, 0), "pad")
            + shape("collision", f'<box size="0.022 0.012 {FINGER_LEN}"/>', (0, sign * 0.006, FINGER_LEN / 2), (0, 0, 0))
        )
        joints.append(
            f'  <joint name="{side}_finger_joint" type="prismatic"><origin xyz="0 0 {PALM_Z}" rpy="0 0 {np.pi / 2}"/>'
            f'<parent link="end_effector_link"/><child link="{name}"/><axis xyz="0 {sign} 0"/>'
            f'<limit lower="0" upper="{GRIPPER_STROKE / 2}" effort="60" velocity="0.15"/></joint>\n'
        )
    for name, xyz, rpy in (
        ("tcp", (0, 0, TCP_Z), (0, 0, np.pi / 2)),
        ("camera_color_frame", CAMERA_XYZ, (np.pi, np.pi, 0)),
        ("camera_depth_frame", DEPTH_XYZ, (np.pi, np.pi, 0)),
    ):
        links[name] = ""
        joints.append(
            f'  <joint name="{name}_joint" type="fixed"><origin xyz="{fmt(xyz)}" rpy="{fmt(rpy)}"/>'
            f'<parent link="end_effector_link"/><child link="{name}"/></joint>\n'
        )
    materials = {
        "gen3_grey": (0.78, 0.78, 0.80, 1), "gen3_dark": (0.18, 0.18, 0.2, 1),
        "robotiq_black": (0.08, 0.08, 0.09, 1), "pad": (0.25, 0.25, 0.25, 1),
    }
    text = ['<?xml version="1.0"?>\n<!-- Generated by scripts/make_gen3_urdf.py; do not edit by hand. -->\n<robot name="kinova_gen3_2f85">\n']
    text += [f'  <material name="{k}"><color rgba="{fmt(v)}"/></material>\n' for k, v in materials.items()]
    for name, body in links.items():
        text.append(f'  <link name="{name}">\n{body}  </link>\n' if body else f'  <link name="{name}"/>\n')
    text += joints
    text.append("</robot>\n")
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text("".join(text))
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
