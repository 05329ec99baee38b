"""The contract between simulator and robot (s2r.contract) against the live controller, the layers that keep the
robot side free of the simulator, and the one env config the commands share."""

import json
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest

from conftest import ROOT, run_cli
from s2r import contract


def make(**kw):
    import s2r.tasks  # noqa: F401  (registers GraspDice-v1)

    kw.setdefault("obs_mode", "state")
    return gym.make("GraspDice-v1", **kw)


def test_layouts_are_named_and_sliced():
    assert len(contract.STATE) == 16 and len(contract.PRIV) == 14 and len(contract.ACTION) == 7
    assert contract.PRIV.slice("tcp_to_dice") == slice(7, 10)
    assert contract.STATE.slice("tcp_pose") == slice(9, 16)
    assert contract.STATE.index("tcp_pose.qw") == 12
    assert contract.ACTION.units() == ["m", "m", "m", "rad", "rad", "rad", "command"]
    with pytest.raises(KeyError):
        contract.PRIV.slice("nothing")


@pytest.mark.parametrize("mode", ["pd_ee_waypoint", "pd_ee_delta_pose"])
def test_controllers_are_built_from_the_contract(mode):
    """The live controller's bounds, rotation sign, gripper targets and joints are the contract's."""
    env = make(control_mode=mode)
    u = env.unwrapped
    arm = u.agent.controller.controllers["arm"].config
    grip = u.agent.controller.controllers["gripper"].config
    pos, rot = contract.EE_BOUNDS[mode]
    assert np.allclose(arm.pos_upper, pos) and np.allclose(arm.pos_lower, -pos)
    assert np.allclose(arm.rot_upper, rot) and np.allclose(arm.rot_lower, -rot)
    # ManiSkill scales rotation by rot_lower: the contract's negative sign
    assert contract.action_scale(mode)[3:6] == pytest.approx(np.broadcast_to(arm.rot_lower, 3))
    assert grip.lower == pytest.approx(contract.GRIPPER.low) and grip.upper == pytest.approx(contract.GRIPPER.high)
    assert [j.name for j in u.agent.robot.get_active_joints()] == contract.JOINTS
    assert u.floor_z == contract.FLOOR_Z
    env.close()


def test_gripper_opening_is_what_policy_json_says(bundle):
    """Drive the simulated gripper with g in {-1, -0.5, 0, 0.5, 1}; the pads settle where policy.json says."""
    meta = json.loads((bundle / "policy.json").read_text())["action"]["gripper"]
    low, high, stroke = meta["finger_target_low_m"], meta["finger_target_high_m"], meta["stroke_m"]
    env = make(control_mode="pd_ee_waypoint")
    u = env.unwrapped
    for g in (-1.0, -0.5, 0.0, 0.5, 1.0):
        env.reset(seed=0)
        a = np.zeros(7, np.float32)
        a[6] = g
        for _ in range(2):  # two 0.5 s waypoints: the finger drive settles
            env.step(a)
        said = 2 * np.clip(low + (g + 1) / 2 * (high - low), 0, stroke / 2)  # policy.json's formula
        assert said == pytest.approx(contract.GRIPPER.opening(g))
        measured = float(u.agent.gripper_opening()[0])
        assert measured == pytest.approx(said, abs=0.002), f"g={g}: pads {measured * 1000:.1f} mm, said {said * 1000:.1f}"
    assert "32.5 mm" in meta["meaning"]  # g = 0
    env.close()


def test_workspace_limits_bind_only_where_they_should():
    import torch

    from s2r.models import keep_in_workspace

    tcp = torch.tensor([[0.5, 0.0, 0.05], [0.5, 0.0, 0.3], [0.85, 0.0, 0.3]])
    a = torch.tensor([[0.0, 0.0, -1.0, 0.1, 0.2, 0.3, 1.0], [0.1, -0.2, -0.5, 0, 0, 0, -1.0],
                      [1.0, 0.0, 0.0, 0, 0, 0, 1.0]])
    out = keep_in_workspace(a, tcp, 0.15, contract.FLOOR_Z, contract.REACH)
    assert float(tcp[0, 2] + out[0, 2] * 0.15) == pytest.approx(contract.FLOOR_Z, abs=1e-6)  # raised to the floor
    assert torch.equal(out[1], a[1])  # inside the workspace: bit for bit
    assert float(torch.linalg.vector_norm(tcp[2] + out[2, :3] * 0.15)) == pytest.approx(contract.REACH, abs=1e-5)
    assert torch.equal(out[:, 3:], a[:, 3:])


