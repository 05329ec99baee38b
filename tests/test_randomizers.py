"""Domain randomization on the real simulator: each axis changes what it should and nothing else."""

import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import sapien
import torch

import s2r.tasks  # noqa: F401  (registers GraspDice-v1)
from s2r.randomizers import ADR, AXES, ProfileError, Range, load_profile
from s2r.randomizers.adr import ADRConfig
from s2r.tasks import DiceExpert

from conftest import run_cli


def make(profile="full", axes=None, **kw):
    kw.setdefault("obs_mode", "rgb")
    return gym.make("GraspDice-v1", randomization=dict(profile=profile, axes=axes), **kw)


def sim_state(env):
    u = env.unwrapped
    shape = u.dice._objs[0].find_component_by_type(sapien.physx.PhysxRigidDynamicComponent).collision_shapes[0]
    return dict(
        dice_pose=u.dice.pose.raw_pose.clone(),
        qpos=u.agent.robot.get_qpos().clone(),
        dice_half=np.asarray(shape.half_size).copy(),
        cam_local=np.r_[u.hand_camera.camera._render_cameras[0].local_pose.p, u.hand_camera.camera._render_cameras[0].local_pose.q],
        fovy=u.hand_camera.camera._render_cameras[0].fovy,
        ambient=np.asarray(u.scene.sub_scenes[0].render_system.ambient_light).copy(),
    )


# ------------------------------------------------------------------------------------------------- ranges
def test_range_parsing_and_validation():
    assert Range.parse([1, 2], "k").dist == "uniform"
    assert Range.parse({"loguniform": [0.1, 1]}, "k").dist == "loguniform"
    r = Range.parse({"normal": [0, 1], "clip": [-0.5, 0.5]}, "k")
    x = r.sample(np.random.default_rng(0), 1000)
    assert x.min() >= -0.5 and x.max() <= 0.5
    assert Range.parse({"choice": ["a", "b"]}, "k").sample(np.random.default_rng(0)) in ("a", "b")
    assert Range.parse({"choice": [3, 0, 4]}, "k").bounds == (0, 4) and Range.parse([1, 2], "k").bounds == (1.0, 2.0)
    with pytest.raises(ProfileError, match=r"lighting.ambient: min 0.5 > max 0.1"):
        Range.parse([0.5, 0.1], "lighting.ambient")
    with pytest.raises(ProfileError, match="negative std"):
        Range.parse({"normal": [0, -1]}, "camera.gamma")
    with pytest.raises(ProfileError, match="loguniform needs min > 0"):
        Range.parse({"loguniform": [0, 1]}, "object.mass")


def test_per_axis_ranges_draw_what_the_vector_draws_and_a_fixed_component_keeps_the_rest():
    """{per_axis: [...]}: a vector's components each from its own spec, one uniform number each, so three [lo, hi]
    parts give the draws of [lo, hi] itself, and fixing a component leaves the others' draws (and the next
    parameter's) as they were: the same episode but for what was fixed."""
    vec, parts = Range.parse([-0.01, 0.01], "k"), Range.parse({"per_axis": [[-0.01, 0.01]] * 3}, "k")
    rng_a, rng_b = np.random.default_rng(7), np.random.default_rng(7)
    assert np.array_equal(vec.sample(rng_a, 3), parts.sample(rng_b, 3))
    assert rng_a.random() == rng_b.random()  # the stream after it is the same too
    fixed = Range.parse({"per_axis": [[-0.01, 0.01], {"fixed": 0.02}, {"loguniform": [0.5, 2.0]}]}, "k")
    rng_c = np.random.default_rng(7)
    x = fixed.sample(rng_c, 3)
    assert x[0] == vec.sample(np.random.default_rng(7), 3)[0] and x[1] == 0.02 and 0.5 <= x[2] <= 2.0
    assert rng_c.random() == np.random.default_rng(7).random(4)[3]  # the fixed one took its number
    assert fixed.bounds == (-0.01, 2.0) and Range.parse(fixed.to_spec(), "k").to_spec() == fixed.to_spec()
    with pytest.raises(ProfileError, match=r"camera.offset_xyz: per_axis needs a list of ranges"):
        Range.parse({"per_axis": [{"normal": [0, 1]}]}, "camera.offset_xyz")
    with pytest.raises(ProfileError, match=r"camera.offset_xyz\[1\]: min 2.0 > max 1.0"):
        Range.parse({"per_axis": [[0, 1], [2, 1]]}, "camera.offset_xyz")


