"""Camera messages -> numpy images: ROS 2 Image / CompressedImage, Foxglove RawImage / CompressedImage.

Every decoder returns ``Decoded(image, kind, encoding)``: ``kind`` is ``color`` (uint8 RGB, H x W x 3), ``mono``
(uint8 H x W x 1) or ``depth`` (float32 metres, H x W x 1; ``16UC1`` and ``mono16`` are millimetres, as depth
cameras publish them). ``reduce`` (1, 2, 4, 8) asks JPEG/PNG decoding for a
smaller image straight from the codec (libjpeg's DCT scaling): the policy sees 64 x 64, so a 640 x 480 frame need
not be decoded in full.
"""

from __future__ import annotations

import base64
import struct
from dataclasses import dataclass

import cv2
import numpy as np

RAW_ENCODINGS = ("rgb8", "bgr8", "rgba8", "bgra8", "mono8", "8UC1", "mono16", "16UC1", "32FC1", "bayer_rggb8",
                 "bayer_bggr8", "bayer_gbrg8", "bayer_grbg8", "yuv422", "uyvy", "yuv422_yuy2", "yuyv")
COMPRESSED_FORMATS = ("jpeg", "jpg", "png", "webp", "<enc>; jpeg compressed <enc>", "<enc>; png compressed",
                      "16UC1; compressedDepth", "32FC1; compressedDepth")
IMAGE_SCHEMAS = {
    "sensor_msgs/msg/Image": "raw", "sensor_msgs/Image": "raw",
    "sensor_msgs/msg/CompressedImage": "compressed", "sensor_msgs/CompressedImage": "compressed",
    "foxglove.RawImage": "raw", "foxglove.CompressedImage": "compressed",
    "foxglove_msgs/msg/RawImage": "raw", "foxglove_msgs/msg/CompressedImage": "compressed",
}
CAMERA_INFO_SCHEMAS = ("sensor_msgs/msg/CameraInfo", "sensor_msgs/CameraInfo", "foxglove.CameraCalibration",
                       "foxglove_msgs/msg/CameraCalibration")
_REDUCED = {1: (cv2.IMREAD_COLOR, cv2.IMREAD_GRAYSCALE), 2: (cv2.IMREAD_REDUCED_COLOR_2, cv2.IMREAD_REDUCED_GRAYSCALE_2),
            4: (cv2.IMREAD_REDUCED_COLOR_4, cv2.IMREAD_REDUCED_GRAYSCALE_4),
            8: (cv2.IMREAD_REDUCED_COLOR_8, cv2.IMREAD_REDUCED_GRAYSCALE_8)}


class UnsupportedEncoding(ValueError):
    """An image encoding s2r does not decode; the message names it and the supported ones."""


@dataclass
class Decoded:
    image: np.ndarray
    kind: str
    encoding: str
    scale: float = 1.0
    """decoded size / original size (JPEG reduced decoding)"""


def field(msg, name, default=None):
    if isinstance(msg, dict):
        return msg.get(name, default)
    return getattr(msg, name, default)


def raw_bytes(msg, name: str = "data") -> bytes:
    data = field(msg, name, b"")
    if isinstance(data, str):  # JSON-encoded Foxglove messages carry base64
        return base64.b64decode(data)
    return bytes(data)


def stamp_ns(msg) -> int | None:
    """header.stamp (ROS 2) or timestamp (Foxglove) in ns, None when the message has none."""
    h = field(msg, "header")
    t = field(h, "stamp") if h is not None else field(msg, "timestamp")
    if t is None:
        return None
    sec = field(t, "sec", field(t, "seconds", field(t, "secs", 0))) or 0  # ROS 2 / Foxglove / ROS 1
    nsec = field(t, "nanosec", field(t, "nanos", field(t, "nsec", field(t, "nsecs", 0)))) or 0
    total = int(sec) * 1_000_000_000 + int(nsec)
    return total if total > 0 else None


def frame_id(msg) -> str:
    """header.frame_id (ROS) or frame_id (Foxglove); "" when the message has none."""
    h = field(msg, "header")
    return str((field(h, "frame_id") if h is not None else None) or field(msg, "frame_id", "") or "")


