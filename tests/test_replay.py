"""MCAP replay on logs the tests write themselves (every encoding), on the shared real logs, and on bad input."""

import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

import mcap_factory as mf
from conftest import ROOT, run_cli
from s2r.deploy.decode import decode
from s2r.deploy.reader import iter_messages, scan
from s2r.record import IMAGE_TOPIC as IMAGE

RAW = ["rgb8", "bgr8", "rgba8", "bgra8", "mono8", "mono16", "16UC1", "32FC1", "bayer_rggb8", "bayer_bggr8",
       "bayer_gbrg8", "bayer_grbg8", "yuv422", "yuv422_yuy2"]
COMPRESSED = ["jpeg", "png", "rgb8; jpeg compressed bgr8", "bgr8; png compressed bgr8", "mono8; jpeg compressed ",
              "16UC1; png compressed", "mono16; png compressed", "16UC1; compressedDepth"]


def decoded_frames(path, topic):
    out = []
    for m in iter_messages(path, topics={topic}):
        if m.topic == topic:
            out.append(decode(m.kind, m.msg))
    return out


@pytest.mark.parametrize("kind, enc", [("raw", e) for e in RAW] + [("compressed", e) for e in COMPRESSED])
def test_every_encoding_decodes_to_the_right_pixels(tmp_path, kind, enc):
    path = mf.write_ros2(tmp_path / "log.mcap", {"/cam/image": (kind, enc)}, frames=1)
    (d,) = decoded_frames(path, "/cam/image")
    ref = mf.test_image(seed=0)
    grey = cv2.cvtColor(ref, cv2.COLOR_RGB2GRAY)
    lossy = "jpeg" in enc or enc.startswith(("bayer", "yuv"))
    if d.kind == "color":
        err = np.abs(d.image.astype(int) - ref.astype(int))
        assert err.mean() < (12 if lossy else 0.5), f"{enc}: mean error {err.mean()}"
        assert d.image[18, 24, 0] > 150 and d.image[18, 24, 2] < 90  # the red square is red (RGB order)
    elif d.kind == "mono":
        assert np.abs(d.image[..., 0].astype(int) - grey).mean() < (4 if lossy else 1.01)
    else:
        assert d.kind == "depth" and ("16" in enc or "32FC1" in enc), enc  # mono16 is depth in mm, like 16UC1
        expect = (grey.astype(np.float32) * 10 + 300) / 1000 if enc != "32FC1" else grey / 100 + 0.3
        assert np.allclose(d.image[..., 0], expect, atol=1e-3), enc


def test_foxglove_protobuf_decodes_with_the_schema_in_the_file(tmp_path):
    path = mf.write_foxglove_protobuf(tmp_path / "fox.mcap", shuffled=True)
    ref = mf.test_image(seed=0)
    for topic in ("/cam/compressed", "/cam/raw"):
        d = decoded_frames(path, topic)[0]
        assert np.abs(d.image.astype(int) - ref.astype(int)).mean() < 0.5, topic


def test_foxglove_json_decodes(tmp_path):
    path = mf.write_foxglove_json(tmp_path / "fox.mcap")
    ref = mf.test_image(seed=0)
    assert np.abs(decoded_frames(path, "/json/raw")[0].image.astype(int) - ref).mean() < 0.5
    assert np.abs(decoded_frames(path, "/json/compressed")[0].image.astype(int) - ref).mean() < 8


def test_replay_cli_reports_each_topic_and_writes_actions(bundle, tmp_path):
    topics = {"/a/image_raw": ("raw", "bgr8"), "/b/image/compressed": ("compressed", "jpeg"),
              "/c/depth": ("raw", "16UC1")}
    log = mf.write_ros2(tmp_path / "log.mcap", topics, frames=5, compression="lz4")
    out = tmp_path / "out"
    r = run_cli("replay", "--policy", str(bundle), "--mcap", str(log), "--out", str(out), "--rerun",
                str(out / "replay.rrd"))
    assert r.returncode == 0, r.stderr[-3000:]
    rep = json.loads((out / "report.json").read_text())
    (f,) = rep["files"]
    assert f["truncated"] is False
    by = {t["topic"]: t for t in f["topics"]}
    assert set(by) == set(topics)
    for t in ("/a/image_raw", "/b/image/compressed"):
        assert by[t]["frames"] == 5 and by[t]["failed_frames"] == 0
        g = by[t]["gap"]
        assert np.isfinite(g["frechet"]) and np.isfinite(g["kid"]) and "color" in g and "ood" in g
        assert 0 <= g["tta"]["miss_fraction"] <= 1 and set(g["tta"]["per_view"]) == {"noise", "dim"}
        assert by[t]["camera_info"] and by[t]["crop"]["note"].startswith("CameraInfo")
        for fig in by[t]["figures"].values():
            assert cv2.imread(str(out / fig)) is not None
    assert by["/a/image_raw"]["encoding"] == "bgr8" and by["/c/depth"]["kind"] == "depth"
    assert "depth" in by["/c/depth"]
    rows = (out / "actions.csv").read_text().strip().splitlines()
    assert len(rows) == 1 + 10
    sc = scan(out / "replay.mcap")
    assert "/s2r/policy_action" in sc.topics and "/a/image_raw" in sc.topics
    assert "report.md" in [p.name for p in out.iterdir()]
    # the OOD score per frame beside the actions, and a Foxglove layout whose every topic is in replay.mcap
    from mcap.reader import make_reader

    from s2r.deploy.foxglove import topics_of

    ood = {}
    with open(out / "replay.mcap", "rb") as fh:
        for _, ch, msg in make_reader(fh).iter_messages(topics=[t for t in sc.topics if t.startswith("/s2r/ood")]):
            body = json.loads(msg.data)
            ood.setdefault(body["camera_topic"], []).append(body["ood"])
    assert {k: len(v) for k, v in ood.items()} == {"/a/image_raw": 5, "/b/image/compressed": 5}
    assert all(np.isfinite(v).all() and min(v) >= 0 for v in ood.values())
    assert by["/a/image_raw"]["gap"]["ood"]["mean"] == pytest.approx(np.mean(ood["/a/image_raw"]), rel=1e-5)
    named = topics_of(json.loads((out / "foxglove_layout.json").read_text()))
    assert {"/a/image_raw", "/b/image/compressed", "/s2r/ood_score", "/s2r/policy_action"} <= named <= set(sc.topics)
    # the Rerun recording, read back with rerun-sdk's own reader: per camera topic, 5 frames of each entity
    from rerun.chunk import RrdReader

    rows = {}
    chunks = RrdReader(out / "replay.rrd").stream().to_chunks()
    for c in chunks:
        rows[c.entity_path] = rows.get(c.entity_path, 0) + c.num_rows
    for cam in ("/a/image_raw", "/b/image/compressed"):
        for entity in ("real", "policy_input", "grad_cam", "ood", "action/gripper", "action/ee.dx"):
            assert rows.get(f"{cam}/{entity}") == 5, (cam, entity, rows)
    assert rows.get("/sim_reference") == 1 and f"{cam}/real" in rows
    assert {f"frame {t}" for t in ("/a/image_raw", "/b/image/compressed")} <= {t for c in chunks for t in c.timeline_names}