def test_with_mount_fixes_what_a_table_plane_shows_and_keeps_what_it_does_not():
    """randomizers.profiles.with_mount: the tilts about optical x / y and the move along the view fixed at a depth
    log's reading; the turn about the view, the move across it and the sensor model as the profile draws them."""
    from s2r.randomizers.profiles import with_mount

    cam = load_profile(with_mount("full", (0.03, -0.01), 0.015)).get("camera")
    xyz, rpy = cam.ranges["offset_xyz"], cam.ranges["offset_rpy"]
    assert [p.to_spec() for p in rpy.parts] == [{"fixed": 0.03}, {"fixed": -0.01}, [-0.05, 0.05]]
    assert [p.to_spec() for p in xyz.parts] == [[-0.01, 0.01], [-0.01, 0.01], {"fixed": 0.015}]
    assert cam.ranges["exposure"].to_spec() == {"loguniform": [0.7, 1.4]}
    off = load_profile(with_mount("none", (0.03, -0.01), 0.015))
    assert off.get("camera").enabled and not off.get("texture").enabled
    p = off.get("camera").sample(np.random.default_rng(0))
    assert p["offset_rpy"] == [0.03, -0.01, 0.0] and p["offset_xyz"] == [0.0, 0.0, 0.015]
    assert (p["exposure"], p["gamma"], p["noise_std"], p["jpeg_quality"]) == (1.0, 1.0, 0.0, 0)
    drawn = load_profile(with_mount("full", (0.03, -0.01), 0.015, (0.004, 0.0), se=(0.001, 0.002, 0.0, 0.0005, 0.001)))
    rpy, xyz = drawn.get("camera").ranges["offset_rpy"], drawn.get("camera").ranges["offset_xyz"]
    h = 3 ** 0.5  # a uniform of standard deviation se is +-sqrt(3) se wide
    assert rpy.parts[0].bounds == pytest.approx((0.03 - h * 0.001, 0.03 + h * 0.001)) and rpy.parts[2].bounds == (-0.05, 0.05)
    assert xyz.parts[2].to_spec() == {"fixed": 0.015}  # an se of 0: the reading itself
    assert xyz.parts[0].bounds == pytest.approx((0.004 - h * 0.0005, 0.004 + h * 0.0005))


def test_profile_files_are_validated(tmp_path):
    good = tmp_path / "p.yaml"
    good.write_text("base: light\nlighting: {ambient: [0.2, 0.3]}\ndynamics: off\n")
    rs = load_profile(str(good))
    assert rs.get("lighting").ranges["ambient"].bounds == (0.2, 0.3)
    assert not rs.get("dynamics").enabled
    cases = {
        "unknown_axis.yaml": ("weather: {rain: 1}\n", "unknown axis 'weather'"),
        "unknown_key.yaml": ("lighting: {lamps: 3}\n", "lighting.lamps: unknown parameter"),
        "min_max.json": (json.dumps({"camera": {"gamma": [1.5, 0.5]}}), "camera.gamma: min 1.5 > max 0.5"),
        "negative.yaml": ("camera: {noise_std: {normal: [0.01, -0.1]}}\n", "camera.noise_std: negative std"),
        "broken.yaml": ("lighting: [unclosed\n", "cannot parse"),
        # a range for a setting, a number for a range: refused naming the key (not read as its low end)
        "range_for_scalar.yaml": ("lighting: {shadow_prob: [0.2, 0.5]}\n", "lighting.shadow_prob: a single float"),
        "range_for_int.yaml": ("object: {reconfigure_every: [5, 25]}\n", "object.reconfigure_every: a single int"),
        "scalar_for_range.yaml": ("lighting: {ambient: 0.3}\n", "lighting.ambient: expected a range"),
        "string_for_path.yaml": ("texture: {image_dir: 3}\n", "texture.image_dir: expected a string"),
    }
    for name, (text, match) in cases.items():
        p = tmp_path / name
        p.write_text(text)
        with pytest.raises(ProfileError, match=match):
            load_profile(str(p))
    typed = tmp_path / "typed.yaml"
    typed.write_text("lighting: {shadow_prob: 0.2, ambient: {fixed: 0.3}}\ntexture: {texture_size: 64}\n")
    rs = load_profile(str(typed))
    assert rs.get("lighting").settings["shadow_prob"] == 0.2 and rs.get("lighting").ranges["ambient"].dist == "fixed"
    assert rs.get("texture").settings["texture_size"] == 64 and isinstance(rs.get("texture").settings["texture_size"], int)
    with pytest.raises(ProfileError, match="unknown axis 'weather'"):
        load_profile("full", axes="texture,weather")
    with pytest.raises(ProfileError, match="no such file"):
        load_profile(str(tmp_path / "missing.yaml"))


