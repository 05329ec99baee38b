"""GraspDice-v1 and the Kinova Gen3 agent on the real simulator."""

import gymnasium as gym
import numpy as np
import pytest
import sapien
import torch

import s2r.tasks  # noqa: F401  (registers GraspDice-v1)
from s2r.tasks import DiceExpert
from s2r.tasks.grasp_dice import SEED_REWARDS
from s2r.contract import HAND_CAMERA_FOVY
from s2r.tasks.kinova_gen3 import KinovaGen3


def make(**kw):
    kw.setdefault("obs_mode", "rgb")
    return gym.make("GraspDice-v1", **kw)


# ---------------------------------------------------------------------------------------------- agent
@pytest.fixture(scope="module")
def gen3():
    """The agent's articulation as ManiSkill loads it (base at the origin)."""
    env = make(obs_mode="state")
    yield env.unwrapped.agent.robot
    env.close()


def link_pose(robot, q, name):
    robot.set_qpos(torch.as_tensor(np.asarray(q, dtype=np.float32))[None])
    return robot.links_map[name].pose.sp


def test_gen3_joints_links_limits(gen3):
    joints = gen3.get_active_joints()
    assert [j.name for j in joints][:7] == [f"joint_{i}" for i in range(1, 8)]
    limits = {j.name: j._objs[0].get_limits()[0] for j in joints}
    for name, lim in (("joint_2", 2.41), ("joint_4", 2.66), ("joint_6", 2.23)):
        assert limits[name] == pytest.approx([-lim, lim], abs=1e-5)
    for name in ("joint_1", "joint_3", "joint_5", "joint_7"):
        assert np.isinf(limits[name]).all(), f"{name} should be continuous"
    stroke = limits["left_finger_joint"][1] + limits["right_finger_joint"][1]
    assert stroke == pytest.approx(0.085, abs=1e-6)  # Robotiq 2F-85
    names = set(gen3.links_map)
    assert {"base_link", "shoulder_link", "half_arm_1_link", "half_arm_2_link", "forearm_link",
            "spherical_wrist_1_link", "spherical_wrist_2_link", "bracelet_link", "end_effector_link",
            "tcp", "camera_color_frame"} <= names


def test_gen3_forward_kinematics(gen3):
    # all zeros: straight up, end_effector_link 1.187 m above base_link (Kinova's published chain)
    p = link_pose(gen3, np.zeros(9), "end_effector_link").p
    assert p[2] == pytest.approx(1.187385, abs=1e-4)
    assert np.hypot(p[0], p[1]) < 0.03
    # joint_2 at 90 degrees lays the rest of the arm horizontal, pivoting at 0.28481 m
    q = np.zeros(9)
    q[1] = np.pi / 2
    p = link_pose(gen3, q, "end_effector_link").p
    assert p[2] == pytest.approx(0.15643 + 0.12838, abs=0.03)
    assert np.hypot(p[0], p[1]) == pytest.approx(1.187385 - 0.28481, abs=0.03)
    # the vision module's colour frame sits 56.4 mm off the tool axis
    cam = link_pose(gen3, np.zeros(9), "camera_color_frame").p
    ee = link_pose(gen3, np.zeros(9), "end_effector_link").p
    assert np.linalg.norm((cam - ee)[:2]) == pytest.approx(0.05639, abs=1e-4)


def test_rest_keyframe_looks_down_at_the_table(gen3):
    tcp = link_pose(gen3, KinovaGen3.keyframes["rest"].qpos, "tcp")
    assert tcp.p[2] == pytest.approx(0.25, abs=0.01)
    z_axis = tcp.to_transformation_matrix()[:3, 2]
    assert z_axis[2] < -0.99  # the gripper points straight down
    assert np.degrees(HAND_CAMERA_FOVY) == pytest.approx(34.7, abs=0.2)


# ---------------------------------------------------------------------------------------------- env
@pytest.mark.parametrize("obs_mode", ["state", "rgb", "rgbd", "rgb+segmentation"])
def test_obs_modes(obs_mode):
    env = make(obs_mode=obs_mode)
    obs, info = env.reset(seed=0)
    if obs_mode == "state":
        assert obs.ndim == 2 and obs.shape[0] == 1
    else:
        cam = obs["sensor_data"]["hand_camera"]
        assert cam["rgb"].shape == (1, 64, 64, 3) and cam["rgb"].dtype == torch.uint8
        assert ("depth" in cam) == (obs_mode == "rgbd")
        assert ("segmentation" in cam) == ("segmentation" in obs_mode)
        assert "qpos" in obs["agent"] and "tcp_pose" in obs["extra"]
    assert info["privileged_state"].shape == (1, env.unwrapped.privileged_dim)
    env.close()