def test_the_shipped_foxglove_layout_is_the_one_for_s2r_records_topics():
    from s2r.deploy.foxglove import layout
    from s2r.deploy.replayer import ACTION_TOPIC, OOD_TOPIC
    from s2r.record import IMAGE_TOPIC

    shipped = json.loads((ROOT / "docs" / "foxglove_layout.json").read_text())
    assert shipped == json.loads(json.dumps(layout({IMAGE_TOPIC: (ACTION_TOPIC, OOD_TOPIC)})))


def test_topic_flag_picks_one_stream(bundle, tmp_path):
    log = mf.write_ros2(tmp_path / "log.mcap", {"/a/image": ("raw", "rgb8"), "/b/image": ("raw", "mono8")}, frames=2)
    r = run_cli("replay", "--policy", str(bundle), "--mcap", str(log), "--out", str(tmp_path / "o"), "--topic", "/b/image")
    assert r.returncode == 0, r.stderr[-2000:]
    rep = json.loads((tmp_path / "o" / "report.json").read_text())
    assert [t["topic"] for t in rep["files"][0]["topics"]] == ["/b/image"]
    r = run_cli("replay", "--policy", str(bundle), "--mcap", str(log), "--out", str(tmp_path / "o2"), "--topic", "/nope")
    assert r.returncode == 2 and "no topic '/nope'" in r.stderr and "/a/image" in r.stderr


def one_line_error(r):
    lines = [ln for ln in r.stderr.splitlines() if ln.strip() and "WARN" not in ln]
    assert r.returncode == 2, r.stderr[-2000:]
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    return lines[0]


def test_bad_logs_end_with_one_line(bundle, tmp_path):
    cases = {}
    (tmp_path / "empty.mcap").write_bytes(b"")
    cases["empty.mcap"] = "empty file"
    (tmp_path / "random.mcap").write_bytes(np.random.default_rng(0).bytes(5000))
    cases["random.mcap"] = "not an MCAP file"
    ok, png = cv2.imencode(".png", mf.test_image())
    (tmp_path / "foreign.mcap").write_bytes(png.tobytes())
    cases["foreign.mcap"] = "not an MCAP file"
    mf.write_joint_states_only(tmp_path / "noimg.mcap")
    cases["noimg.mcap"] = "no camera stream"
    import io

    from mcap.writer import Writer

    buf = io.BytesIO()
    Writer(buf).start()  # magic and the header record, nothing more: a copy cut off at its start
    (tmp_path / "header_only.mcap").write_bytes(buf.getvalue())
    cases["header_only.mcap"] = "truncated before its first message"
    for name, match in cases.items():
        line = one_line_error(run_cli("replay", "--policy", str(bundle), "--mcap", str(tmp_path / name),
                                      "--out", str(tmp_path / ("o_" + name))))
        assert match in line and name in line
        assert not (tmp_path / ("o_" + name)).exists()  # a refused run leaves no half-written outputs
        if name == "noimg.mcap":
            assert "/joint_states" in line  # the topics it did find are listed


def test_unsupported_encoding_is_named_with_the_supported_ones(bundle, tmp_path):
    # no CRCs written (0 = "not written"): the edit below is the test's, not damage the reader must skip
    log = mf.write_ros2(tmp_path / "nv.mcap", {"/cam/image": ("raw", "rgb8")}, frames=2, enable_crcs=False)
    data = log.read_bytes().replace(b"rgb8", b"nv21")  # same length: the messages stay well formed
    log.write_bytes(data)
    line = one_line_error(run_cli("replay", "--policy", str(bundle), "--mcap", str(log), "--out", str(tmp_path / "o")))
    assert "'nv21'" in line and "supported:" in line and "rgb8" in line


