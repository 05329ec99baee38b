"""The camera mount read from the table plane in a depth log (s2r.deploy.mount), on depth frames ray-cast here from
a camera turned and moved by a known amount."""

import numpy as np
import pytest

from s2r import contract
from s2r.deploy.mount import mount_error


def rotation(w) -> np.ndarray:
    """The rotation of the vector ``w`` (axis times angle), by Rodrigues' formula."""
    th = np.linalg.norm(w)
    k = np.asarray(w) / th
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(th) * kx + (1 - np.cos(th)) * kx @ kx


def table_depth(tcp, omega, t, K, size=64, dice=True) -> np.ndarray:
    """The depth (m) a camera at the nominal mount turned by ``omega`` and moved by ``t`` (its optical frame) sees of
    the base's z = 0 plane, with a 2 cm dice-like patch nearer the camera in the middle."""
    R, c = contract.camera_poses(np.asarray(tcp, np.float64)[None])
    Rt, ct = R[0] @ rotation(omega), c[0] + R[0] @ np.asarray(t)
    v, u = np.mgrid[0:size, 0:size]
    rays = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u, float)], -1)
    depth = -ct[2] / (rays @ Rt.T)[..., 2]  # along the optical z: the ray's z is 1
    if dice:
        depth[26:38, 26:38] -= 0.02
    return depth


@pytest.mark.parametrize("omega, t", [((0.06, -0.04, 0.0), (0.0, 0.0, 0.012)),
                                      ((-0.08, 0.03, 0.02), (0.004, -0.003, -0.01)),
                                      ((1e-9, 0.0, 0.0), (0.0, 0.0, 0.0))])
def test_the_mount_is_read_from_the_table_plane(omega, t):
    K = contract.camera_matrix(64)
    tcps = [[0.42, 0.03, h, 0.0, 1.0, 0.0, 0.0] for h in (0.02, 0.06, 0.11)]
    r = mount_error([(table_depth(p, omega, t, K), K, np.array(p)) for p in tcps])
    assert r["tilt_rad"] == pytest.approx(omega[:2], abs=2e-3) and r["along_view_m"] == pytest.approx(t[2], abs=1e-3)
    assert r["frames"] == 3 and r["points"] > 1500  # the dice-like patch left out, the table kept


def test_no_frames_or_no_table_in_view_is_said():
    assert mount_error([])["tilt_rad"] is None and "joint state" in mount_error([])["note"]
    K = contract.camera_matrix(64)
    far = np.full((64, 64), 3.0)  # nothing near the base's z = 0
    r = mount_error([(far, K, np.array([0.42, 0.03, 0.06, 0.0, 1.0, 0.0, 0.0]))])
    assert r["tilt_rad"] is None and "too few pixels" in r["note"]
    tcp = np.array([0.42, 0.03, 0.1, 0.0, 1.0, 0.0, 0.0])
    bare = mount_error([(table_depth(tcp, (1e-9, 0, 0), (0, 0, 0), K, dice=False), K, tcp)], [(0, np.array([0.44, 0.0]))])
    assert bare["tilt_rad"] is not None and bare["across_view_m"] is None  # a grasp, but no dice in view
    assert "unread" in bare["across_note"] and "across the view (optical" not in bare["note"]


def scene_depth(tcp, omega, t, K, dice_xy, distractor_xy=None, size=64, edge=0.02) -> np.ndarray:
    """The depth (m) of the z = 0 table with a 2 cm dice's top face at ``dice_xy`` (and another object's at
    ``distractor_xy``), ray-cast from the nominal mount turned by ``omega`` and moved by ``t``."""
    R, c = contract.camera_poses(np.asarray(tcp, np.float64)[None])
    Rt, ct = R[0] @ rotation(omega), c[0] + R[0] @ np.asarray(t)
    v, u = np.mgrid[0:size, 0:size]
    rays = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u, float)], -1)
    dz = (rays @ Rt.T)[..., 2]
    depth = -ct[2] / dz
    top = (edge - ct[2]) / dz
    hit = ct[:2] + top[..., None] * (rays @ Rt.T)[..., :2]
    for xy in [dice_xy] + ([distractor_xy] if distractor_xy is not None else []):
        on = np.all(np.abs(hit - np.asarray(xy)) < edge / 2, -1)
        depth = np.where(on, top, depth)
    return depth


