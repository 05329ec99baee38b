"""The exported bundle: TorchScript equals eager, runs without the simulator, validates what it loads."""

import json
import shutil
import subprocess
import sys

import numpy as np
import pytest
import torch

from conftest import ROOT, run_cli
from s2r.deploy import BundleError, load_policy


def test_bundle_files_and_metadata(bundle):
    for f in ("policy.pt", "policy.json", "sim_reference.npz", "policy.onnx"):
        assert (bundle / f).is_file(), f
    meta = json.loads((bundle / "policy.json").read_text())
    assert meta["schema"] == "s2r.policy/2" and meta["robot"] == "kinova_gen3" and meta["task"] == "GraspDice-v1"
    im = meta["observation"]["image"]
    assert (im["height"], im["width"], im["channels"], im["color_order"]) == (64, 64, 3, "RGB")
    assert im["fov_y_rad"] == pytest.approx(0.6055, abs=2e-3)
    assert meta["observation"]["state"]["dim"] == len(meta["observation"]["state"]["layout"]) == 16
    assert meta["action"]["dim"] == 7 and meta["action"]["layout"][-1] == "gripper"
    assert meta["action"]["scale_from_normalized"][:3] == [pytest.approx(0.15)] * 3
    assert meta["control_freq_hz"] == pytest.approx(2.0) and meta["controller"] == "pd_ee_waypoint"
    ref = np.load(bundle / "sim_reference.npz")
    f = ref["feature_mean"].shape[0]
    assert ref["feature_cov"].shape == (f, f) and ref["color_hist"].shape == (3, 32) and ref["frames"].ndim == 4


def test_torchscript_equals_eager_on_many_frames(bundle):
    from s2r.checkpoint import load_agent, load_checkpoint

    agent, _ = load_agent(load_checkpoint(bundle.parent / "ckpt.pt"))
    p = load_policy(bundle)
    g = torch.Generator().manual_seed(0)
    img = torch.randint(0, 256, (128, 64, 64, 3), dtype=torch.uint8, generator=g)
    state = torch.randn(128, 16, generator=g)
    from s2r import contract
    from s2r.models import keep_in_workspace

    with torch.no_grad():
        # the bundle also applies the workspace limits the simulator enforced (random states break them often)
        tcp = state[:, contract.STATE.slice("tcp_pose")][:, :3]
        eager = keep_in_workspace(agent(img, state), tcp, 0.15, contract.FLOOR_Z, contract.REACH)
        scripted = p.module.normalized(img, state)
        assert torch.allclose(eager, scripted, atol=1e-5)
        assert torch.allclose(agent.features(img), p.module.features(img), atol=1e-5)
        scale = torch.tensor(p.meta["action"]["scale_from_normalized"])
        ctrl = p.module(img, state)
        both = p.module.features_and_action(img, state)  # replay's one-pass method
        assert torch.allclose(both[0], p.module.features(img), atol=1e-6) and torch.allclose(both[1], ctrl, atol=1e-6)
        rot = eager[:, 3:6] / eager[:, 3:6].norm(dim=1, keepdim=True).clamp(min=1)
        assert torch.allclose(ctrl, torch.cat([eager[:, :3], rot, eager[:, 6:]], 1) * scale, atol=1e-5)
    import onnxruntime as ort

    sess = ort.InferenceSession(str(bundle / "policy.onnx"), providers=["CPUExecutionProvider"])
    got = sess.run(None, {"image": img[:8].numpy(), "state": state[:8].numpy()})[0]
    assert np.allclose(got, ctrl[:8].numpy(), atol=1e-4)


BLOCK = "import sys\nfor m in ('s2r', 'mani_skill', 'sapien'):\n    sys.modules[m] = None\n"