def test_truncated_log_is_read_to_the_cut(bundle, tmp_path):
    log = mf.write_ros2(tmp_path / "full.mcap", {"/cam/image": ("raw", "rgb8")}, frames=40, compression="",
                        chunk_size=20_000)  # many chunks: the cut falls after some of them
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(log.read_bytes()[: int(log.stat().st_size * 0.6)])
    r = run_cli("replay", "--policy", str(bundle), "--mcap", str(cut), "--out", str(tmp_path / "o"))
    assert r.returncode == 0, r.stderr[-2000:]
    rep = json.loads((tmp_path / "o" / "report.json").read_text())
    f = rep["files"][0]
    assert f["truncated"] is True
    assert 5 < f["topics"][0]["frames"] < 40


def test_corrupt_frames_are_counted_and_skipped(bundle, tmp_path):
    log = mf.write_ros2(tmp_path / "c.mcap", {"/cam/image/compressed": ("compressed", "jpeg"),
                                              "/cam2/image": ("raw", "rgb8")}, frames=6, corrupt={1, 4})
    r = run_cli("replay", "--policy", str(bundle), "--mcap", str(log), "--out", str(tmp_path / "o"))
    assert r.returncode == 0, r.stderr[-2000:]
    topics = {t["topic"]: t for t in json.loads((tmp_path / "o" / "report.json").read_text())["files"][0]["topics"]}
    for t in topics.values():
        assert t["frames"] == 4 and t["failed_frames"] == 2, t


def test_two_recorders_of_one_log_at_once_leave_it_whole(tmp_path):
    """Two `s2r transfer` runs sharing a folder may record one domain's gap log at the same time: each writes its
    own temporary file, so the log is one recorder's bytes, whole, and no temporary file is left behind."""
    log = tmp_path / "logs" / "d_64px.mcap"
    cmd = [sys.executable, "-m", "s2r", "record", "--out", str(log), "--episodes", "2", "--seed", "3",
           "--log-size", "64"]
    procs = [subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for _ in range(2)]
    outs = [p.communicate(timeout=600) for p in procs]
    assert all(p.returncode == 0 for p in procs), [o[1][-1000:] for o in outs]
    frames = [json.loads(o[0].strip().splitlines()[-1])["frames"] for o in outs]
    assert frames[0] == frames[1] and sum(m.topic == IMAGE for m in iter_messages(log, topics={IMAGE})) == frames[0]
    assert [f.name for f in log.parent.iterdir()] == [log.name]


def test_sim_log_scores_a_smaller_gap_than_real_photos(bundle, tmp_path, shared_mcap):
    sim = tmp_path / "sim.mcap"
    # the policy drives the recording, as it drove the bundle's sim reference: same state distribution
    r = run_cli("record", "--out", str(sim), "--episodes", "4", "--seed", "5", "--log-size", "64",
                "--policy", str(bundle))
    assert r.returncode == 0, r.stderr[-2000:]
    r = run_cli("replay", "--policy", str(bundle), "--mcap", str(sim), "--out", str(tmp_path / "s"))
    assert r.returncode == 0, r.stderr[-2000:]
    sim_gap = json.loads((tmp_path / "s" / "report.json").read_text())["files"][0]["topics"][0]["gap"]
    r = run_cli("replay", "--policy", str(bundle), "--mcap", str(shared_mcap / "foxglove_protobuf_demo.mcap"),
                "--out", str(tmp_path / "r"))
    real_gap = json.loads((tmp_path / "r" / "report.json").read_text())["files"][0]["topics"][0]["gap"]
    # The test bundle's encoder is freshly initialized and its sim sample small: KID (unbiased) and the colour
    # statistics separate sim from real reliably there; Fréchet and OOD need a trained encoder (see README).
    assert sim_gap["kid"] * 2 < real_gap["kid"], (sim_gap["kid"], real_gap["kid"])
    assert sim_gap["color"]["mean_shift"] * 2 < real_gap["color"]["mean_shift"]


def test_shared_real_logs_each_give_a_report_or_one_line(bundle, tmp_path, shared_mcap):
    r = run_cli("replay", "--policy", str(bundle), "--mcap", str(shared_mcap / "spot_cameras_ros2.mcap"),
                "--out", str(tmp_path / "spot"))
    assert r.returncode == 0, r.stderr[-2000:]
    topics = {t["topic"]: t for t in json.loads((tmp_path / "spot" / "report.json").read_text())["files"][0]["topics"]}
    assert len(topics) == 9 and all(t["frames"] == 1 and t["failed_frames"] == 0 for t in topics.values())
    hand, hand_jpeg = topics["/spot/camera/hand_color/image"], topics["/spot/camera/hand_color/image/compressed"]
    assert hand["encoding"] == "rgb8" and hand_jpeg["encoding"] == "rgb8; jpeg compressed bgr8"
    assert abs(hand["gap"]["frechet"] - hand_jpeg["gap"]["frechet"]) < 0.1 * hand["gap"]["frechet"] + 1e-3
    depths = [topics[t]["depth"]["median_m"] for t in topics if "depth" in t]
    assert len(depths) == 3 and np.ptp(depths) < 0.02  # raw, png and compressedDepth agree
    r = run_cli("replay", "--policy", str(bundle), "--mcap", str(shared_mcap / "foxglove_protobuf_demo.mcap"),
                "--out", str(tmp_path / "fox"))
    assert r.returncode == 0, r.stderr[-2000:]
    (t,) = json.loads((tmp_path / "fox" / "report.json").read_text())["files"][0]["topics"]
    assert t["frames"] == 30 and t["encoding"] == "png"
    line = one_line_error(run_cli("replay", "--policy", str(bundle), "--mcap",
                                  str(shared_mcap / "rosbag2_no_images.mcap"), "--out", str(tmp_path / "none")))
    assert "no camera stream" in line and "/test_topic" in line and "/array_topic" in line