def test_policy_json_states_the_workspace_and_the_layouts(bundle):
    meta = json.loads((bundle / "policy.json").read_text())
    assert meta["schema"] == "s2r.policy/2"
    assert meta["workspace"]["tcp_floor_z_m"] == pytest.approx(contract.FLOOR_Z)
    assert meta["workspace"]["reach_m"] == pytest.approx(contract.REACH)
    assert meta["observation"]["state"]["layout"] == contract.STATE.names
    assert meta["action"]["layout"] == contract.ACTION.names
    assert meta["action"]["scale_from_normalized"] == pytest.approx(contract.action_scale().tolist())
    assert meta["env"]["max_episode_steps"] == meta["max_episode_steps"] == 12
    # the dice it was trained on (full: object.dice_size), which a replay compares the log's grasped edge with
    assert meta["object"]["dice_edge_m"] == [0.016, 0.025]
    # and the camera mounts (full: +-10 mm, +-0.05 rad), which a replay compares a depth log's reading with
    assert meta["camera_mount"]["offset_xyz_m"] == [[-0.01, 0.01]] * 3
    assert meta["camera_mount"]["offset_rpy_rad"] == [[-0.05, 0.05]] * 3


def test_the_training_dice_follow_the_profile():
    from s2r.config import EnvConfig
    from s2r.export import object_json

    assert object_json(EnvConfig(profile="light"))["dice_edge_m"] == [0.018, 0.022]
    assert object_json(EnvConfig(profile="none"))["dice_edge_m"] == [contract.DICE_EDGE_M] * 2
    assert object_json(EnvConfig(profile="full", axes="texture"))["dice_edge_m"] == [contract.DICE_EDGE_M] * 2


def test_the_training_camera_mounts_follow_the_profile_component_by_component(tmp_path):
    from s2r.config import EnvConfig
    from s2r.export import camera_mount_json

    assert camera_mount_json(EnvConfig(profile="light"))["offset_rpy_rad"] == [[-0.015, 0.015]] * 3
    assert camera_mount_json(EnvConfig(profile="none"))["offset_xyz_m"] == [[0.0, 0.0]] * 3  # the axis off
    prof = tmp_path / "mount.json"  # a per-axis range: each component's own bounds, a fixed one at its value
    prof.write_text(json.dumps(dict(name="m", base="full", camera=dict(
        offset_xyz={"per_axis": [[-0.02, 0.0], {"fixed": 0.004}, [-0.01, 0.01]]}))))
    got = camera_mount_json(EnvConfig(profile=str(prof)))
    assert got["offset_xyz_m"] == [[-0.02, 0.0], [0.004, 0.004], [-0.01, 0.01]]
    assert got["offset_rpy_rad"] == [[-0.05, 0.05]] * 3


def test_bundle_forward_keeps_the_tcp_above_the_floor(bundle):
    """policy.pt applies the floor the simulator enforced in training, from the state's tcp height."""
    import torch

    m = torch.jit.load(str(bundle / "policy.pt"))
    img = torch.randint(0, 255, (8, 64, 64, 3), dtype=torch.uint8)
    state = torch.zeros(8, 16)
    state[:, contract.STATE.index("tcp_pose.x")] = 0.5
    state[:, contract.STATE.index("tcp_pose.z")] = contract.FLOOR_Z  # at the floor: no target below it
    state[:, contract.STATE.index("tcp_pose.qx")] = 1.0
    a = m(img, state)
    assert (a[:, 2] >= -1e-6).all()


def test_robot_side_imports_no_simulator():
    code = ("import sys, s2r, s2r.deploy, s2r.gap, s2r.contract, s2r.models; "
            "bad = {'mani_skill', 'sapien', 's2r.tasks', 's2r.randomizers', 's2r.envs', 's2r.train'} & set(sys.modules); "
            "assert not bad, bad")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, r.stderr[-2000:]
    # the replay command checks its inputs before torch loads (fast refusals)
    code = "import sys, s2r.cli, s2r.deploy.replay; assert 'torch' not in sys.modules, 'torch'"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, r.stderr[-2000:]