def test_ranges_hold_over_many_samples():
    env = make(obs_mode="state")
    rs = env.unwrapped.randomizer
    rng = np.random.default_rng(0)
    for axis in rs.active():
        for _ in range(200):
            sample = axis.sample(rng)
            for key, r in axis.ranges.items():
                if not isinstance(r, Range) or r.dist not in ("uniform", "loguniform") or key not in sample:
                    continue
                v = np.asarray(sample[key], dtype=float)
                if key == "jpeg_quality":
                    v = v[v > 0]  # 0 means this frame is not JPEG-compressed
                assert (v >= r.low - 1e-9).all() and (v <= r.high + 1e-9).all(), f"{axis.name}.{key}={v}"
    env.close()


# ------------------------------------------------------------------------------------------------- axes
@pytest.fixture(scope="module")
def baseline():
    env = make("none")
    states = []
    for seed in (0, 1, 2):
        obs, _ = env.reset(seed=seed)
        states.append((sim_state(env), obs["sensor_data"]["hand_camera"]["rgb"].clone()))
    env.close()
    return states


def test_none_profile_renders_like_no_randomization(baseline):
    env = gym.make("GraspDice-v1", obs_mode="rgb")
    for seed, (_, rgb) in zip((0, 1, 2), baseline):
        obs, _ = env.reset(seed=seed)
        assert torch.equal(obs["sensor_data"]["hand_camera"]["rgb"], rgb)
    env.close()


def test_lighting_alone_changes_only_the_lights(baseline):
    env = make("full", "lighting")
    for seed, (base, rgb) in zip((0, 1, 2), baseline):
        obs, info = env.reset(seed=seed)
        s = sim_state(env)
        assert torch.allclose(s["dice_pose"], base["dice_pose"]) and torch.allclose(s["qpos"], base["qpos"])
        assert np.allclose(s["dice_half"], base["dice_half"]) and np.allclose(s["cam_local"], base["cam_local"])
        assert s["fovy"] == pytest.approx(base["fovy"])
        assert not np.allclose(s["ambient"], base["ambient"])
        assert not torch.equal(obs["sensor_data"]["hand_camera"]["rgb"], rgb)
        assert set(info["randomization"]) == {"lighting"}
    env.close()


