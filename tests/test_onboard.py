"""The bundle on the robot (s2r.deploy.Onboard): a frame and a joint state in, a command out, by the replay's own
path; the log `s2r record` writes is stepped through it as a robot would run it."""

import csv
import json

import cv2
import numpy as np
import pytest

from conftest import run_cli
from s2r import contract


def _log_messages(path):
    """(CameraInfo, [(CompressedImage, JointState)]) of an `s2r record` log, read with mcap's own ROS 2 reader."""
    from mcap_ros2.reader import read_ros2_messages

    info, images, joints = None, {}, {}
    for m in read_ros2_messages(str(path)):
        if m.channel.topic.endswith("color/camera_info"):
            info = info or m.ros_msg
        elif m.channel.topic.endswith("image_raw/compressed"):
            images[m.log_time_ns] = m.ros_msg
        elif m.channel.topic == "/joint_states":
            joints[m.log_time_ns] = m.ros_msg
    return info, [(images[t], joints[t]) for t in sorted(images)]


@pytest.fixture(scope="module")
def own_log(bundle, tmp_path_factory):
    """A log of the bundle's own episodes and `s2r replay`'s actions on it."""
    d = tmp_path_factory.mktemp("onboard")
    r = run_cli("record", "--out", str(d / "own.mcap"), "--episodes", "1", "--seed", "4", "--log-size", "128",
                "--policy", str(bundle))
    assert r.returncode == 0, r.stderr[-2000:]
    # the episodes' outcomes, acted on through Onboard: the robot path's closed loop in simulation
    rec = json.loads(r.stdout.strip().splitlines()[-1])
    assert rec["driver"] == "policy" and len(rec["successes"]) == 1 and rec["success_rate"] in (0.0, 1.0)
    r = run_cli("replay", "--policy", str(bundle), "--mcap", str(d / "own.mcap"), "--out", str(d / "rep"),
                "--no-figures", "--no-virtual-loop", "--no-reaim", "--no-tta")
    assert r.returncode == 0, r.stderr[-2000:]
    with open(d / "rep" / "actions.csv") as f:
        rows = [[float(x) for x in row[2:]] for row in list(csv.reader(f))[1:]]
    (topic,) = json.loads((d / "rep" / "report.json").read_text())["files"][0]["topics"]
    return d / "own.mcap", np.array(rows), topic["gap"]["ood"]


def test_a_recorded_log_stepped_on_board_gives_the_replays_actions(bundle, own_log):
    """Each logged frame with its JointState and the log's CameraInfo, as the robot's drivers publish them: the
    action is the one `s2r replay` computed for that frame, and the tcp target is where that action sends the
    tcp from the pose the joint angles give."""
    from s2r.deploy import Onboard

    log, replayed, ood = own_log
    info, frames = _log_messages(log)
    robot = Onboard(bundle, camera_info=info)
    assert len(frames) == len(replayed) >= 3
    scores = []
    for (img, js), want in zip(frames, replayed):
        cmd = robot.step(img, js.name, js.position)
        scores.append(cmd.ood)
        assert np.allclose(cmd.action, want, atol=1e-5), (cmd.action, want)
        tcp = contract.tcp_pose(np.asarray(js.position)[:7])
        assert np.allclose(cmd.tcp_target, contract.target_pose(tcp, cmd.action))
        assert cmd.tcp_target[2] >= contract.FLOOR_Z - 1e-6  # policy.pt keeps its targets above the table
        assert cmd.opening_m == pytest.approx(float(contract.GRIPPER.opening(cmd.action[-1])))
        assert cmd.closure == pytest.approx(1 - cmd.opening_m / contract.GRIPPER.stroke)
        assert set(cmd.as_dict()["action"]) == set(contract.ACTION.names)
    assert robot.crop_note.startswith("CameraInfo")
    # each frame's OOD score, the replay's: the same scorer on the same features
    assert np.mean(scores) == pytest.approx(ood["mean"], rel=1e-4)
    assert max(scores) == pytest.approx(ood["max"], rel=1e-4)


def test_a_drivers_names_and_a_raw_array_give_the_same_command(bundle, own_log):
    """A driver that calls the joints gen3_joint_1..7 (ros2_kortex) and hands over the frame as an RGB array, not a
    message: the same state, and the same input as the frame sent as a sensor_msgs/Image."""
    from s2r.deploy import Onboard

    info, frames = _log_messages(own_log[0])
    img, js = frames[1]
    robot = Onboard(bundle, camera_info=info)
    aliases = [f"gen3_joint_{i}" for i in range(1, 8)] + ["robotiq_85_left_knuckle_joint",
                                                          "robotiq_85_right_knuckle_joint"]
    assert np.array_equal(robot.state(aliases, js.position), robot.state(js.name, js.position))
    rgb = cv2.cvtColor(cv2.imdecode(np.frombuffer(bytes(img.data), np.uint8), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
    raw = dict(encoding="rgb8", height=rgb.shape[0], width=rgb.shape[1], step=3 * rgb.shape[1], is_bigendian=0,
               data=rgb.tobytes())
    assert np.array_equal(robot.frame(rgb), robot.frame(raw))
    # only the arm's seven joints: the fingers' opening is the sim reference's mean
    arm_only = robot.state(js.name[:7], js.position[:7])
    assert np.allclose(arm_only[:7], js.position[:7]) and np.all(np.isfinite(arm_only))


def test_the_gripper_command_as_a_drivers_normalized_position():
    """g = +1 opens the pads their whole stroke (closure 0), g = 0 to 32.5 mm, and every g from the closing
    threshold down is fully closed (1), as policy.json's gripper text says."""
    grip = contract.GRIPPER
    assert grip.closure(1.0) == pytest.approx(0.0) and grip.closure(-1.0) == pytest.approx(1.0)
    assert grip.closure(0.0) == pytest.approx(1 - 0.0325 / 0.085)
    assert grip.closure(grip.command_for_opening(0.0)) == pytest.approx(1.0)


def test_bad_input_on_board_is_named_in_one_line(bundle):
    from s2r.deploy import Onboard

    robot = Onboard(bundle)
    frame = np.zeros((48, 64, 3), np.uint8)
    assert robot.frame(frame).shape == (64, 64, 3) and robot.crop_note.startswith("no CameraInfo")
    cases = [
        (lambda: robot.state(["joint_1", "joint_2"], [0.0, 0.0]), "lack one of the arm's joints"),
        (lambda: robot.frame(np.zeros((8, 8, 3), np.float32)), "pass uint8 RGB"),
        (lambda: robot.frame(dict(encoding="16UC1", height=2, width=2, step=4, is_bigendian=0, data=bytes(8))),
         "the policy takes the colour stream"),
        (lambda: Onboard(bundle, camera_info=dict(k=[0.0] * 9, width=64, height=64)), "no usable K"),
    ]
    for call, words in cases:
        with pytest.raises(ValueError, match=words) as e:
            call()
        assert "\n" not in str(e.value)