def test_folder_with_unreadable_entries_reports_the_good_logs(bundle, tmp_path):
    """A folder holding a subfolder named *.mcap, a FIFO and a dangling link beside two good logs (one of them
    with a JSON channel and one with a ROS 2 one): the good logs in full, exit 0, the others listed with why;
    replay.mcap keeps each copied channel with its own schema."""
    import os

    from mcap.reader import make_reader

    d = tmp_path / "logs"
    d.mkdir()
    mf.write_ros2(d / "a_good.mcap", {"/cam/image": ("raw", "rgb8")}, frames=3)
    mf.write_foxglove_json(d / "b_json.mcap", frames=2)
    (d / "c_dir.mcap").mkdir()
    os.mkfifo(d / "d_fifo.mcap")
    (d / "e_dangling.mcap").symlink_to(tmp_path / "nowhere.mcap")
    r = run_cli("replay", "--policy", str(bundle), "--mcap", str(d), "--out", str(tmp_path / "o"), timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    rep = json.loads((tmp_path / "o" / "report.json").read_text(), parse_constant=lambda c: pytest.fail(c))
    frames = {f["file"].split("/")[-1]: sum(t["frames"] for t in f["topics"]) for f in rep["files"]}
    assert frames == {"a_good.mcap": 3, "b_json.mcap": 4}  # the JSON log: two image topics
    errors = {e["file"].split("/")[-1]: e["error"] for e in rep["errors"]}
    assert "a folder" in errors["c_dir.mcap"] and "not a regular file" in errors["d_fifo.mcap"]
    assert "dangling" in errors["e_dangling.mcap"]
    with open(tmp_path / "o" / "replay.mcap", "rb") as f:
        summary = make_reader(f).get_summary()
    for ch in summary.channels.values():
        if ch.topic.startswith("/s2r/"):
            continue
        sc = summary.schemas[ch.schema_id]
        assert (ch.message_encoding, sc.encoding) in (("cdr", "ros2msg"), ("json", "jsonschema")), (ch.topic, sc)


def _chunks(path):
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        return sorted(make_reader(f).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)


def _without_summary(path):
    """The same log with its summary section cut away (a valid MCAP whose footer points at no summary): what a
    streaming writer that never indexes leaves."""
    import struct

    b = path.read_bytes()
    footer = b[-8 - 29:-8]
    assert footer[0] == 0x02
    (summary_start,) = struct.unpack_from("<Q", footer, 9)
    path.write_bytes(b[:summary_start] + b"\x02" + struct.pack("<QQQI", 20, 0, 0, 0) + b[-8:])
    return path


def _damage(path, out, offset: int, data: bytes):
    b = bytearray(path.read_bytes())
    b[offset:offset + len(data)] = data
    out.write_bytes(bytes(b))
    return out


@pytest.mark.parametrize("damage", ["zstd", "crc", "length", "length, no summary"])
def test_one_damaged_chunk_loses_only_its_frames(bundle, tmp_path, damage):
    """80 frames in ~40 chunks, one chunk in the middle damaged (its zstd data, a byte under its CRC, or its
    record length, in a log with a chunk index or without a summary): at least 95% of the frames are reported,
    the skipped range is named, the lost frames are counted as failed."""
    log = mf.write_ros2(tmp_path / "full.mcap", {"/cam/image": ("raw", "rgb8")}, frames=80, camera_info=False,
                        compression="" if damage == "crc" else "zstd", chunk_size=12_000)
    chunks = _chunks(log)
    assert len(chunks) >= 30
    c = chunks[len(chunks) // 2]
    if damage == "length, no summary":  # no chunk index: the next chunk is found by scanning for its record
        log = _without_summary(log)
    if damage.startswith("length"):  # the record's length field: the stream breaks, the chunk index says where to go on
        bad = _damage(log, tmp_path / "bad.mcap", c.chunk_start_offset + 1, (2**40).to_bytes(8, "little"))
    else:  # bytes in the middle of the chunk's data
        bad = _damage(log, tmp_path / "bad.mcap", c.chunk_start_offset + c.chunk_length // 2, b"\x13\x37" * 8)
    r = run_cli("replay", "--policy", str(bundle), "--mcap", str(bad), "--out", str(tmp_path / "o"))
    assert r.returncode == 0, r.stderr[-2000:]
    f = json.loads((tmp_path / "o" / "report.json").read_text())["files"][0]
    (t,) = f["topics"]
    assert t["frames"] >= 76 and not f["truncated"], (t["frames"], f)
    assert len(f["skipped"]) == 1 and f["skipped"][0]["start"] == c.chunk_start_offset, f["skipped"]
    if not damage.startswith("length"):
        assert f["skipped"][0]["messages"] == 80 - t["frames"] == t["failed_frames"] > 0
        if damage == "crc":
            assert "CRC" in f["skipped"][0]["reason"]


def test_could_not_decode_names_the_reason(bundle, tmp_path):
    """Every frame of the only topic fails: the one line says why, and how many."""
    log = mf.write_ros2(tmp_path / "c.mcap", {"/cam/image": ("raw", "rgb8")}, frames=3, corrupt={0, 1, 2},
                        camera_info=False)
    line = one_line_error(run_cli("replay", "--policy", str(bundle), "--mcap", str(log), "--out", str(tmp_path / "o")))
    assert "no frame could be decoded (3 x ValueError: rgb8 image 64x48" in line, line


def test_ros1_profile_mcap_decodes(bundle, tmp_path):
    """What `mcap convert` makes of a ROS 1 bag (ros1msg schemas) decodes to the right pixels and stamps."""
    log = mf.write_ros1(tmp_path / "ros1.mcap", frames=3)
    frames = decoded_frames(log, "/camera/image_raw")
    assert len(frames) == 3 and np.array_equal(frames[1].image, mf.test_image(48, 64, 1))
    r = run_cli("replay", "--policy", str(bundle), "--mcap", str(log), "--out", str(tmp_path / "o"))
    assert r.returncode == 0, r.stderr[-2000:]
    (t,) = json.loads((tmp_path / "o" / "report.json").read_text())["files"][0]["topics"]
    assert t["frames"] == 3 and t["failed_frames"] == 0 and t["encoding"] == "rgb8"


def test_calibrations_pair_by_namespace_frame_id_or_as_the_only_one_and_a_mismatch_is_said(bundle, tmp_path):
    """rerun's /image + /camera_info (the log's only calibration), a two-camera rig whose calibrations live under
    /calib (paired by frame_id), a calibration for twice the frames' resolution, and an all-zero K."""
    from s2r.deploy.reader import info_topic_for, pair_calibration

    assert info_topic_for("/cam/a/image", ["/cam/a/camera_info", "/cam/b/camera_info"]) == "/cam/a/camera_info"
    assert info_topic_for("/image", ["/x/camera_info", "/y/camera_info"]) is None
    assert pair_calibration("", {}, ["/camera_info"]) == ("/camera_info", "the log's only calibration")

    def topics(log):
        r = run_cli("replay", "--policy", str(bundle), "--mcap", str(log), "--out", str(tmp_path / log.stem),
                    "--no-figures")
        assert r.returncode == 0, r.stderr[-2000:]
        rep = json.loads((tmp_path / log.stem / "report.json").read_text())["files"][0]["topics"]
        return {t["topic"]: t for t in rep}

    t = topics(mf.write_ros2(tmp_path / "rr.mcap", {"/image": ("raw", "rgb8")}, frames=2))["/image"]
    assert t["camera_info"] == "/camera_info" and "paired by" in t["calibration"]
    rig = {"/left/image": ("raw", "rgb8"), "/right/image": ("raw", "rgb8")}
    cal = {"/left/image": ("/calib/a", "left_optical", (48, 64), 60.0),
           "/right/image": ("/calib/b", "right_optical", (96, 128), 120.0)}
    by = topics(mf.write_ros2(tmp_path / "rig.mcap", rig, frames=2, calibrations=cal))
    assert by["/left/image"]["camera_info"] == "/calib/a" and "frame_id" in by["/left/image"]["calibration"]
    assert by["/left/image"]["crop"]["calibration_mismatch"] is None
    right = by["/right/image"]
    assert right["camera_info"] == "/calib/b" and "128x96, the frames are 64x48" in right["calibration"]
    assert "128x96" in right["crop"]["calibration_mismatch"]
    zero = {"/cam/image": ("/cam/camera_info", "camera", (48, 64), 0.0)}
    t = topics(mf.write_ros2(tmp_path / "zero.mcap", {"/cam/image": ("raw", "rgb8")}, frames=2, calibrations=zero))
    assert t["/cam/image"]["camera_info"] is None and "uncalibrated (K all zero)" in t["/cam/image"]["calibration"]
    assert t["/cam/image"]["frames"] == 2


@pytest.mark.heavy
def test_memory_stays_bounded_for_an_8000x8000_frame_and_flat_over_long_1080p_logs(bundle, tmp_path):
    """One 192 MB rgb8 frame, 1080p raw frames beyond a batch's byte bound, and 1080p JPEG logs of 100 and 1,000
    frames: every peak under 1.5 GB, and the 1,000-frame log's peak that of the 100-frame one (flat over the log)."""
    sys.path.insert(0, str(ROOT / "scripts"))  # the logs and the peak-RSS runner are the memory benchmark's
    from bench_replay_memory import peak_rss_mb, write_images

    big = peak_rss_mb(bundle, write_images(tmp_path / "big.mcap", 1, 8000, 8000, "raw"), tmp_path / "o1")
    rep = json.loads((tmp_path / "o1" / "report.json").read_text())["files"][0]["topics"][0]
    assert rep["frames"] == 1 and rep["failed_frames"] == 0
    raw = peak_rss_mb(bundle, write_images(tmp_path / "raw.mcap", 40, 1080, 1920, "raw"), tmp_path / "o2")
    short, long_ = (peak_rss_mb(bundle, write_images(tmp_path / f"j{n}.mcap", n, 1080, 1920, "jpeg"),
                                        tmp_path / f"o{n}") for n in (100, 1000))
    assert json.loads((tmp_path / "o1000" / "report.json").read_text())["files"][0]["topics"][0]["frames"] == 1000
    assert max(big, raw, short, long_) < 1500, (big, raw, short, long_)
    assert long_ - short < 64, (short, long_)


def test_the_logs_joint_states_give_the_policy_the_robots_own_state(bundle, tmp_path):
    """JointState by a real driver's names, time-synced to each frame, the tcp pose by the contract's forward
    kinematics: the actions are the bundle's on that state; without JointState the report says the sim mean
    was used."""
    import torch

    from s2r import contract
    from s2r.deploy import load_policy

    log = mf.write_ros2(tmp_path / "j.mcap", {"/cam/image": ("raw", "rgb8")}, frames=4, gen3_joints=True)
    r = run_cli("replay", "--policy", str(bundle), "--mcap", str(log), "--out", str(tmp_path / "o"), "--no-figures")
    assert r.returncode == 0, r.stderr[-2000:]
    (t,) = json.loads((tmp_path / "o" / "report.json").read_text())["files"][0]["topics"]
    assert t["state"]["source"] == "/joint_states" and t["state"]["frames"] == 4 and t["state"]["max_lag_ms"] == 0
    got = np.loadtxt(tmp_path / "o" / "actions.csv", delimiter=",", skiprows=1, usecols=range(2, 9))
    p = load_policy(bundle)
    mean = np.asarray(p.reference["state_mean"], np.float32)
    frames = [d.image for d in decoded_frames(log, "/cam/image")]
    from s2r.deploy.adapt import adapt, plan_crop
    from s2r.deploy.decode import Decoded

    infos = [m.msg for m in iter_messages(log, topics={"/cam/camera_info"}) if m.topic == "/cam/camera_info"]
    from s2r.deploy.reader import camera_info

    plan = plan_crop(64, 48, p.meta["observation"]["image"], camera_info(infos[0]))
    imgs = np.stack([adapt(Decoded(f, "color", "rgb8"), plan, p.meta["observation"]["image"]["height"]) for f in frames])
    states = np.stack([contract.state_vector(np.r_[mf.gen3_q(i), mean[7:9]], contract.tcp_pose(mf.gen3_q(i)))
                       for i in range(4)])
    with torch.no_grad():
        want = p.module(torch.from_numpy(imgs), torch.from_numpy(states)).numpy()
    assert np.allclose(got, want, atol=1e-4)
    plain = mf.write_ros2(tmp_path / "n.mcap", {"/cam/image": ("raw", "rgb8")}, frames=2)
    r = run_cli("replay", "--policy", str(bundle), "--mcap", str(plain), "--out", str(tmp_path / "o2"), "--no-figures")
    (t,) = json.loads((tmp_path / "o2" / "report.json").read_text())["files"][0]["topics"]
    assert t["state"].startswith("unknown, sim mean used")
    assert "virtual_loop" not in t["gap"]  # nothing to re-drive without the commands and the robot's poses
    assert "reaim" not in t["gap"]  # nor to re-aim


def test_replaying_a_policys_own_recorded_episodes_reproduces_its_actions(bundle, tmp_path):
    """`s2r record --policy` acts on the frames it writes, decoded and adapted by the replay's path, at the state
    its logged JointState gives: `s2r replay` of that log gives the same actions (open-loop error under 1% of
    the action range), at the robot's own state."""
    log = tmp_path / "own.mcap"
    r = run_cli("record", "--out", str(log), "--episodes", "2", "--seed", "9", "--log-size", "128",
                "--policy", str(bundle))
    assert r.returncode == 0, r.stderr[-2000:]
    r = run_cli("replay", "--policy", str(bundle), "--mcap", str(log), "--out", str(tmp_path / "o"), "--no-figures")
    assert r.returncode == 0, r.stderr[-2000:]
    (t,) = json.loads((tmp_path / "o" / "report.json").read_text())["files"][0]["topics"]
    assert t["state"]["source"] == "/joint_states" and t["state"]["frames_without"] == 0
    ol = t["gap"]["open_loop_error"]
    assert ol["frames"] >= 2 and ol["mean"] < 0.01 * 2, ol
    # the pad misses need the tcp's orientation, which the logged joint states give on every frame
    assert ol["miss_fraction"] == 0.0 and ol["pad_miss_fraction"] == 0.0, ol
    # re-driven by the policy that drove it, the log's episodes end where they ended: no offset ever collects
    assert t["gap"]["virtual_loop"] == dict(score=0.0, success=1.0, never_closed=0.0, episodes=2)
    # nor does moving its picture explain anything: the camera is where the policy saw it
    assert t["gap"]["reaim"]["shift_px"] == [0, 0] and t["gap"]["reaim"]["criterion_before"] == 0.0
    # in batches of 5 frames: each batch's last frame still has its JointState, logged just after it
    r = run_cli("replay", "--policy", str(bundle), "--mcap", str(log), "--out", str(tmp_path / "b"), "--no-figures",
                "--batch", "5")
    assert r.returncode == 0, r.stderr[-2000:]
    (b,) = json.loads((tmp_path / "b" / "report.json").read_text())["files"][0]["topics"]
    bo = b["gap"]["open_loop_error"]  # the same decisions (a batch's size moves the floats in their last digits)
    assert b["state"]["frames_without"] == 0 and bo["frames"] == ol["frames"] and bo["pad_miss_fraction"] == 0.0
    assert bo["mean"] == pytest.approx(ol["mean"], rel=1e-3, abs=1e-6)


def test_the_object_the_gripper_held_is_measured_against_the_training_dice(bundle, tmp_path):
    """The edge of what the log's fingers closed on (their opening where it reads as holding, plus the pads'
    squeeze) beside the dice the bundle was trained on (policy.json); a log whose fingers never held anything,
    or that has no finger joints, is said to be of unknown size."""
    from s2r import contract

    logs = tmp_path / "logs"
    logs.mkdir()
    open_ = contract.GRIPPER.stroke
    cases = {"small": [open_, open_, 0.014 - contract.PAD_SQUEEZE_M] * 2,
             "usual": [open_, 0.02 - contract.PAD_SQUEEZE_M] * 3, "air": [open_, 0.0, 0.0], "none": None}
    for name, openings in cases.items():
        mf.write_ros2(logs / f"{name}.mcap", {"/cam/image": ("raw", "rgb8")}, frames=len(openings or [0, 0]),
                      gen3_joints=True, openings=openings)
    r = run_cli("replay", "--policy", str(bundle), "--mcap", str(logs), "--out", str(tmp_path / "o"), "--no-figures")
    assert r.returncode == 0, r.stderr[-2000:]
    got = {Path(f["file"]).stem: f["topics"][0]["object"]
           for f in json.loads((tmp_path / "o" / "report.json").read_text())["files"]}
    assert got["small"]["trained_edge_m"] == [0.016, 0.025]
    assert abs(got["small"]["edge_m"] - 0.014) < 1e-6 and got["small"]["messages"] == 2
    assert got["small"]["outside_training"] is True and "14.0 mm" in got["small"]["note"]
    assert abs(got["usual"]["edge_m"] - 0.02) < 1e-6 and got["usual"]["outside_training"] is False
    for name in ("air", "none"):
        assert got[name]["edge_m"] is None and "size unknown" in got[name]["note"]


def test_a_prediction_for_an_object_outside_the_training_dice_says_so():
    from s2r.deploy.joints import object_report
    from s2r.deploy.replayer import _caution_object

    meta = {"object": {"dice_edge_m": [0.016, 0.025]}}
    rep = dict(prediction=dict(predicted_success=0.8, caution=None),
               object=object_report(dict(edge_m=0.0139, messages=9), meta))
    _caution_object(rep)
    assert "about 14 mm, outside the 16-25 mm dice" in rep["prediction"]["caution"]
    inside = dict(prediction=dict(predicted_success=0.8, caution="an earlier one"),
                  object=object_report(dict(edge_m=0.0205, messages=9), meta))
    _caution_object(inside)
    assert inside["prediction"]["caution"] == "an earlier one"
    old = object_report(dict(edge_m=0.0139, messages=9), {})
    assert old["outside_training"] is None and "re-export" in old["note"]


def test_the_edge_read_from_an_expert_log_is_the_simulated_dice(tmp_path):
    """On the real simulator: the expert's grasps of 13-15 mm dice (the small_dice domain) read as 12.5-16.5 mm (the
    pads' squeeze varies by about a millimetre a grasp), outside the shipped bundle's 16-25 mm."""
    log = tmp_path / "small.mcap"
    r = run_cli("record", "--out", str(log), "--episodes", "3", "--seed", "4000000", "--log-size", "64",
                "--profile", str(ROOT / "randomizers" / "domains" / "second_set" / "small_dice.yaml"))
    assert r.returncode == 0, r.stderr[-2000:]
    r = run_cli("replay", "--policy", str(ROOT / "s2r" / "pretrained" / "gen3_grasp_dice"), "--mcap", str(log),
                "--out", str(tmp_path / "o"), "--no-figures", "--no-tta")
    assert r.returncode == 0, r.stderr[-2000:]
    (t,) = json.loads((tmp_path / "o" / "report.json").read_text())["files"][0]["topics"]
    assert 0.0125 <= t["object"]["edge_m"] <= 0.0165 and t["object"]["outside_training"] is True, t["object"]


def test_empty_compressed_frames_are_named_not_left_to_opencv():
    from s2r.deploy.decode import decode_compressed

    for fmt, data, why in (("jpeg", b"", "empty data"), ("16UC1; png compressed", b"", "empty data"),
                           ("16UC1; compressedDepth", b"x" * 12, "no image after its 12-byte header")):
        with pytest.raises(ValueError, match=why):
            decode_compressed({"format": fmt, "data": data})


def test_a_log_that_reads_as_a_camera_off_its_calibration_gets_no_prediction():
    from s2r.deploy.replayer import _refuse_camera
    from s2r.gap.reaim import CAMERA_OFF_PX, camera_off

    assert camera_off(dict(shift_px=[15, -2]), 64) == 15 and camera_off(dict(shift_px=[-3, 7]), 64) is None
    assert camera_off(dict(shift_px=[0, -16]), 128) == CAMERA_OFF_PX and camera_off(dict(shift_px=None), 64) is None
    made = dict(predicted_success=0.7, interval95=[0.6, 0.8], caution="an earlier one")
    rep = dict(gap=dict(reaim=dict(shift_px=[15, -2], camera_off_px=15)), prediction=dict(made))
    _refuse_camera(rep)
    assert rep["prediction"]["predicted_success"] is None and rep["prediction"]["unvalidated"] == made
    assert "a camera about 15 px" in rep["prediction"]["note"] and "+15, -2 px" in rep["prediction"]["note"]
    refused = dict(gap=dict(reaim=dict(shift_px=[-12, 8], camera_off_px=12)),
                   prediction=dict(predicted_success=None, note="outside the calibrated range"))
    _refuse_camera(refused)
    assert refused["prediction"]["note"].startswith("outside the calibrated range; the frames read as a camera")
    for calm in (dict(shift_px=[3, 1], camera_off_px=None), None):
        rep = dict(gap=dict(reaim=calm), prediction=dict(made))
        _refuse_camera(rep)
        assert rep["prediction"] == made


def test_record_depth_logs_the_registered_depth_and_leaves_the_colour_frames_alone(tmp_path):
    """`s2r record --depth`: the wrist depth as a 16UC1 Image in the colour camera's frame, with its CameraInfo,
    which `s2r replay` pairs and reports as a depth stream, and from which it reads the camera's mount (here
    nudged_camera's: turned 0.05-0.065 rad about each axis, moved 10-14 mm along each); the JPEGs are the same bytes
    as a log without it."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    from s2r.record import DEPTH_TOPIC

    def messages(path, topic):
        with open(path, "rb") as f:
            return [m for *_, m in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages(
                topics=[topic])]

    logs = {}
    for name, extra in (("rgbd", ["--depth"]), ("rgb", [])):
        logs[name] = tmp_path / f"{name}.mcap"
        r = run_cli("record", "--out", str(logs[name]), "--episodes", "1", "--seed", "3", "--log-size", "64",
                    "--profile", "nudged_camera", *extra)
        assert r.returncode == 0, r.stderr[-2000:]
    jpegs = {n: [bytes(m.data) for m in messages(p, IMAGE)] for n, p in logs.items()}
    assert jpegs["rgbd"] == jpegs["rgb"] and len(jpegs["rgb"]) > 3
    depth = messages(logs["rgbd"], DEPTH_TOPIC)
    assert len(depth) == len(jpegs["rgb"]) and not messages(logs["rgb"], DEPTH_TOPIC)
    d = depth[0]
    assert (d.encoding, d.height, d.width, d.step, d.header.frame_id) == ("16UC1", 64, 64, 128, "camera_color_frame")
    mm = np.frombuffer(bytes(d.data), "<u2")
    assert 200 < np.median(mm) < 600  # the camera 20-60 cm from the table at an episode's start
    r = run_cli("replay", "--policy", str(ROOT / "s2r" / "pretrained" / "gen3_grasp_dice"), "--mcap",
                str(logs["rgbd"]), "--out", str(tmp_path / "o"), "--no-reaim", "--no-virtual-loop")
    assert r.returncode == 0, r.stderr[-2000:]
    topics = {t["topic"]: t for t in json.loads((tmp_path / "o" / "report.json").read_text())["files"][0]["topics"]}
    rep = topics[DEPTH_TOPIC]
    assert rep["kind"] == "depth" and rep["camera_info"] == DEPTH_TOPIC.replace("image_raw", "camera_info")
    assert rep["depth"]["valid_fraction"] == 1.0 and 0.1 < rep["depth"]["median_m"] < 0.6
    mount = rep["camera_mount"]
    assert all(0.045 < w < 0.07 for w in mount["tilt_rad"]) and 0.008 < mount["along_view_m"] < 0.016, mount
    assert all(0.007 < d < 0.018 for d in mount["across_view_m"]), mount  # 10-14 mm across too, from its grasp
    assert "turned +0.0" in (tmp_path / "o" / "report.md").read_text()
    # the shipped bundle was trained on `full`'s +-0.05 rad and +-10 mm (policy.json's camera_mount): this is outside
    assert mount["outside_training"] == ["tilt x", "along the view", "across x", "across y"]
    caution = topics[IMAGE]["prediction"]["caution"]
    assert "outside the offsets this policy was trained on" in caution and "--camera-mount" in caution
    assert "outside the offsets this policy was trained on (tilt x" in (tmp_path / "o" / "report.md").read_text()


def test_a_camera_mounted_as_a_log_reads_it_is_read_back_and_its_eval_command_runs(tmp_path):
    """The matched camera's round trip: a profile from randomizers.profiles.with_mount (turned +0.04 / -0.025 rad
    about the optical x / y axes, moved +9 mm along the view and +12 / -8 mm across it), recorded with depth, reads
    back as that mount in `s2r replay` (the move across from the dice of the grasps), whose report gives the
    `s2r eval --camera-mount ... --camera-across ...` command that mounts the camera so, and that command runs."""
    import shlex

    from s2r.randomizers.profiles import with_mount

    profile = tmp_path / "mounted.json"
    profile.write_text(json.dumps(with_mount("none", (0.04, -0.025), 0.009, (0.012, -0.008))))
    log = tmp_path / "m.mcap"
    r = run_cli("record", "--out", str(log), "--episodes", "2", "--seed", "5", "--log-size", "64",
                "--profile", str(profile), "--depth")
    assert r.returncode == 0, r.stderr[-2000:]
    bundle = ROOT / "s2r" / "pretrained" / "gen3_grasp_dice"
    r = run_cli("replay", "--policy", str(bundle), "--mcap", str(log), "--out", str(tmp_path / "o"), "--no-reaim",
                "--no-virtual-loop")
    assert r.returncode == 0, r.stderr[-2000:]
    from s2r.record import DEPTH_TOPIC

    topics = {t["topic"]: t for t in json.loads((tmp_path / "o" / "report.json").read_text())["files"][0]["topics"]}
    mount = topics[DEPTH_TOPIC]["camera_mount"]
    assert np.allclose(mount["tilt_rad"], [0.04, -0.025], atol=0.004) and abs(mount["along_view_m"] - 0.009) < 0.0015
    assert np.allclose(mount["across_view_m"], [0.012, -0.008], atol=0.003) and mount["sightings"] >= 4, mount
    assert mount["uncertainty"]["episodes_read"] == 2 and None not in mount["uncertainty"]["se"]
    assert mount["outside_training"] == ["across x"]  # 12 mm across, training's `full` +-10 mm
    line = next(x for x in (tmp_path / "o" / "report.md").read_text().splitlines() if "eval --policy" in x)
    cmd = shlex.split(line.split("`s2r ")[-1].split("`")[0])
    out = tmp_path / "eval.json"
    r = run_cli(*[str(out) if a == "eval.json" else a for a in cmd], "--episodes", "1", "--profile", str(profile))
    assert r.returncode == 0, r.stderr[-2000:]
    rep = json.loads(out.read_text())
    assert np.allclose(rep["camera_mount"], [*mount["tilt_rad"], mount["along_view_m"]], atol=1e-4)
    assert np.allclose(rep["camera_across"], mount["across_view_m"], atol=1e-4)
    assert np.allclose(rep["camera_mount_se"], mount["uncertainty"]["se"], atol=1e-4)  # drawn within its errors
    assert rep["profile"]["camera"]["offset_rpy"]["per_axis"][2] == {"fixed": 0.0}  # the rest as the profile had it