def test_object_alone_changes_dice_within_range_read_back(baseline):
    env = make("full", "object", obs_mode="state")
    r = env.unwrapped.randomizer.get("object").ranges
    sizes, masses = [], []
    for seed in range(0, 150, 25):  # one per scene block: the dice edge is a scene draw
        env.reset(seed=seed)
        u = env.unwrapped
        body = u.dice._objs[0].find_component_by_type(sapien.physx.PhysxRigidDynamicComponent)
        half = np.asarray(body.collision_shapes[0].half_size)
        sizes.append(2 * half[0])
        masses.append(body.mass)
        assert r["dice_size"].low <= 2 * half[0] <= r["dice_size"].high
        assert r["mass"].low <= body.mass <= r["mass"].high
        mat = body.collision_shapes[0].physical_material
        assert r["friction"].low <= mat.static_friction <= r["friction"].high
        s = sim_state(env)
        assert np.allclose(s["cam_local"], baseline[0][0]["cam_local"]) and np.allclose(s["ambient"], baseline[0][0]["ambient"])
    assert np.ptp(sizes) > 1e-3 and np.ptp(masses) > 1e-4
    env.close()


def test_camera_alone_moves_the_camera_within_range(baseline):
    env = make("full", "camera")
    r = env.unwrapped.randomizer.get("camera").ranges
    base = baseline[0][0]
    base_pose = sapien.Pose(base["cam_local"][:3], base["cam_local"][3:])
    moved = []
    for seed in (0, 1, 2):
        env.reset(seed=seed)
        s = sim_state(env)
        local = sapien.Pose(s["cam_local"][:3], s["cam_local"][3:])
        off = local * base_pose.inv()  # the offset composed in the mount frame
        assert np.all(np.abs(off.p) <= r["offset_xyz"].high + 1e-6)
        angle = 2 * np.arccos(min(1.0, abs(off.q[0])))
        assert angle <= np.sqrt(3) * r["offset_rpy"].high + 1e-4
        assert abs(s["fovy"] - base["fovy"]) <= r["fov_delta"].high + 1e-6
        assert torch.allclose(s["dice_pose"], baseline[seed][0]["dice_pose"])
        moved.append(np.linalg.norm(off.p))
    assert max(moved) > 1e-4
    env.close()


def test_same_seed_same_samples_and_pixels():
    a, b = make("full"), make("full")
    for seed in (3, 4):
        oa, ia = a.reset(seed=seed, options=dict(reconfigure=True))
        ob, ib = b.reset(seed=seed, options=dict(reconfigure=True))
        assert torch.equal(oa["sensor_data"]["hand_camera"]["rgb"], ob["sensor_data"]["hand_camera"]["rgb"])
        assert json.dumps(ia["randomization"], default=str) == json.dumps(ib["randomization"], default=str)
        act = np.full(a.action_space.shape, 0.1, np.float32)
        sa, sb = a.step(act)[0], b.step(act)[0]  # the first rollout step too
        assert torch.equal(sa["sensor_data"]["hand_camera"]["rgb"], sb["sensor_data"]["hand_camera"]["rgb"])
    a.close()
    b.close()


def test_a_seed_gives_its_scene_whatever_ran_before():
    """Seed s's scene (dice edge, distractors) and first frame are the same after any history; the seeds of one
    block of reconfigure_every (25) share a scene, and seedless resets move to the next scene every 25 episodes."""
    a, b = make("full"), make("full")
    for seed in (40, None, 913):
        a.reset(seed=seed)
    oa, ia = a.reset(seed=57)
    ob, ib = b.reset(seed=57)
    assert torch.equal(oa["sensor_data"]["hand_camera"]["rgb"], ob["sensor_data"]["hand_camera"]["rgb"])
    assert json.dumps(ia["randomization"], default=str) == json.dumps(ib["randomization"], default=str)
    edge = float(a.unwrapped.dice_sizes[0])
    a.reset(seed=74)
    assert float(a.unwrapped.dice_sizes[0]) == edge  # 50-74: one block
    a.reset(seed=75)
    assert float(a.unwrapped.dice_sizes[0]) != edge
    b.reset(seed=57)
    edges = []
    for _ in range(25):
        b.reset()
        edges.append(float(b.unwrapped.dice_sizes[0]))
    assert edges[:24] == [edge] * 24 and edges[24] != edge  # auto-resets 1-24 in the scene, the 25th moves on
    a.close()
    b.close()


