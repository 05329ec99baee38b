"""Stream camera frames out of MCAP files with the ``mcap`` library, in bounded memory.

The reader goes through the file once, chunk by chunk (zstd / lz4 as the file says), decoding messages with the
schema stored in the file (ROS 2 ``ros2msg`` via mcap-ros2-support, protobuf via the file's FileDescriptorSet,
JSON). A file cut short is read up to the cut and flagged ``truncated``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator, Optional

from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader, make_reader

from .decode import CAMERA_INFO_SCHEMAS, IMAGE_SCHEMAS, field as msg_field, stamp_ns

MAGIC = b"\x89MCAP0\r\n"


class LogError(ValueError):
    """A log that cannot be evaluated: the message names the file and what was wrong."""


@dataclass
class Message:
    topic: str
    schema: str
    kind: str  # raw | compressed | camera_info | joint_state | action | other
    log_time: int
    msg: object
    raw: bytes
    channel_id: int


@dataclass
class LogScan:
    path: Path
    topics: dict[str, str] = field(default_factory=dict)  # topic -> schema name
    counts: dict[str, int] = field(default_factory=dict)
    truncated: bool = False
    error: Optional[str] = None


def _json_decoder_factory():
    from mcap.decoder import DecoderFactory

    class JsonDecoderFactory(DecoderFactory):
        def decoder_for(self, message_encoding, schema):
            if message_encoding != "json":
                return None
            return lambda data: json.loads(data)

    return JsonDecoderFactory()


def _factories():
    from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoderFactory
    from mcap_ros2.decoder import DecoderFactory as Ros2DecoderFactory

    return [Ros2DecoderFactory(), ProtobufDecoderFactory(), _json_decoder_factory()]


def classify(schema: str) -> str:
    if schema in IMAGE_SCHEMAS:
        return IMAGE_SCHEMAS[schema]
    if schema in CAMERA_INFO_SCHEMAS:
        return "camera_info"
    if schema in ("sensor_msgs/msg/JointState", "sensor_msgs/JointState"):
        return "joint_state"
    if schema in ("std_msgs/msg/Float64MultiArray", "s2r/Action"):
        return "action"
    return "other"


def check_file(path: Path) -> None:
    if not path.exists():
        raise LogError(f"{path}: no such file")
    if path.stat().st_size == 0:
        raise LogError(f"{path}: empty file; pass an MCAP log")
    with open(path, "rb") as f:
        head = f.read(len(MAGIC))
    if head != MAGIC:
        raise LogError(f"{path}: not an MCAP file (bad magic); convert ROS 1 bags or db3 files to MCAP first "
                       "(e.g. `ros2 bag convert` or the mcap CLI)")


def scan(path: Path) -> LogScan:
    """Topics and schemas, from the summary when the file has one; else by streaming the whole file."""
    check_file(path)
    out = LogScan(path)
    try:
        with open(path, "rb") as f:
            summary = make_reader(f).get_summary()
        if summary is not None and summary.channels:
            counts = summary.statistics.channel_message_counts if summary.statistics else {}
            for cid, ch in summary.channels.items():
                sc = summary.schemas.get(ch.schema_id)
                out.topics[ch.topic] = sc.name if sc else ""
                out.counts[ch.topic] = int(counts.get(cid, 0))
            return out
    except (McapError, EOFError, ValueError, OSError, Exception):  # noqa: BLE001  (no usable summary)
        pass
    for m in iter_messages(path, decode=False, scan_result=out):
        out.counts[m.topic] = out.counts.get(m.topic, 0) + 1
    return out


def iter_messages(path: Path, topics: Optional[set[str]] = None, decode: bool = True,
                  scan_result: Optional[LogScan] = None) -> Iterator[Message]:
    """Every message in log order; decoded when its topic is wanted. Stops cleanly at a truncation."""
    factories = _factories() if decode else []
    decoders: dict[int, object] = {}
    with open(path, "rb") as f:
        reader = NonSeekingReader(f, decoder_factories=factories) if decode else NonSeekingReader(f)
        # file order, streaming: log_time_order=True would sort, i.e. load the whole log into memory
        it = reader.iter_messages(log_time_order=False)
        while True:
            try:
                schema, channel, message = next(it)
            except StopIteration:
                return
            except Exception as e:  # noqa: BLE001  (the file ends mid-record: read up to the cut)
                if scan_result is not None:
                    scan_result.truncated = True
                    scan_result.error = f"{type(e).__name__}: {e}"
                return
            name = schema.name if schema is not None else ""
            if scan_result is not None and channel.topic not in scan_result.topics:
                scan_result.topics[channel.topic] = name
            kind = classify(name)
            msg = None
            if decode and (topics is None or channel.topic in topics) and kind != "other":
                try:
                    dec = decoders.get(channel.id)
                    if dec is None:
                        dec = _decoder(factories, channel.message_encoding, schema)
                        decoders[channel.id] = dec
                    msg = dec(message.data) if dec is not None else None
                except Exception as e:  # noqa: BLE001  (a corrupt message: the caller counts it)
                    msg = e
            yield Message(channel.topic, name, kind, message.log_time, msg, message.data, channel.id)


def _decoder(factories, encoding: str, schema):
    for fac in factories:
        d = fac.decoder_for(encoding, schema)
        if d is not None:
            return d
    return None


def camera_info(msg) -> Optional[dict]:
    """K (fx, fy, cx, cy) and size from a CameraInfo / CameraCalibration message."""
    k = msg_field(msg, "k", msg_field(msg, "K"))
    if k is None:
        return None
    k = list(k)
    if len(k) < 9 or k[0] <= 0 or k[4] <= 0:
        return None
    return dict(fx=float(k[0]), fy=float(k[4]), cx=float(k[2]), cy=float(k[5]),
                width=int(msg_field(msg, "width", 0)), height=int(msg_field(msg, "height", 0)),
                frame_id=str(msg_field(msg_field(msg, "header", {}) or {}, "frame_id", msg_field(msg, "frame_id", ""))))


def info_topic_for(image_topic: str, info_topics: list[str]) -> Optional[str]:
    """The CameraInfo topic of an image topic: the one sharing the longest namespace prefix."""
    parts = image_topic.strip("/").split("/")
    best, best_len = None, 0
    for t in info_topics:
        q = t.strip("/").split("/")
        n = 0
        while n < min(len(parts), len(q)) and parts[n] == q[n]:
            n += 1
        if n > best_len:
            best, best_len = t, n
    return best


__all__ = ["LogError", "LogScan", "Message", "scan", "iter_messages", "camera_info", "info_topic_for", "stamp_ns",
           "check_file"]