def test_import_linter_graph_holds_tasks_and_randomizers():
    """s2r.tasks and s2r.randomizers live outside s2r/ on disk; the linter's graph must still see them."""
    import grimp

    g = grimp.build_graph("s2r")
    assert {"s2r.tasks.grasp_dice", "s2r.randomizers.axes"} <= set(g.modules)
    assert "s2r.models" in g.find_modules_directly_imported_by("s2r.tasks.grasp_dice")
    r = subprocess.run([str(ROOT / ".venv" / "bin" / "lint-imports")] if (ROOT / ".venv/bin/lint-imports").exists()
                       else [sys.executable, "-m", "importlinter.cli"], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0 and "broken" not in r.stdout.split("Contracts:")[-1].replace("0 broken", ""), r.stdout[-2000:]


def test_demos_default_to_the_recipe_episode_length(tmp_path):
    """`s2r demos` records the training recipe's episodes (12 decisions) by default, the expert succeeding."""
    import s2r.tasks  # noqa: F401  (registers GraspDice-v1, whichever test this worker ran before)
    from s2r.config import EnvConfig

    r = run_cli("demos", "--out", str(tmp_path / "d"), "--episodes", "20", "--seed", "300", timeout=900)
    assert r.returncode == 0, r.stderr[-2000:]
    meta = json.loads((tmp_path / "d" / "demos.json").read_text())
    assert meta["s2r"]["env"]["max_episode_steps"] == EnvConfig().max_episode_steps == 12
    wins = [ep["expert_success"] for ep in meta["episodes"]]
    assert len(wins) == 20 and np.mean(wins) >= 0.95
    assert gym.spec("GraspDice-v1").max_episode_steps == 12


def test_replay_refuses_an_empty_log_before_loading_torch(bundle, tmp_path):
    import time

    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    t0 = time.time()
    r = run_cli("replay", "--policy", str(bundle), "--mcap", str(empty), "--out", str(tmp_path / "o"))
    dt = time.time() - t0
    assert r.returncode == 2 and "empty file" in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert dt < 4.0, f"{dt:.1f} s to refuse an empty file"  # 1.5 s on an idle machine; slack for a busy CI


def test_the_contracts_forward_kinematics_is_the_simulators_tcp_pose():
    """A robot computes the state's tcp_pose from its joint angles with contract.tcp_pose (numpy, the URDF's
    chain): the same pose the simulator reports, for random arm configurations (the quaternion with w >= 0, as
    state_vector takes it)."""
    import torch

    env = make(obs_mode="state", control_mode="pd_joint_pos")
    env.reset(seed=0)
    u = env.unwrapped
    rng = np.random.default_rng(0)
    for _ in range(20):
        q = u.agent.robot.get_qpos()[0].clone()
        q[:7] = torch.as_tensor(rng.uniform(-3.0, 3.0, 7), dtype=q.dtype)
        u.agent.robot.set_qpos(q[None])
        sim = contract.state_vector(q.numpy(), u.agent.tcp_pose.raw_pose[0].numpy())[-7:]
        fk = contract.tcp_pose(q[:7].numpy())
        assert np.allclose(sim, fk, atol=2e-6), (sim, fk)
        assert fk[3] >= 0
        # the wrist camera's optical frame from the tcp pose (the virtual loop's warp): the simulator's camera link
        rot, centre = contract.camera_poses(fk[None])
        cam = u.agent.camera_link.pose
        assert np.allclose(centre[0], cam.p[0].numpy(), atol=2e-5)
        assert np.allclose(rot[0], contract.quat_matrix(cam.q[0].numpy())[0], atol=2e-5)
    env.close()


def test_the_tcp_target_of_an_action_is_the_one_the_simulators_controller_tracks():
    """A robot turns the policy's action into a Cartesian target with contract.target_pose (numpy): the very pose
    ManiSkill's waypoint controller solves its IK for, from the tcp pose the robot computes itself, for
    translations and rotations inside and beyond the action's bounds (the rotation clipped by its norm)."""
    env = make(control_mode=contract.WAYPOINT_MODE)
    env.reset(seed=1)
    u = env.unwrapped
    scale = contract.action_scale(contract.WAYPOINT_MODE, np.float64)
    rng = np.random.default_rng(1)
    arm = u.agent.controller.controllers["arm"]
    for k in range(6):
        a = np.concatenate([rng.uniform(-0.3, 0.3, 2), [rng.uniform(0.0, 0.3)],  # up: the floor never binds
                            rng.uniform(-1.0, 1.0, 3) * (2.0 if k % 2 else 0.5), [1.0]])
        tcp = contract.tcp_pose(u.agent.robot.get_qpos()[0, :7].numpy())
        expected = contract.target_pose(tcp, a * scale)
        env.step(a.astype(np.float32))
        got = arm._target_pose.raw_pose[0].numpy()
        assert np.allclose(got[:3], expected[:3], atol=1e-5), (got, expected)
        assert abs(np.dot(got[3:], expected[3:])) > 1 - 1e-6, (got, expected)
        assert expected[3] >= 0
    env.close()