def test_dice_visible_at_reset_in_pixels():
    env = make(obs_mode="rgb+segmentation")
    dice_id = env.unwrapped.dice._objs[0].per_scene_id
    for seed in range(12):
        obs, info = env.reset(seed=seed)
        assert bool(info["dice_visible"][0]), seed
        seg = obs["sensor_data"]["hand_camera"]["segmentation"][0, ..., 0]
        assert int((seg == dice_id).sum()) >= 4, f"seed {seed}: the dice covers too few pixels"
    env.close()


def test_seeded_reset_reproduces_wrist_image():
    env = make()
    a = env.reset(seed=7)[0]["sensor_data"]["hand_camera"]["rgb"].clone()
    b = env.reset(seed=8)[0]["sensor_data"]["hand_camera"]["rgb"].clone()
    c = env.reset(seed=7)[0]["sensor_data"]["hand_camera"]["rgb"].clone()
    assert torch.equal(a, c)
    assert not torch.equal(a, b)
    env.close()


def test_state_dict_roundtrip_and_nan_actions():
    env = make(obs_mode="state", control_mode="pd_ee_delta_pose")
    env.reset(seed=1)
    u = env.unwrapped
    state = u.get_state_dict()
    before = u.get_obs()
    for _ in range(5):
        env.step(env.action_space.sample())
    assert not torch.allclose(u.get_obs(), before)
    u.set_state_dict(state)
    assert torch.allclose(u.get_obs(), before, atol=1e-5)
    bad = np.full(env.action_space.shape, np.nan, dtype=np.float32)
    with pytest.raises(ValueError):
        env.step(bad)
    env.close()


def test_cpu_gym_wrapper_and_vector_env():
    from mani_skill.utils.wrappers.gymnasium import CPUGymWrapper

    env = CPUGymWrapper(make(obs_mode="state"))
    obs, _ = env.reset(seed=0)
    assert isinstance(obs, np.ndarray) and obs.ndim == 1
    obs, r, term, trunc, info = env.step(env.action_space.sample())
    assert isinstance(r, float) and isinstance(term, bool)
    env.close()
    venv = gym.vector.SyncVectorEnv([lambda: CPUGymWrapper(make(obs_mode="state")) for _ in range(2)])
    obs, _ = venv.reset(seed=[0, 1])
    assert obs.shape[0] == 2
    obs, r, *_ = venv.step(venv.action_space.sample())
    assert r.shape == (2,)
    venv.close()


def test_reward_modes():
    env = make(obs_mode="state", reward_mode="seed", control_mode="pd_ee_delta_pose")
    env.reset(seed=0)
    _, r, *_ = env.step(np.zeros(env.action_space.shape, np.float32))
    assert float(r) == SEED_REWARDS["on_sight"]  # sees the dice, grasps nothing
    # close the gripper on air: -30 while the dice is still in sight
    a = np.zeros(env.action_space.shape, np.float32)
    a[-1] = -1
    for _ in range(10):
        _, r, _, _, info = env.step(a)
    assert bool(info["grasp_air"][0]) and float(r) == SEED_REWARDS["on_sight_air"]
    env.close()
    for mode in ("normalized_dense", "dense", "sparse"):
        env = make(obs_mode="state", reward_mode=mode)
        env.reset(seed=0)
        _, r, *_ = env.step(env.action_space.sample())
        assert 0.0 <= float(r) <= (5.0 if mode == "dense" else 1.0)
        env.close()


@pytest.mark.parametrize("kwargs, match", [
    (dict(robot_uids="panda"), "unknown robot"),
    (dict(obs_mode="pixels"), "unknown obs_mode"),
    (dict(reward_mode="shaped"), "unknown reward_mode"),
    (dict(dice_size=0.05), "dice_size"),
])
def test_bad_arguments_are_clear(kwargs, match):
    with pytest.raises(ValueError, match=match):
        gym.make("GraspDice-v1", **kwargs)


