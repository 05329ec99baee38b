"""Stream camera frames out of MCAP files with the ``mcap`` library, in bounded memory.

The reader goes through the file once, chunk by chunk (zstd / lz4 as the file says), decoding messages with the
schema stored in the file (ROS 2 ``ros2msg`` via mcap-ros2-support, protobuf via the file's FileDescriptorSet,
JSON, ROS 1 ``ros1msg`` via mcap-ros1-support). Damage loses only what is damaged: a chunk that fails to decompress or its CRC is skipped (its messages,
counted from the message index that follows it, are reported); a record whose length field is corrupt throws
the stream off, and reading resumes at the next chunk the file's chunk index (summary) knows of. Every skipped
byte range is reported in ``LogScan.skipped``. A file cut short is read up to the cut and flagged ``truncated``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator, Optional

from mcap.exceptions import McapError
from mcap.reader import make_reader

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
    channel: object = None
    """the mcap Channel record (topic, message_encoding, schema_id, metadata) the message came on"""
    schema_record: object = None
    """the mcap Schema record (name, encoding, data) of that channel, or None for schemaless channels"""


@dataclass
class LogScan:
    path: Path
    topics: dict[str, str] = field(default_factory=dict)  # topic -> schema name
    counts: dict[str, int] = field(default_factory=dict)
    truncated: bool = False
    error: Optional[str] = None
    skipped: list = field(default_factory=list)
    """damaged ranges read past: {start, end, what, reason, messages (None when unknown)}"""
    channel_topics: dict = field(default_factory=dict)
    """channel id -> topic (from the summary, or as channels are read)"""
    chunk_starts: list = field(default_factory=list)
    """where each chunk starts (from the summary's chunk index), to resume after a record that breaks the stream"""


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

    factories = [Ros2DecoderFactory(), ProtobufDecoderFactory(), _json_decoder_factory()]
    try:  # ROS 1-profile MCAP (what the mcap CLI writes from a .bag): ros1msg schemas
        from mcap_ros1.decoder import DecoderFactory as Ros1DecoderFactory

        factories.append(Ros1DecoderFactory())
    except ImportError:
        pass
    return factories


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
    """A readable, non-empty regular file that starts with MCAP's magic, or a LogError saying what it is."""
    if not path.exists():
        raise LogError(f"{path}: no such file" + (" (a dangling link)" if path.is_symlink() else ""))
    if path.is_dir():
        raise LogError(f"{path}: a folder, not an MCAP file")
    if not path.is_file():  # a FIFO or a device: reading it could block forever
        raise LogError(f"{path}: not a regular file")
    if path.stat().st_size == 0:
        raise LogError(f"{path}: empty file; pass an MCAP log")
    try:
        with open(path, "rb") as f:
            head = f.read(len(MAGIC))
    except OSError as e:
        raise LogError(f"{path}: cannot be read ({e.strerror or type(e).__name__})") from None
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
        if summary is not None:
            out.chunk_starts = sorted(ci.chunk_start_offset for ci in summary.chunk_indexes)
        if summary is not None and summary.channels:
            counts = summary.statistics.channel_message_counts if summary.statistics else {}
            for cid, ch in summary.channels.items():
                out.channel_topics[cid] = ch.topic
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
    """Every message in file order; decoded when its topic is wanted. Damage is skipped and reported (above)."""
    factories = _factories() if decode else []
    decoders: dict[int, object] = {}
    sr = scan_result if scan_result is not None else LogScan(path)
    for schema, channel, message in _messages(path, sr):
        name = schema.name if schema is not None else ""
        if channel.topic not in sr.topics:
            sr.topics[channel.topic] = name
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
        yield Message(channel.topic, name, kind, message.log_time, msg, message.data, channel.id, channel, schema)


def _messages(path: Path, sr: LogScan) -> Iterator[tuple]:
    """(schema, channel, message) in file order, reading past damaged chunks and broken records."""
    from mcap.records import Channel, Chunk, Footer, Message as McapMessage, MessageIndex, Schema
    from mcap.stream_reader import StreamReader, breakup_chunk

    schemas, channels = {}, {}
    pos, bad_chunk = len(MAGIC), None
    sr.skipped.clear()  # a summary-less log is streamed by scan() first: report its damage once
    with open(path, "rb") as f:
        while True:
            f.seek(pos)
            reader = StreamReader(f, skip_magic=True, emit_chunks=True)
            end = pos
            try:
                for rec in reader.records:
                    start, end = end, pos + reader._stream.count
                    if isinstance(rec, Chunk):
                        try:
                            inner, bad_chunk = breakup_chunk(rec, validate_crc=True), None
                            rec.data = b""  # the compressed bytes: not kept while the chunk's messages are used
                        except Exception as e:  # noqa: BLE001  (bad compression or CRC: skip this chunk only)
                            bad_chunk = dict(start=start, end=end, what="chunk", reason=f"{type(e).__name__}: {e}",
                                             messages=0, by_channel={})
                            sr.skipped.append(bad_chunk)
                            continue
                    elif isinstance(rec, MessageIndex):
                        if bad_chunk is not None:  # the index after a skipped chunk: how many messages it held
                            bad_chunk["messages"] += len(rec.records)
                            bad_chunk["by_channel"][rec.channel_id] = len(rec.records)
                        continue
                    else:
                        inner = [rec]
                    for r in inner:
                        if isinstance(r, Schema):
                            schemas[r.id] = r
                        elif isinstance(r, Channel):
                            channels[r.id] = r
                            sr.channel_topics.setdefault(r.id, r.topic)
                        elif isinstance(r, McapMessage) and r.channel_id in channels:
                            ch = channels[r.channel_id]
                            yield schemas.get(ch.schema_id), ch, r
                    if isinstance(rec, Footer):
                        return
                return
            except Exception as e:  # noqa: BLE001  (the stream broke: a corrupt length, or the file ends here)
                nxt = next((c for c in sr.chunk_starts if c > end), None) if sr.chunk_starts else \
                    _next_chunk(f, end)
                reason = f"{type(e).__name__}: {e}"
                if nxt is None:
                    sr.truncated, sr.error = True, reason
                    return
                sr.skipped.append(dict(start=end, end=nxt, what="records", reason=reason, messages=None))
                pos, bad_chunk = nxt, None


def _next_chunk(f, after: int, block: int = 1 << 20) -> Optional[int]:
    """Where the next chunk record starts after ``after``, found by scanning (a log without a chunk index): an
    opcode 0x06 whose length fits the file and whose header is a chunk's (sizes that fit, a known compression)."""
    import struct

    size = f.seek(0, 2)
    pos = after + 1
    while pos < size:
        f.seek(pos)
        buf = f.read(block + 64)  # the overlap: a header that straddles two blocks is seen whole
        i = buf.find(b"\x06")
        while 0 <= i < min(block, len(buf)):
            head = buf[i:i + 53]
            if len(head) >= 53:
                length, _, _, usize, _, clen = struct.unpack_from("<QQQQII", head, 1)
                if clen <= 4 and head[41:41 + clen] in (b"", b"zstd", b"lz4") and usize < (1 << 40):
                    (records,) = struct.unpack_from("<Q", head, 41 + clen)
                    # the record's length is exactly its fields' (the tightest check there is without its data)
                    if length == 8 * 3 + 4 + 4 + clen + 8 + records and pos + i + 9 + length <= size:
                        return pos + i
            i = buf.find(b"\x06", i + 1)
        pos += block
    return None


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
    """The CameraInfo topic sharing the longest namespace prefix with an image topic (None if none shares one)."""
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


def pair_calibration(frame_id: str, received: dict[str, dict], info_topics: list[str]) -> tuple[Optional[str], str]:
    """(calibration topic, how it was paired) for an image with no calibration in its namespace: the one whose
    frame_id is the image's (Lichtblick, multi-camera rigs), else the log's only calibration (rerun's /image +
    /camera_info), else none."""
    same = [t for t, c in received.items() if frame_id and c.get("frame_id") == frame_id]
    if len(same) == 1:
        return same[0], "frame_id"
    if len(info_topics) == 1:
        return info_topics[0], "the log's only calibration"
    return None, ""


__all__ = ["LogError", "LogScan", "Message", "scan", "iter_messages", "camera_info", "info_topic_for", "pair_calibration", "stamp_ns",
           "check_file"]