def test_expert_under_full_profile():
    env = make("full", obs_mode="state", control_mode="pd_ee_waypoint", max_episode_steps=10)
    expert = DiceExpert(env)
    wins, n = 0, 30
    for seed in range(n):
        env.reset(seed=seed)
        for _ in range(10):
            _, _, term, trunc, info = env.step(expert.act())
            if bool(term or trunc):
                break
        wins += bool(info["success"][0])
    env.close()
    assert wins / n >= 0.9, f"{wins}/{n}"


def test_latency_holds_in_waypoint_mode_and_repeats_in_delta_mode():
    """A late waypoint keeps the previous target (reached: hold); a late 20 Hz delta repeats the previous delta."""
    dyn = AXES["dynamics"]()
    p = [dict(action_noise_std=0.0, latency_prob=1.0)]
    for mode, late in (("pd_ee_waypoint", [0, 0, 0, 0, 0, 0, -1]), ("pd_ee_delta_pose", [0.5, 0, 0, 0, 0, 0, -1])):
        env = make("none", obs_mode="state", control_mode=mode)
        u = env.unwrapped
        dyn.on_scene_built(u)
        first = torch.tensor([[0.5, 0, 0, 0, 0, 0, -1.0]])
        assert dyn.on_action(u, first, p, [np.random.default_rng(0)]).tolist() == first.tolist()  # nothing earlier
        out = dyn.on_action(u, torch.tensor([[0, 0.3, 0, 0, 0, 0, 1.0]]), p, [np.random.default_rng(0)])
        assert out[0].tolist() == pytest.approx(late), mode
        env.close()


# ------------------------------------------------------------------------------------------------- ADR
def test_adr_widens_and_narrows_and_saves():
    rs = load_profile("full")
    adr = ADR(rs, params=["lighting.ambient", "dynamics.latency_prob"])
    amb = rs.get("lighting").ranges["ambient"]
    assert amb.low == amb.high == pytest.approx(0.3)  # starts at the nominal value
    for _ in range(adr.cfg.buffer):
        adr.report({"param": "lighting.ambient", "side": "high"}, 1.0)
    assert amb.high == pytest.approx(0.3 + 0.1 * 0.4) and amb.low == pytest.approx(0.3)
    for _ in range(adr.cfg.buffer):
        adr.report({"param": "lighting.ambient", "side": "high"}, 0.0)
    assert amb.high == pytest.approx(0.3)
    state = adr.state_dict()
    adr2 = ADR(load_profile("full"), params=["lighting.ambient", "dynamics.latency_prob"])
    state["current"]["lighting.ambient"] = [0.2, 0.45]
    adr2.load_state_dict(state)
    assert adr2.randomizers.get("lighting").ranges["ambient"].bounds == (0.2, 0.45)
    # boundary episodes pin the parameter to the current end
    rng = np.random.default_rng(0)
    pinned = 0
    for _ in range(50):
        b = adr2.begin_episode(rng)
        p = adr2.override("lighting", {"ambient": 0.33}, rng)
        if b and b["param"] == "lighting.ambient":
            pinned += 1
            assert p["ambient"] in (0.2, 0.45)
    assert pinned > 0


def test_adr_starts_each_end_its_share_of_the_way_out_even_where_the_nominal_is_off_centre():
    rs = load_profile("full")
    full = ADR(rs, cfg=ADRConfig(start_width=1.0))
    assert full.progress() == 1.0 and all(full.current[k] == list(full.full[k]) for k in full.current)
    half = ADR(load_profile("full"), cfg=ADRConfig(start_width=0.5))
    for k, (lo, hi) in half.full.items():  # loguniform ranges start from their geometric mean
        mid = half.nominal[k]
        assert half.current[k] == pytest.approx([mid - (mid - lo) / 2, mid + (hi - mid) / 2])
    assert half.progress() == pytest.approx(0.5)