def test_waypoint_mode_tracks_each_target_for_waypoint_time():
    env = make(obs_mode="state", control_mode="pd_ee_waypoint", waypoint_time=0.5, max_episode_steps=6)
    u = env.unwrapped
    assert u.control_freq == 2 and u.sim_freq % 2 == 0
    env.reset(seed=0)
    start = u.agent.tcp_pose.p.clone()
    a = np.zeros(env.action_space.shape, np.float32)
    a[2] = 0.5  # up by half the 15 cm bound, in one decision
    env.step(a)
    assert float(u.agent.tcp_pose.p[0, 2] - start[0, 2]) == pytest.approx(0.075, abs=0.01)
    steps = 1
    while True:
        _, _, term, trunc, _ = env.step(np.zeros(env.action_space.shape, np.float32))
        steps += 1
        if bool(term or trunc):
            break
    assert steps == 6
    env.close()


def test_workspace_floor_keeps_the_fingers_off_the_table():
    """Commanding straight down stops the tcp at the floor; from there the fingers still close on nothing."""
    env = make(obs_mode="state", control_mode="pd_ee_waypoint", max_episode_steps=8)
    u = env.unwrapped
    env.reset(seed=0)
    down = np.zeros(env.action_space.shape, np.float32)
    down[2], down[6] = -1.0, 1.0
    for _ in range(3):
        env.step(down)
    assert float(u.agent.tcp_pose.p[0, 2]) == pytest.approx(u.floor_z, abs=0.004)
    down[6] = -1.0  # close while still pushing down: the pads meet, no table friction holds them apart
    env.step(down)
    assert float(u.agent.gripper_opening()[0]) < 0.01
    env.close()


@pytest.mark.parametrize("mode, steps", [("pd_ee_waypoint", 10), ("pd_ee_delta_pose", 60)])
def test_expert_succeeds(mode, steps):
    """100 seeded episodes in waypoint mode (the training default), 20 in 20 Hz delta mode."""
    n = 100 if mode == "pd_ee_waypoint" else 20
    env = make(obs_mode="state", control_mode=mode, max_episode_steps=steps)
    expert = DiceExpert(env)
    wins = 0
    for seed in range(n):
        _, info = env.reset(seed=seed)
        # a reset after a grasp: no step since, so the last episode's contacts must not count as a grasp
        assert not bool(info["is_grasped"][0]) and not bool(info["success"][0])
        for _ in range(steps):
            _, _, term, trunc, info = env.step(expert.act())
            if bool(term or trunc):
                break
        wins += bool(info["success"][0])
    env.close()
    assert wins / n >= 0.95, f"expert success {wins}/{n}"


_PIXELS = """
import sys, numpy as np, time
t = time.time()
import s2r.tasks  # installs the table-free packs unless S2R_STOCK_SHADERS is set
from s2r.config import EnvConfig
from s2r.envs import make_env
env = make_env(EnvConfig(profile="full"), render_mode="rgb_array")
frames = []
for seed in (0, 31):
    obs, _ = env.reset(seed=seed)
    obs, *_ = env.step(env.action_space.sample() * 0)
    frames += [obs["sensor_data"]["hand_camera"]["rgb"].numpy(), np.asarray(env.render())]
np.savez(sys.argv[1], *frames)
print(f"{time.time() - t:.2f}")
"""


@pytest.mark.heavy
def test_the_table_free_shader_packs_render_the_stock_packs_pixels(tmp_path):
    """tasks/shaders.py drops SAPIEN's BRDF table (10-12 s of lavapipe per process): the wrist camera (minimal)
    and the filmed view (default) under `full` must be the stock packs' pictures to the bit."""
    import os
    import subprocess
    import sys

    from s2r.tasks import shaders

    assert shaders.install() is not None
    got = {}
    for name, extra in (("patched", {}), ("stock", {"S2R_STOCK_SHADERS": "1"})):
        r = subprocess.run([sys.executable, "-c", _PIXELS, str(tmp_path / f"{name}.npz")], capture_output=True,
                           text=True, env={**os.environ, **extra}, timeout=300)
        assert r.returncode == 0, r.stderr[-2000:]
        got[name] = np.load(tmp_path / f"{name}.npz")
    a, b = got["patched"], got["stock"]
    assert len(a.files) == 4
    for k in a.files:
        assert a[k].shape == b[k].shape and a[k].std() > 5 and np.array_equal(a[k], b[k]), k