def test_bundle_runs_where_s2r_maniskill_and_sapien_cannot_be_imported(bundle):
    code = BLOCK + (
        "import torch\n"
        "try:\n    import s2r\nexcept ImportError:\n    pass\nelse:\n    raise SystemExit('s2r importable')\n"
        f"m = torch.jit.load({str(bundle / 'policy.pt')!r})\n"
        "a = m(torch.zeros((2, 64, 64, 3), dtype=torch.uint8), torch.zeros((2, 16)))\n"
        "f = m.features(torch.zeros((1, 64, 64, 3), dtype=torch.uint8))\n"
        "print(tuple(a.shape), tuple(f.shape))\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd="/")
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip().startswith("(2, 7)")


def test_deploy_and_gap_import_without_the_simulator(bundle):
    code = ("import sys\nfor m in ('mani_skill', 'sapien'):\n    sys.modules[m] = None\n"
            "import s2r.deploy, s2r.gap, s2r.deploy.replay, s2r.deploy.reader, s2r.deploy.decode\n"
            f"p = s2r.deploy.load_policy({str(bundle)!r})\nprint(p.act(__import__('numpy').zeros((64, 64, 3), 'uint8')).shape)\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    assert "(1, 7)" in r.stdout


@pytest.mark.heavy
def test_eval_of_bundle_equals_eval_of_checkpoint_and_a_seed_alone_repeats_its_episode(bundle, tmp_path):
    """The bundle through the robot's path gives the checkpoint's episodes; and seed k replayed alone in one
    worker is the episode it was inside the 2-worker evaluation of 6 seeds (crossing the scene block boundary
    at 2,000,025)."""
    first, n, k = 2_000_021, 6, 4
    runs = {}
    for name, flag, path, seed, episodes, workers in (
            ("checkpoint", "--checkpoint", bundle.parent / "ckpt.pt", first, n, 2),
            ("bundle", "--policy", bundle, first, n, 2),
            ("alone", "--checkpoint", bundle.parent / "ckpt.pt", first + k, 1, 1),
            ("recycled", "--checkpoint", bundle.parent / "ckpt.pt", first, n, 2)):
        out = tmp_path / f"{name}.json"
        # filming must not change an episode: the bundle's 2-worker run and the alone run are filmed
        film = ["--video", str(tmp_path / f"video_{name}")] if name in ("bundle", "alone") else []
        # fresh workers after every 2 episodes each (a path-traced evaluation: every 100): the same episodes
        fresh = ["--episodes-per-worker", "2"] if name == "recycled" else []
        r = run_cli("eval", flag, str(path), "--episodes", str(episodes), "--seed", str(seed), "--num-envs",
                    str(workers), "--out", str(out), *film, *fresh)
        assert r.returncode == 0, r.stderr[-3000:]
        assert "95% interval" in r.stdout
        runs[name] = json.loads(out.read_text())
    a, b, alone = runs["checkpoint"], runs["bundle"], runs["alone"]
    assert a["successes"] == b["successes"] and a["lengths"] == b["lengths"]
    assert np.allclose(a["returns"], b["returns"], atol=1e-4)
    assert runs["recycled"]["returns"] == a["returns"] and runs["recycled"]["successes"] == a["successes"]
    # the same episode bit for bit: each evaluated episode gets a scene of its own, as the one run alone does (the
    # physics engine's contact state from a worker's earlier episodes had moved returns by 1e-7 and flipped 1 grasp
    # in 10), and the policy sees each worker's observation alone (no batch rounding)
    assert alone["successes"] == [a["successes"][k]] and alone["lengths"] == [a["lengths"][k]]
    assert alone["returns"][0] == a["returns"][k]
    others = [r for i, r in enumerate(a["returns"]) if i != k]
    assert max(abs(r - a["returns"][k]) for r in others) > 1e-2  # episodes differ: the check means something
    # the videos: 10 frames per simulated second, rendered inside the waypoints (1 + 5 per 0.5 s decision); in
    # the 2-worker run too, where one worker's next episode starts (unfilmed) while the other's goes on
    import cv2

    def frames_of(path):
        cap, frames = cv2.VideoCapture(str(path)), []
        while (got := cap.read())[0]:
            frames.append(got[1])
        assert cap.get(cv2.CAP_PROP_FPS) == pytest.approx(10.0)
        return frames

    frames = frames_of(tmp_path / "video_alone" / f"episode_{first + k}.mp4")
    assert len(frames) == 1 + 5 * alone["lengths"][0] and frames[0].shape == (128 + 48, 256, 3)
    assert [len(frames_of(tmp_path / "video_bundle" / f"episode_{first + i}.mp4")) for i in range(n)] == \
        [1 + 5 * length for length in b["lengths"]]


def test_seed_ranges_do_not_overlap_and_each_default_lies_in_its_own():
    from s2r.config import SEEDS
    from s2r.evaluate import EvalConfig, wilson_interval
    from s2r.export import ExportConfig
    from s2r.train.config import TrainConfig

    ranges = [SEEDS.train, SEEDS.selection, SEEDS.test, SEEDS.reference, SEEDS.gap_log]
    for i, a in enumerate(ranges):
        for b in ranges[i + 1:]:
            assert a.stop <= b.start or b.stop <= a.start, (a, b)
    assert TrainConfig(run_dir=ROOT / "unused").eval_seed in SEEDS.selection
    assert EvalConfig.seed in SEEDS.test and ExportConfig.reference_seed in SEEDS.reference
    seeds = {SEEDS.train_rollout(s, u, i, 2) for s in (0, 1) for u in range(2000) for i in (0, 1)}
    seeds |= {SEEDS.demo(s, c, i, 2) for s in (0, 1) for c in range(100) for i in (0, 1)}
    assert all(x in SEEDS.train for x in seeds)
    # a worker's rollouts keep one scene (block of 25 seeds) for 5 updates, then move on
    assert len({SEEDS.train_rollout(0, u, 0, 2) // 25 for u in range(5)}) == 1
    assert len({SEEDS.train_rollout(0, u, 0, 2) // 25 for u in range(10)}) == 2
    # the Wilson interval against its textbook values
    assert wilson_interval(0, 10) == pytest.approx((0.0, 0.2775), abs=1e-4)
    assert wilson_interval(92, 100) == pytest.approx((0.8500, 0.9589), abs=1e-4)


def _copy(bundle, tmp_path, name):
    d = tmp_path / name
    shutil.copytree(bundle, d)
    return d


def _fix_checksum(d):
    from s2r.deploy.bundle import sha256

    meta = json.loads((d / "policy.json").read_text())
    meta["policy_sha256"] = sha256(d / "policy.pt")
    (d / "policy.json").write_text(json.dumps(meta))


def test_broken_bundles_are_refused_in_one_line(bundle, tmp_path):
    cases = {}
    d = _copy(bundle, tmp_path, "missing")
    (d / "policy.pt").unlink()
    cases[d] = "policy.pt is missing"
    d = _copy(bundle, tmp_path, "tampered")
    with open(d / "policy.pt", "ab") as f:
        f.write(b"\0")
    cases[d] = "checksum mismatch"
    d = _copy(bundle, tmp_path, "truncated")
    data = (d / "policy.pt").read_bytes()
    (d / "policy.pt").write_bytes(data[: len(data) // 2])
    _fix_checksum(d)
    cases[d] = "not a loadable TorchScript module"
    d = _copy(bundle, tmp_path, "foreign")
    (d / "policy.pt").write_bytes(np.random.default_rng(0).bytes(4096))
    _fix_checksum(d)
    cases[d] = "not a loadable TorchScript module"
    d = _copy(bundle, tmp_path, "schema")
    meta = json.loads((d / "policy.json").read_text())
    meta["schema"] = "s2r.policy/99"
    (d / "policy.json").write_text(json.dumps(meta))
    cases[d] = "schema 's2r.policy/99'"
    d = _copy(bundle, tmp_path, "older")  # the same schema, from before the replay's methods existed
    torch.jit.save(torch.jit.script(torch.nn.Identity()), str(d / "policy.pt"))
    _fix_checksum(d)
    cases[d] = "made by an older s2r"
    for d, match in cases.items():
        with pytest.raises(BundleError, match=match):
            load_policy(d)
    r = run_cli("eval", "--policy", str(tmp_path / "tampered"), "--episodes", "1", "--out", str(tmp_path / "x.json"))
    lines = [ln for ln in r.stderr.splitlines() if ln.strip() and "WARN" not in ln]
    assert r.returncode == 2 and len(lines) == 1 and "checksum mismatch" in lines[0]


@pytest.mark.parametrize("profile, match", [("nosuch", "unknown; use none, light, full"),
                                            ("bad.yaml", "cannot parse")])
def test_eval_refuses_a_bad_profile_in_one_line(bundle, tmp_path, profile, match):
    (tmp_path / "bad.yaml").write_text("lighting: [\n")  # once, eval alone of the commands raised a traceback here
    r = run_cli("eval", "--policy", str(bundle), "--profile", str(tmp_path / profile) if profile.endswith(".yaml")
                else profile, "--episodes", "1", "--out", str(tmp_path / "x.json"))
    lines = [ln for ln in r.stderr.splitlines() if ln.strip() and "WARN" not in ln]
    assert r.returncode == 2 and len(lines) == 1 and match in lines[0] and not (tmp_path / "x.json").exists(), r.stderr


def test_eval_image_shift_moves_every_frame_the_policy_sees(tmp_path):
    """--image-shift DU DV: the policy acts on its frames moved as the replay's re-aim moves a log's (a camera off
    its calibration emulated); the shipped bundle, no simulator."""
    from s2r.evaluate import EvalConfig, _policy_and_env, bundle_policy
    from s2r.gap.reaim import shifted

    shipped = ROOT / "s2r" / "pretrained" / "gen3_grasp_dice"
    bundle = load_policy(shipped, with_reference=False)
    moved, _, _ = _policy_and_env(EvalConfig(out=tmp_path / "e.json", policy=shipped, image_shift=(6, -3)))
    plain = bundle_policy(bundle)
    rng = np.random.default_rng(0)
    h, w, c = bundle.image_shape
    img = rng.integers(0, 256, (1, h, w, c), dtype=np.uint8)
    o = dict(rgb=torch.from_numpy(img), state=torch.from_numpy(rng.normal(size=(1, 16)).astype(np.float32)))
    assert np.array_equal(moved(o), plain(dict(o, rgb=torch.from_numpy(shifted(img, 6, -3)))))
    assert not np.allclose(moved(o), plain(o), atol=1e-4)
    assert np.array_equal(shifted(img, 6, -3)[0, 0, 6], img[0, 3, 0]) and o["rgb"].numpy().tobytes() == img.tobytes()


@pytest.mark.parametrize("flags, match", [(["--camera-across", "0.01", "0.0"], "go with --camera-mount"),
                                          (["--camera-mount", "0.01", "0.0", "0.0", "--camera-mount-se", "0.001",
                                            "0.001"], "3 numbers (tilt x, tilt y, along) or 5")])
def test_eval_refuses_a_camera_mount_it_cannot_use_in_one_line(tmp_path, flags, match):
    """The matched camera's flags come as `s2r replay` prints them: an across move or standard errors without the
    mount, or standard errors of the wrong count, are one line and exit 2 before any episode."""
    r = run_cli("eval", "--policy", str(ROOT / "s2r" / "pretrained" / "gen3_grasp_dice"), *flags, "--episodes", "1",
                "--out", str(tmp_path / "x.json"))
    lines = [ln for ln in r.stderr.splitlines() if ln.strip() and "WARN" not in ln]
    assert r.returncode == 2 and len(lines) == 1 and match in lines[0] and not (tmp_path / "x.json").exists(), r.stderr