def decode_raw(msg) -> Decoded:
    enc = str(field(msg, "encoding", "")).strip()  # writers that pad the field (" rgb8 ") mean the same
    h, w = int(field(msg, "height", 0)), int(field(msg, "width", 0))
    step = int(field(msg, "step", 0) or 0)
    big = bool(field(msg, "is_bigendian", 0))
    data = raw_bytes(msg)
    if h <= 0 or w <= 0:
        raise ValueError(f"image has size {w}x{h}")
    if not data:
        raise ValueError("empty data")
    e = enc.lower()

    def rows(bpp: int, dtype=np.uint8, ch: int = 1) -> np.ndarray:
        s = step or w * bpp
        if len(data) < s * (h - 1) + w * bpp:
            raise ValueError(f"{enc} image {w}x{h}: {len(data)} bytes, expected {s * h}")
        buf = np.frombuffer(data, np.uint8, count=s * h if len(data) >= s * h else len(data))
        if len(buf) < s * h:
            buf = np.pad(buf, (0, s * h - len(buf)))
        arr = buf.reshape(h, s)
        # views where the layout allows (no padding, native byte order): a 192 MB frame is not copied twice
        arr = arr[:, :w * bpp] if s == w * bpp else np.ascontiguousarray(arr[:, :w * bpp])
        dt = np.dtype(dtype).newbyteorder(">" if big else "<")
        return arr.view(dt).reshape(h, w, ch).astype(np.dtype(dtype).newbyteorder("="), copy=False)

    if e in ("rgb8", "bgr8"):
        img = rows(3, ch=3)
        return Decoded(img if e == "rgb8" else img[..., ::-1], "color", enc)
    if e in ("rgba8", "bgra8"):
        img = rows(4, ch=4)[..., :3]
        return Decoded(img if e == "rgba8" else img[..., ::-1], "color", enc)
    if e in ("mono8", "8uc1"):
        return Decoded(rows(1), "mono", enc)
    if e in ("16uc1", "mono16"):  # mono16 is what depth cameras publish (RealSense, image_pipeline): mm
        return Decoded(rows(2, np.uint16).astype(np.float32) / 1000.0, "depth", enc)
    if e == "32fc1":
        return Decoded(rows(4, np.float32), "depth", enc)
    if e.startswith("bayer_") and e.endswith("8"):
        code = {"bayer_rggb8": cv2.COLOR_BayerBG2RGB, "bayer_bggr8": cv2.COLOR_BayerRG2RGB,
                "bayer_gbrg8": cv2.COLOR_BayerGR2RGB, "bayer_grbg8": cv2.COLOR_BayerGB2RGB}.get(e)
        if code is not None:
            return Decoded(cv2.cvtColor(rows(1)[..., 0], code), "color", enc)
    if e in ("yuv422", "uyvy", "yuv422_yuy2", "yuyv"):
        packed = rows(2, ch=2)
        code = cv2.COLOR_YUV2RGB_UYVY if e in ("yuv422", "uyvy") else cv2.COLOR_YUV2RGB_YUYV
        return Decoded(cv2.cvtColor(packed, code), "color", enc)
    raise UnsupportedEncoding(f"unsupported raw image encoding {enc!r}; supported: {', '.join(RAW_ENCODINGS)}")


def decode_compressed(msg, reduce: int = 1) -> Decoded:
    fmt = str(field(msg, "format", "")).strip()
    data = raw_bytes(msg)
    if not data:  # (OpenCV would answer with an assertion's text)
        raise ValueError("empty data")
    f = fmt.lower()
    if "compresseddepth" in f:
        return _compressed_depth(fmt, data)
    base = f.split(";")[0].strip()
    codec = f.split(";")[-1].strip()
    if not any(k in codec for k in ("jpeg", "jpg", "png", "webp")) and base not in ("jpeg", "jpg", "png", "webp"):
        raise UnsupportedEncoding(f"unsupported compressed format {fmt!r}; supported: {', '.join(COMPRESSED_FORMATS)}")
    buf = np.frombuffer(data, np.uint8)
    if base.startswith(("16uc1", "mono16")) or ("png" in codec and base == "16uc1"):
        img = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED)
        if img is None:
            raise ValueError(f"corrupt {fmt} frame ({len(data)} bytes)")
        if img.dtype != np.uint16:
            raise ValueError(f"{fmt} frame holds {img.dtype} pixels, not 16-bit")
        return Decoded(img.astype(np.float32)[..., None] / 1000.0, "depth", fmt)
    mono = base.startswith(("mono", "8uc1"))
    r = reduce if "jpeg" in codec or "jpg" in codec or base in ("jpeg", "jpg") else 1
    flag = _REDUCED[r][1 if mono else 0]
    img = cv2.imdecode(buf, flag)
    if img is None:
        raise ValueError(f"corrupt {fmt} frame ({len(data)} bytes)")
    if mono:
        return Decoded(img[..., None], "mono", fmt, 1.0 / r)
    return Decoded(cv2.cvtColor(img, cv2.COLOR_BGR2RGB), "color", fmt, 1.0 / r)


def _compressed_depth(fmt: str, data: bytes) -> Decoded:
    """image_transport's compressedDepth: a 12-byte config header (format, depth quantization a, b), then PNG."""
    if len(data) <= 12:
        raise ValueError("compressedDepth frame with no image after its 12-byte header")
    png = np.frombuffer(data[12:], np.uint8)
    img = cv2.imdecode(png, cv2.IMREAD_UNCHANGED)
    if img is None:
        raise ValueError(f"corrupt {fmt} frame ({len(data)} bytes)")
    if fmt.lower().startswith("32fc1"):
        _, a, b = struct.unpack("<iff", data[:12])
        inv = img.astype(np.float32)
        depth = np.where(inv > 0, a / (inv - b), 0.0).astype(np.float32)
        return Decoded(depth[..., None], "depth", fmt)
    return Decoded(img.astype(np.float32)[..., None] / 1000.0, "depth", fmt)


def decode(kind: str, msg, reduce: int = 1) -> Decoded:
    return decode_raw(msg) if kind == "raw" else decode_compressed(msg, reduce)


def raw_size(msg) -> tuple[int, int] | None:
    """(width, height) of a raw image from its fields (None when they are not positive)."""
    w, h = int(field(msg, "width", 0) or 0), int(field(msg, "height", 0) or 0)
    return (w, h) if w > 0 and h > 0 else None


def compressed_size_hint(msg) -> tuple[int, int] | None:
    """(width, height) of a JPEG/PNG without decoding it, from its header; None if unknown."""
    data = raw_bytes(msg)
    if data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) >= 24:
        return struct.unpack(">II", data[16:24])
    if data[:2] == b"\xff\xd8":
        i = 2
        while i + 9 < len(data):
            if data[i] != 0xFF:
                return None
            marker = data[i + 1]
            seg = struct.unpack(">H", data[i + 2:i + 4])[0]
            if marker in (0xC0, 0xC1, 0xC2):
                h, w = struct.unpack(">HH", data[i + 5:i + 9])
                return w, h
            i += 2 + seg
    return None
