"""Fleet replay and evaluation on a local Ray cluster: the same numbers as the single-process path."""

import json

import numpy as np
import pytest

import mcap_factory as mf
from test_replay import _chunks, _damage

ray = pytest.importorskip("ray", reason="Ray is the optional extra s2r[ray] (make setup installs it)")
# under `make test`'s parallel workers these tests share one, so that one local Ray cluster runs at a time
pytestmark = pytest.mark.xdist_group("ray")


@pytest.fixture(scope="module")
def cluster():
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield
    ray.shutdown()


def _logs(d):
    """Three good logs (one raw, one JPEG with calibration, one with a damaged chunk), one cut mid-way."""
    d.mkdir()
    mf.write_ros2(d / "a_raw.mcap", {"/cam/image": ("raw", "rgb8")}, frames=12, camera_info=False)
    mf.write_ros2(d / "b_jpeg.mcap", {"/hand/image/compressed": ("compressed", "jpeg")}, frames=10)
    full = mf.write_ros2(d.parent / "c_full.mcap", {"/cam/image": ("raw", "rgb8")}, frames=40, camera_info=False,
                         chunk_size=12_000)
    c = _chunks(full)[len(_chunks(full)) // 2]
    _damage(full, d / "c_damaged.mcap", c.chunk_start_offset + c.chunk_length // 2, b"\x13\x37" * 8)
    data = full.read_bytes()
    (d / "d_truncated.mcap").write_bytes(data[: len(data) * 2 // 3])
    return d


def test_fleet_replay_gives_the_single_process_numbers_per_log(cluster, bundle, tmp_path):
    from s2r.deploy.replay import ReplayConfig, run

    logs = _logs(tmp_path / "logs")
    run(ReplayConfig(policy=bundle, mcap=logs, out=tmp_path / "local", figures=False))
    run(ReplayConfig(policy=bundle, mcap=logs, out=tmp_path / "ray", figures=False, ray="auto"))
    a, b = (json.loads((tmp_path / k / "report.json").read_text()) for k in ("local", "ray"))
    assert [f["file"] for f in a["files"]] == [f["file"] for f in b["files"]] and len(a["files"]) == 4
    assert a["errors"] == b["errors"] and a["frames"] == b["frames"]
    for fa, fb in zip(a["files"], b["files"]):
        assert fa["skipped"] == fb["skipped"] and fa["truncated"] == fb["truncated"]
        for ta, tb in zip(fa["topics"], fb["topics"]):
            assert (ta["frames"], ta["failed_frames"]) == (tb["frames"], tb["failed_frames"])
            for k in ("frechet", "kid"):
                assert ta["gap"][k] == pytest.approx(tb["gap"][k], rel=1e-6, abs=1e-9)
            assert ta["gap"]["ood"]["mean"] == pytest.approx(tb["gap"]["ood"]["mean"], rel=1e-6)
            # the noisy view is seeded by each frame's stamp: the same on any worker
            assert ta["gap"]["tta"]["miss_fraction"] == pytest.approx(tb["gap"]["tta"]["miss_fraction"], abs=1e-9)
            assert np.allclose(ta["action_mean"], tb["action_mean"], atol=1e-6)
    files = {f["file"].rsplit("/", 1)[-1]: f for f in b["files"]}
    assert files["c_damaged.mcap"]["skipped"] and files["d_truncated.mcap"]["truncated"]
    fleet = json.loads((tmp_path / "ray" / "fleet.json").read_text())
    assert fleet["files"] == 4 and {r["file"].rsplit("/", 1)[-1] for r in fleet["logs"]} == set(files)
    assert all(r["frames"] > 0 for r in fleet["logs"])


FIRST = 2_000_021  # the evaluations below cross the scene block boundary at 2,000,025


@pytest.fixture(scope="module")
def local_eval(bundle, tmp_path_factory):
    from s2r.evaluate import EvalConfig, run

    out = tmp_path_factory.mktemp("local") / "local.json"
    run(EvalConfig(out=out, policy=bundle, episodes=6, seed=FIRST))
    return json.loads(out.read_text())


def test_eval_on_ray_gives_the_local_per_episode_outcomes(cluster, bundle, local_eval, tmp_path):
    from s2r.evaluate import EvalConfig, run

    run(EvalConfig(out=tmp_path / "ray.json", policy=bundle, episodes=6, seed=FIRST, ray="auto"))
    a, b = local_eval, json.loads((tmp_path / "ray.json").read_text())
    assert a["successes"] == b["successes"] and a["lengths"] == b["lengths"]
    assert np.allclose(a["returns"], b["returns"], rtol=1e-4, atol=1e-4)


def test_ray_actors_are_replaced_after_their_share_of_episodes(cluster, bundle, local_eval, tmp_path):
    # lavapipe slows 10-20x after ~145 path-traced episodes in one process: actors are recycled as local workers
    from s2r.evaluate import EvalConfig, _policy_and_env
    from s2r.ray_eval import evaluate_on_ray

    cfg = EvalConfig(out=tmp_path / "e.json", policy=bundle, episodes=3, seed=FIRST, ray="auto",
                     episodes_per_worker=1)
    recycled = evaluate_on_ray(cfg, _policy_and_env(cfg)[1])
    assert recycled["actors_started"] == 3  # one episode an actor (2 at a time)
    assert recycled["successes"] == local_eval["successes"][:3] and recycled["lengths"] == local_eval["lengths"][:3]


def test_without_ray_the_flag_says_what_to_install_in_one_line(bundle, tmp_path):
    import subprocess
    import sys

    from conftest import ROOT

    code = "import sys; sys.modules['ray'] = None; from s2r.cli import main; sys.exit(main(sys.argv[1:]))"
    for args in (["replay", "--policy", str(bundle), "--mcap", str(tmp_path), "--out", str(tmp_path / "o"),
                  "--ray", "local"],
                 ["eval", "--policy", str(bundle), "--episodes", "1", "--out", str(tmp_path / "e.json"), "--ray",
                  "local"]):
        r = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, cwd=ROOT, timeout=120)
        lines = [ln for ln in r.stderr.strip().splitlines() if ln.strip() and "WARN" not in ln]
        assert r.returncode == 2 and len(lines) == 1 and "pip install 's2r[ray]'" in lines[0], r.stderr