def _shape(x):
    """A sample's structure and leaf types (what an axis's apply relies on)."""
    if isinstance(x, dict):
        return {k: _shape(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_shape(e) for e in x]
    if isinstance(x, np.ndarray):
        return ("array", x.shape, x.dtype.kind)
    return type(x).__name__


def test_adr_pins_every_parameter_of_full_in_the_shape_and_type_its_axis_samples():
    # `s2r train --adr` under `full` failed in its first boundary episodes: OpenCV took a JPEG quality of 67.5, the
    # distractors' colours (a list of RGB lists) came back as a list of floats
    env = make("full")
    env.reset(seed=0)  # the scene built: the object axis samples its distractors among those it made
    rs = env.unwrapped.randomizer
    adr = ADR(rs, cfg=ADRConfig(boundary_prob=1.0))
    adr.current["camera.jpeg_quality"] = [40.0, 67.5]
    rng = np.random.default_rng(0)
    pinned = set()
    for _ in range(40 * len(adr.current)):
        b = adr.begin_episode(rng)
        axis, _, param = b["param"].partition(".")
        sample = rs.get(axis).sample(rng)
        out = adr.override(axis, sample, rng)
        assert _shape(out) == _shape(sample), b
        pinned.add(b["param"])
        if b["param"] == "camera.jpeg_quality":
            assert out[param] in (40, 68)
            img = rs.get("camera").on_rgb(np.full((8, 8, 3), 128, np.uint8), out, rng)
            assert img.shape == (8, 8, 3) and img.dtype == np.uint8
    assert pinned == set(adr.current)
    env.close()


# ------------------------------------------------------------------------------------------------- CLI
def test_preview_cli_writes_grid_tiles_params_and_is_deterministic(tmp_path):
    for d in ("a", "b"):
        r = run_cli("preview", "--out", str(tmp_path / d), "--num", "3", "--size", "64", "--seed", "5", "--no-sheet")
        assert r.returncode == 0, r.stderr[-2000:]
    for k in range(3):
        a = (tmp_path / "a" / "tiles" / f"{k:03d}.png").read_bytes()
        assert a == (tmp_path / "b" / "tiles" / f"{k:03d}.png").read_bytes()
    params = json.loads((tmp_path / "a" / "params.json").read_text())
    assert [t["seed"] for t in params["tiles"]] == [5, 6, 7]
    assert set(params["tiles"][0]["params"]) == set(AXES)
    import cv2

    grid = cv2.imread(str(tmp_path / "a" / "preview.png"))
    assert grid.shape[0] > 64 and grid.shape[1] > 2 * 64


@pytest.mark.parametrize("args, match", [
    (["--axes", "texture,weather"], "unknown axis 'weather'"),
    (["--profile", "nosuch"], "unknown; use none, light, full"),
])
def test_preview_cli_refuses_bad_input_in_one_line(tmp_path, args, match):
    r = run_cli("preview", "--out", str(tmp_path / "x"), "--num", "1", *args)
    assert r.returncode == 2
    lines = [ln for ln in r.stderr.strip().splitlines() if ln.strip() and "WARN" not in ln]
    assert len(lines) == 1 and match in lines[0], r.stderr
    assert "Traceback" not in r.stderr


def test_auto_resets_draw_new_samples_and_seeds_repeat_the_sequence():
    """Vector envs reset without a seed: each such episode must get its own randomization, reproducibly."""
    env = make("full", obs_mode="state")

    def key(info):
        return json.dumps(info["randomization"]["lighting"]["ambient"].tolist())

    a = [key(env.reset(seed=3)[1])] + [key(env.reset()[1]) for _ in range(3)]
    b = [key(env.reset(seed=3)[1])] + [key(env.reset()[1]) for _ in range(3)]
    assert a == b and len(set(a)) == 4
    env.close()


def test_demos_survive_reconfigurations_under_full(tmp_path):
    """30 recorded episodes cross a reconfiguration (dice size, every 25). A shadow light entity that was
    removed and re-added to a scene that was then rebuilt corrupted the heap: h5py segfaulted on close."""
    r = run_cli("demos", "--out", str(tmp_path), "--episodes", "30", "--seed", "0", timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    meta = json.loads((tmp_path / "demos.json").read_text())
    assert len(meta["episodes"]) == 30
    import h5py

    with h5py.File(tmp_path / "demos.h5") as f:
        assert len(f.keys()) == 30 and f["traj_29/obs/sensor_data/hand_camera/rgb"].shape[1:] == (64, 64, 3)


# ---------------------------------------------------------------------------------------------- held-out domains
def test_shipped_domains_load_and_each_leaves_the_training_ranges():
    """Every shipped domain loads by name; each differs from `full` (what training sees) in at least one axis
    setting or in its shader, and none is one of the training profiles."""
    from s2r.randomizers.profiles import PROFILES, domain_names, resolve

    names = domain_names()
    assert len(names) >= 6 and not set(names) & set(PROFILES)
    _, full, _ = resolve("full")
    for name in names:
        got, settings, render = resolve(name)
        assert got == name
        assert settings != full or render.get("shader", "minimal") != "minimal", name
        load_profile(name)
    _, photo, _ = resolve("photo_table")
    assert Path(photo["texture"]["image_dir"]).is_dir()  # relative to the domain file
    assert resolve("ray_traced")[2] == {"shader": "rt-fast"}


@pytest.mark.parametrize("folder,count", [("second_set", 6), ("camera_set", 6), ("fixed_mounts", 8)])
def test_the_further_sets_of_domains_load_by_path_and_stay_out_of_the_default_set(folder, count):
    """Table U's looks (second_set) and check AA's camera miscalibrations (camera_set; docs/domains.md) load as
    files, each leaves `full`, and none joins domain_names(): every command's default stays the shipped twelve that
    the earlier tables measured."""
    from s2r.randomizers.profiles import DOMAIN_DIR, domain_names, resolve

    files = sorted((DOMAIN_DIR / folder).glob("*.yaml"))
    assert len(files) == count and not {f.stem for f in files} & set(domain_names())
    _, full, _ = resolve("full")
    for f in files:
        name, settings, _ = resolve(str(f))
        assert name == f.stem and settings != full, f
        load_profile(str(f))


def test_a_domain_written_from_the_documented_format_runs_and_bad_render_settings_are_refused(tmp_path):
    """A domain someone else wrote (docs/domains.md's format), with its own photographs beside it and a shader,
    runs through `--profile FILE`; a wrong shader is refused in one line naming the key."""
    import cv2

    (tmp_path / "pics").mkdir()
    rng = np.random.default_rng(0)
    cv2.imwrite(str(tmp_path / "pics" / "wood.png"), rng.integers(0, 255, (64, 64, 3), dtype=np.uint8))
    (tmp_path / "lab.yaml").write_text(
        "name: my_lab\ndescription: our bench under its own lamp\nbase: light\nrender: {shader: default}\n"
        "texture: {table_pattern: {choice: [image]}, image_dir: pics}\nlighting: {ambient: [0.6, 0.7]}\n")
    r = run_cli("preview", "--out", str(tmp_path / "p"), "--num", "1", "--no-sheet", "--size", "64", "--profile",
                str(tmp_path / "lab.yaml"))
    assert r.returncode == 0, r.stderr[-2000:]
    tile = json.loads((tmp_path / "p" / "params.json").read_text())["tiles"][0]["params"]
    assert tile["texture"]["table_pattern"] == "image" and 0.6 <= tile["lighting"]["ambient"] <= 0.7
    env = make(str(tmp_path / "lab.yaml"))
    assert env.unwrapped.scene.sensors["hand_camera"].config.shader_pack == "default"  # the domain's shader
    env.close()
    (tmp_path / "bad.yaml").write_text("render: {shader: vray}\n")
    r = run_cli("preview", "--out", str(tmp_path / "q"), "--num", "1", "--profile", str(tmp_path / "bad.yaml"))
    lines = [ln for ln in r.stderr.strip().splitlines() if ln.strip() and "WARN" not in ln]
    assert r.returncode == 2 and len(lines) == 1 and "render.shader 'vray' is unknown" in lines[0], r.stderr
