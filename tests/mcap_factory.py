"""MCAP logs the tests write themselves, with the mcap writer libraries: every image encoding s2r reads."""

from __future__ import annotations

import base64
import json
import struct
from pathlib import Path

import cv2
import numpy as np

from s2r.deploy.ros2msgs import SCHEMAS, header

T0 = 1_700_000_000_000_000_000


def test_image(h: int = 48, w: int = 64, seed: int = 0) -> np.ndarray:
    """A smooth RGB image (codecs keep it) with a red square: colour order mistakes show."""
    yy, xx = np.mgrid[0:h, 0:w]
    img = np.stack([xx * 255 // w, yy * 255 // h, np.full_like(xx, 90 + 20 * seed)], -1).astype(np.uint8)
    img[h // 4:h // 2, w // 4:w // 2] = (230, 20, 20)
    return img


def encode_raw(img: np.ndarray, encoding: str) -> tuple[bytes, int]:
    """RGB uint8 -> (data, step) in a ROS image encoding."""
    e = encoding.lower()
    grey = cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)
    if e == "rgb8":
        out = img
    elif e == "bgr8":
        out = img[..., ::-1]
    elif e == "rgba8":
        out = np.dstack([img, np.full(img.shape[:2], 255, np.uint8)])
    elif e == "bgra8":
        out = np.dstack([img[..., ::-1], np.full(img.shape[:2], 255, np.uint8)])
    elif e == "mono8":
        out = grey
    elif e in ("16uc1", "mono16"):  # mono16 is a depth camera's image in mm (realsense, ros2 image_pipeline)
        out = (grey.astype(np.uint16) * 10 + 300)  # mm
    elif e == "32fc1":
        out = grey.astype(np.float32) / 100 + 0.3  # m
    elif e.startswith("bayer_"):
        pattern = e[6:10]
        out = np.zeros(img.shape[:2], np.uint8)
        chan = {"r": 0, "g": 1, "b": 2}
        for dy in (0, 1):
            for dx in (0, 1):
                c = chan[pattern[dy * 2 + dx]]
                out[dy::2, dx::2] = img[dy::2, dx::2, c]
    elif e in ("yuv422", "uyvy", "yuv422_yuy2", "yuyv"):
        # BT.601 video range, what UYVY / YUYV cameras send
        r, g, b = (img[..., k].astype(np.float64) for k in range(3))
        y = np.round(16 + 0.257 * r + 0.504 * g + 0.098 * b).astype(np.int32)
        u = np.round(128 - 0.148 * r - 0.291 * g + 0.439 * b).astype(np.int32)
        v = np.round(128 + 0.439 * r - 0.368 * g - 0.071 * b).astype(np.int32)
        uu = ((u[:, 0::2] + u[:, 1::2]) // 2).astype(np.uint8)
        vv = ((v[:, 0::2] + v[:, 1::2]) // 2).astype(np.uint8)
        out = np.zeros((img.shape[0], img.shape[1] * 2), np.uint8)
        if e in ("yuv422", "uyvy"):
            out[:, 0::4], out[:, 1::4], out[:, 2::4], out[:, 3::4] = uu, y[:, 0::2], vv, y[:, 1::2]
        else:
            out[:, 0::4], out[:, 1::4], out[:, 2::4], out[:, 3::4] = y[:, 0::2], uu, y[:, 1::2], vv
    else:
        raise ValueError(encoding)
    out = np.ascontiguousarray(out)
    return out.tobytes(), out.strides[0]


def encode_compressed(img: np.ndarray, fmt: str) -> bytes:
    f = fmt.lower()
    grey = cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)
    if "compresseddepth" in f:
        depth = grey.astype(np.uint16) * 10 + 300
        ok, png = cv2.imencode(".png", depth)
        return struct.pack("<iff", 0, 0.0, 0.0) + png.tobytes()
    if f.startswith(("16uc1", "mono16")):
        ok, png = cv2.imencode(".png", grey.astype(np.uint16) * 10 + 300)
        return png.tobytes()
    if f.startswith("mono8"):
        ok, buf = cv2.imencode(".jpg" if "jpeg" in f else ".png", grey)
        return buf.tobytes()
    ext = ".png" if "png" in f else ".jpg"
    ok, buf = cv2.imencode(ext, img[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, 95])
    return buf.tobytes()


def write_ros2(path: Path, topics: dict[str, tuple[str, str]], frames: int = 3, size=(48, 64),
               camera_info: bool = True, corrupt: set[int] = frozenset(), compression: str = "zstd",
               extra_joint_states: bool = False, chunk_size: int = 1024 * 1024, enable_crcs: bool = True,
               calibrations: dict | None = None, gen3_joints: bool = False, openings: list | None = None) -> Path:
    """topics: name -> ("raw", encoding) | ("compressed", format). Returns the path. ``calibrations``: image topic
    -> (calibration topic, frame_id, (height, width) it states, fx) in place of <namespace>/camera_info (fx 0: an
    all-zero K); the image then carries that frame_id. ``openings``: with gen3_joints, the pads' opening (m) at
    each frame, as the two finger joints of a Robotiq 2F-85 driver (half the opening each)."""
    from mcap_ros2.writer import Writer

    h, w = size
    with open(path, "wb") as f:
        wr = Writer(f, compression=compression, chunk_size=chunk_size, enable_crcs=enable_crcs)
        sch = {k: wr.register_msgdef(k, v) for k, v in SCHEMAS.items()}
        for i in range(frames):
            t = T0 + i * 100_000_000
            img = test_image(h, w, i)
            for topic, (kind, enc) in topics.items():
                info, fid, (ih, iw), fx = (calibrations or {}).get(
                    topic, (topic.rsplit("/", 1)[0] + "/camera_info", "camera", (h, w), 60.0))
                hd = header(t, fid)
                if camera_info:
                    wr.write_message(info, sch["sensor_msgs/msg/CameraInfo"], {
                        "header": hd, "height": ih, "width": iw, "distortion_model": "plumb_bob", "d": [0.0] * 5,
                        "k": [fx, 0, iw / 2 if fx else 0, 0, fx, ih / 2 if fx else 0, 0, 0, 1 if fx else 0],
                        "r": [1.0, 0, 0, 0, 1, 0, 0, 0, 1],
                        "p": [fx, 0, iw / 2, 0, 0, fx, ih / 2, 0, 0, 0, 1, 0], "binning_x": 0, "binning_y": 0,
                        "roi": {"x_offset": 0, "y_offset": 0, "height": 0, "width": 0, "do_rectify": False}},
                        log_time=t, publish_time=t)
                if kind == "raw":
                    data, step = encode_raw(img, enc)
                    msg = {"header": hd, "height": h, "width": w, "encoding": enc, "is_bigendian": 0, "step": step,
                           "data": data if i not in corrupt else data[: len(data) // 3]}
                    wr.write_message(topic, sch["sensor_msgs/msg/Image"], msg, log_time=t, publish_time=t)
                else:
                    data = encode_compressed(img, enc) if i not in corrupt else b"\xff\xd8garbage"
                    wr.write_message(topic, sch["sensor_msgs/msg/CompressedImage"],
                                     {"header": hd, "format": enc, "data": data}, log_time=t, publish_time=t)
            if gen3_joints:  # a real driver's names (ros2_kortex), the arm moving a little each frame
                fingers = ["robotiq_85_left_knuckle_joint", "robotiq_85_right_knuckle_joint"] if openings else []
                q = gen3_q(i).tolist() + ([openings[i] / 2] * 2 if openings else [])
                wr.write_message("/joint_states", sch["sensor_msgs/msg/JointState"], {
                    "header": header(t, "base"), "name": [f"gen3_joint_{k}" for k in range(1, 8)] + fingers,
                    "position": q, "velocity": [0.0] * len(q), "effort": []}, log_time=t, publish_time=t)
            if extra_joint_states:
                wr.write_message("/joint_states", sch["sensor_msgs/msg/JointState"], {
                    "header": header(t, "base"), "name": ["a"], "position": [0.1], "velocity": [0.0], "effort": []},
                    log_time=t, publish_time=t)
        wr.finish()
    return path


def gen3_q(i: int):
    """The arm's joint angles at frame i of a gen3_joints log."""
    return np.array([0.0, 0.4, 0.0, 1.9, 0.0, 0.8, 1.57]) + 0.05 * i


def write_joint_states_only(path: Path) -> Path:
    from mcap_ros2.writer import Writer

    with open(path, "wb") as f:
        wr = Writer(f)
        s = wr.register_msgdef("sensor_msgs/msg/JointState", SCHEMAS["sensor_msgs/msg/JointState"])
        for i in range(3):
            wr.write_message("/joint_states", s, {"header": header(T0 + i, "base"), "name": ["a"], "position": [0.0],
                                                  "velocity": [], "effort": []}, log_time=T0 + i)
        wr.finish()
    return path


def _foxglove_classes(shuffled: bool):
    """Foxglove CompressedImage / RawImage protobuf classes built at run time. ``shuffled`` numbers the fields
    unlike the published schema (as the shared demo log does): decoding must use the schema in the file."""
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    fdp = descriptor_pb2.FileDescriptorProto(name=f"foxglove_test_{int(shuffled)}.proto", package="foxglove",
                                             syntax="proto3")
    T = descriptor_pb2.FieldDescriptorProto
    specs = {
        "CompressedImage": [("frame_id", T.TYPE_STRING), ("format", T.TYPE_STRING), ("data", T.TYPE_BYTES)],
        "RawImage": [("frame_id", T.TYPE_STRING), ("width", T.TYPE_FIXED32), ("height", T.TYPE_FIXED32),
                     ("encoding", T.TYPE_STRING), ("step", T.TYPE_FIXED32), ("data", T.TYPE_BYTES)],
    }
    for name, fields in specs.items():
        m = fdp.message_type.add(name=name)
        nums = list(range(1, len(fields) + 1))
        if shuffled:
            nums = nums[::-1]
        for (fname, ftype), num in zip(fields, nums):
            m.field.add(name=fname, number=num, type=ftype, label=T.LABEL_OPTIONAL)
    pool = descriptor_pool.DescriptorPool()
    fd = pool.Add(fdp)
    return {n: message_factory.GetMessageClass(fd.message_types_by_name[n]) for n in specs}


def write_foxglove_protobuf(path: Path, frames: int = 3, shuffled: bool = True) -> Path:
    from mcap_protobuf.writer import Writer

    cls = _foxglove_classes(shuffled)
    with open(path, "wb") as f, Writer(f) as wr:
        for i in range(frames):
            img = test_image(seed=i)
            t = T0 + i * 100_000_000
            c = cls["CompressedImage"](frame_id="cam", format="png", data=encode_compressed(img, "png"))
            wr.write_message("/cam/compressed", c, log_time=t, publish_time=t)
            data, step = encode_raw(img, "bgr8")
            r = cls["RawImage"](frame_id="cam", width=img.shape[1], height=img.shape[0], encoding="bgr8", step=step,
                                data=data)
            wr.write_message("/cam/raw", r, log_time=t, publish_time=t)
    return path


def write_foxglove_json(path: Path, frames: int = 3) -> Path:
    from mcap.writer import Writer

    with open(path, "wb") as f:
        wr = Writer(f)
        wr.start()
        sc = wr.register_schema("foxglove.CompressedImage", "jsonschema", json.dumps({"type": "object"}).encode())
        sr = wr.register_schema("foxglove.RawImage", "jsonschema", json.dumps({"type": "object"}).encode())
        cc = wr.register_channel("/json/compressed", "json", sc)
        cr = wr.register_channel("/json/raw", "json", sr)
        for i in range(frames):
            img = test_image(seed=i)
            t = T0 + i * 100_000_000
            stamp = {"sec": t // 10**9, "nsec": t % 10**9}
            c = {"timestamp": stamp, "frame_id": "cam", "format": "jpeg",
                 "data": base64.b64encode(encode_compressed(img, "jpeg")).decode()}
            wr.add_message(cc, log_time=t, data=json.dumps(c).encode(), publish_time=t)
            data, step = encode_raw(img, "rgb8")
            r = {"timestamp": stamp, "frame_id": "cam", "width": img.shape[1], "height": img.shape[0],
                 "encoding": "rgb8", "step": step, "data": base64.b64encode(data).decode()}
            wr.add_message(cr, log_time=t, data=json.dumps(r).encode(), publish_time=t)
        wr.finish()
    return path


ROS1_IMAGE = """std_msgs/Header header
uint32 height
uint32 width
string encoding
uint8 is_bigendian
uint32 step
uint8[] data
================================================================================
MSG: std_msgs/Header
uint32 seq
time stamp
string frame_id
"""


def write_ros1(path: Path, frames: int = 3, size=(48, 64)) -> Path:
    """A ROS 1-profile MCAP (ros1msg schemas, ROS 1 serialization), as `mcap convert` writes from a .bag."""
    from mcap_ros1._vendor.genpy.dynamic import generate_dynamic
    from mcap_ros1.writer import Writer

    classes = generate_dynamic("sensor_msgs/Image", ROS1_IMAGE)
    Image, Header = classes["sensor_msgs/Image"], classes["std_msgs/Header"]
    h, w = size
    with open(path, "wb") as f:
        wr = Writer(f)
        for i in range(frames):
            data, step = encode_raw(test_image(h, w, i), "rgb8")
            m = Image(header=Header(seq=i, frame_id="camera"), height=h, width=w, encoding="rgb8", is_bigendian=0,
                      step=step, data=data)
            t = T0 + i * 100_000_000
            m.header.stamp.secs, m.header.stamp.nsecs = t // 10**9, t % 10**9
            wr.write_message("/camera/image_raw", m, log_time=t, publish_time=t)
        wr.finish()
    return path