@pytest.mark.parametrize("omega, t", [((0.05, -0.03, 0.0), (0.015, -0.01, 0.012)),
                                      ((-0.02, 0.04, 0.0), (-0.012, 0.018, -0.008))])
def test_the_move_across_the_view_is_read_from_the_dice_where_the_grasp_closed(omega, t):
    """dice_sightings finds each grasp by its fingers' joint states and puts the dice under the tcp at the close;
    the frames before it read the camera's move across its view, a second object 5 cm away left out."""
    from s2r.deploy.mount import dice_sightings

    K, dice, other = contract.camera_matrix(64), np.array([0.46, -0.02]), np.array([0.46, 0.03])
    frames, states, times = [], [], []
    for episode in range(3):  # approaches from a little apart, so that the dice falls on other pixels
        d = 0.01 * (episode - 1)
        path = [[0.44 + d, d, 0.25], [0.45 - d, -0.01, 0.12 + d], [0.455, -0.015 + d, 0.07], [0.46, -0.02, 0.015],
                [0.46, -0.02, 0.015]]
        for k, xyz in enumerate(path):
            tcp = np.array([*xyz, 0.0, 1.0, 0.0, 0.0])
            frames.append((scene_depth(tcp, omega, t, K, dice, other), K, tcp))
            fingers = [0.0425, 0.0425] if k < len(path) - 1 else [0.0101, 0.0099]  # the last frame closed
            states.append(contract.state_vector(np.r_[np.zeros(7), fingers], tcp))
            times.append(episode * 10_000_000_000 + k * 500_000_000)
    sightings = dice_sightings(np.array(times), np.array(states), 2_000_000_000)
    assert [k for k, _ in sightings] == [0, 1, 2, 5, 6, 7, 10, 11, 12]  # above 3 cm, before each close
    assert all(np.allclose(xy, dice) for _, xy in sightings)
    r = mount_error(frames, sightings)
    assert r["across_view_m"] == pytest.approx(t[:2], abs=2e-3), r
    assert r["tilt_rad"] == pytest.approx(omega[:2], abs=2e-3) and r["along_view_m"] == pytest.approx(t[2], abs=1e-3)
    assert mount_error(frames)["across_view_m"] is None  # no grasp given: said, not guessed
    from s2r.deploy.mount import spread

    u = spread(frames, sightings, np.array(times), 2_000_000_000)  # each episode read alone
    assert u["episodes_read"] == 3 and all(v is not None and v < 0.003 for v in u["se"]), u


def test_a_mount_reading_outside_the_training_offsets_by_hand():
    from s2r.deploy.mount import outside_training, training_bounds

    full = dict(offset_xyz_m=[[-0.01, 0.01]] * 3, offset_rpy_rad=[[-0.05, 0.05]] * 3)  # export's camera_mount_json
    b = training_bounds(dict(full, offset_xyz_m=[[-0.01, 0.01], [-0.01, 0.01], [-0.002, 0.012]]))
    assert b[2] == (-0.002, 0.012) and b[0] == (-0.05, 0.05)  # along the view is offset_xyz's z
    assert outside_training([0.057, -0.01, 0.002, 0.014, -0.009], b) == ["tilt x", "across x"]
    assert outside_training([0.01, -0.01, -0.003, None, None], b) == ["along the view"]  # an unread move: not judged
    assert outside_training([0.0, 0.0, 0.011, 0.004, 0.0042], b) == []
