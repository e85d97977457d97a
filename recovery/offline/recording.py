"""MCAP recordings of recovery runs: camera images, detections, estimates, commands, ground truth,
CAN frames and the supervisor, with Foxglove's typed schemas where Foxglove has one.

Messages are JSON (message encoding ``json``) with JSON-Schema schemas (``jsonschema``), so the
``mcap`` Python reader and Foxglove read them without our code; no channel has an empty schema
(``recovery.offline.foxglove`` holds them all). Log times are the run's time (ns); every Foxglove
``timestamp`` in a message is the same nanosecond count as its log time (one time base).

Topics (``recovery.offline.foxglove.TOPIC_SCHEMAS``; docs/data.md has the fields):
    /camera/image        foxglove.CompressedImage (JPEG, frame_id "camera")
    /camera/calibration  foxglove.CameraCalibration (K, D, model, size) at the first frame and
                         whenever the camera model or image size changes
    /camera/annotations  foxglove.ImageAnnotations: detected corners, quad, ROI, per frame,
                         timestamps equal to the image's
    /tf                  foxglove.FrameTransform: world->camera (the calibration used),
                         world->ugv (the estimate), world->camera_true, world->ugv_true (sim)
    /viz/estimate        foxglove.SceneUpdate: body, heading, 2-sigma position ellipse
    /viz/reference_path  foxglove.PosesInFrame: the reference path when it changes
    /detection           ugv_recovery.Detection {"t", "corners" (4x2 px, null where missing),
                         "present", "inferred", "scores", "score", "image_size", "roi"}
    /estimate            ugv_recovery.Estimate {"t", "x", "y", "yaw", "v", "omega", "cov" (5x5)}
    /command             ugv_recovery.Command {"t", "v_left", "v_right", "mode", "status",
                         "state"}
    /ground_truth        ugv_recovery.GroundTruth {"t", "x", "y", "yaw"}
    /calibration         ugv_recovery.Calibration: {"T_world_cam_true" 4x4} at t = 0 (the
                         simulated world's camera), then {"T_world_cam" 4x4, "reproj_px",
                         "n_frames", "n_corners", "cov", "bias_px"} at the frame the live system
                         calibrated
    /tracks              ugv_recovery.TrackSpeeds {"t", "left", "right"}: measured track speeds
                         (m/s, UGV_STATUS) the live system was given at ``t`` (before that
                         frame's detection)
    /can                 ugv_recovery.CanFrame {"t", "id", "name", "direction", "signals",
                         "dlc", "data", "error"}: every frame on the bus, decoded with the DBC
    /supervisor          ugv_recovery.SupervisorState {"t", "state", "measurement",
                         "transitions"}

Version: every channel carries the metadata ``ugv_recovery.recording_version`` (now
:data:`RECORDING_VERSION`, 2); a file without it is version 1 (the untyped recordings before
the Foxglove schemas: the same ``/detection`` ... records, no typed channels).

Crash safety. The writer closes its chunk and flushes the file to the operating system whenever
the messages it holds span ``flush_span_s`` of log time (0.25 s by default; also once on the
first message, so the header is on disk at once): a process killed with SIGKILL loses at most
the messages of the last ``flush_span_s`` plus one message interval (measured: see
``tests/recovery/offline/test_recording_safety.py``). It does not fsync: the data survives the
process, not a power cut. Chunks carry a CRC of their records, the data section a CRC of its
bytes, the summary its own (``enable_crcs`` and ``enable_data_crcs`` of mcap's writer).

Reading (:func:`read_recording`) is one linear pass over the records, never through the summary
index (mcap's NonSeekingReader does the same), so a file without a footer (the writer was killed)
still reads: every complete chunk is returned and the cut is reported (:func:`scan_recording`).
Every CRC is checked, every record must parse; anything else about the file being wrong raises
:class:`RecordingError` naming the byte offset of the record. A file that ends with the MCAP
magic was finished, so a record cut short there is corruption, not a crash.
"""

from __future__ import annotations

import base64
import io
import json
import logging
import math
import struct
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import cv2
import numpy as np
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, DataEnd, Footer, Message, Schema
from mcap.writer import CompressionType, Writer

from recovery.json_safe import json_safe
from recovery.offline import foxglove
from recovery.offline.foxglove import FOXGLOVE_TOPICS, TOPIC_SCHEMAS

log = logging.getLogger(__name__)

#: The MCAP magic bytes at both ends of a finished file.
MAGIC = b"\x89MCAP0\r\n"
#: Records longer than this are refused as corrupt (a flipped length must not allocate GiBs).
RECORD_SIZE_LIMIT = 256 * 2**20

#: Version of what this writer writes (channel metadata ``ugv_recovery.recording_version``).
RECORDING_VERSION = 2
#: Channel metadata key of the version.
VERSION_KEY = "ugv_recovery.recording_version"

TOPICS = tuple(TOPIC_SCHEMAS)


def _ns(t: float) -> int:
    return int(round(t * 1e9))


class RecordingError(ValueError):
    """A recording that cannot be read as it was written: the message names the byte offset."""


class RecordingWriter:
    """Writes one run to an MCAP file; use as a context manager so the file is always finished.

    Args:
        path: the file.
        jpeg_quality: of the camera images.
        flush_span_s: close the chunk and flush to the OS once the unflushed messages span this
            much log time (s): the most a killed writer loses (plus one message interval).
        chunk_size: also close a chunk at this many bytes (mcap's own rule).
    """

    def __init__(self, path: str | Path, jpeg_quality: int = 80, flush_span_s: float = 0.25,
                 chunk_size: int = 256 * 1024) -> None:
        if not (math.isfinite(flush_span_s) and flush_span_s >= 0):
            raise ValueError(f"flush_span_s must be finite and >= 0, got {flush_span_s!r}")
        self.path = Path(path)
        self.flush_span_s = float(flush_span_s)
        self._stream: IO[bytes] = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        self._writer = Writer(self._stream, chunk_size=chunk_size,
                              compression=CompressionType.ZSTD, enable_crcs=True,
                              enable_data_crcs=True)
        self._writer.start(profile="", library="ugv-recovery")
        self._jpeg_quality = jpeg_quality
        schema_ids: dict[str, int] = {}
        self._channels = {}
        for topic, schema in TOPIC_SCHEMAS.items():
            name = schema["title"]
            if name not in schema_ids:
                schema_ids[name] = self._writer.register_schema(
                    name, "jsonschema", json.dumps(schema, separators=(",", ":")).encode())
            self._channels[topic] = self._writer.register_channel(
                topic, "json", schema_ids[name], metadata={VERSION_KEY: str(RECORDING_VERSION)})
        self._seq = 0
        self._closed = False
        self._span: tuple[float, float] | None = None   # log times of the unflushed messages
        self._flushed_once = False

    def _added(self, t: float) -> None:
        """Flush when the unflushed messages span ``flush_span_s`` (and after the first)."""
        lo, hi = (t, t) if self._span is None else (min(self._span[0], t),
                                                    max(self._span[1], t))
        if not self._flushed_once or hi - lo >= self.flush_span_s:
            self.flush()
            self._flushed_once = True
        else:
            self._span = (lo, hi)

    def flush(self) -> None:
        """Close the chunk in progress and hand everything written to the OS (no fsync)."""
        if not self._closed:
            self._writer.flush()
            self._span = None

    def _add(self, topic: str, t: float, data: bytes) -> None:
        ns = _ns(t)
        self._seq += 1
        self._writer.add_message(self._channels[topic], log_time=ns, data=data,
                                 publish_time=ns, sequence=self._seq)
        self._added(t)

    def write(self, topic: str, t: float, record: dict[str, Any]) -> None:
        """Write one of our JSON records on ``topic`` at time ``t`` (s); "t" is added."""
        if topic not in self._channels:
            raise ValueError(f"unknown recording topic {topic!r}; known: {TOPICS}")
        if topic in FOXGLOVE_TOPICS:
            raise ValueError(f"{topic} carries {TOPIC_SCHEMAS[topic]['title']} messages: use "
                             f"write_message (or the write_* helper)")
        self._add(topic, t, json.dumps(json_safe({"t": t, **record})).encode())

    def write_message(self, topic: str, t: float, message: dict[str, Any]) -> None:
        """Write a Foxglove message (built by ``recovery.offline.foxglove``) as is, logged at
        ``t`` (s)."""
        if topic not in FOXGLOVE_TOPICS:
            raise ValueError(f"{topic!r} is not a Foxglove topic; known: "
                             f"{sorted(FOXGLOVE_TOPICS)}")
        self._add(topic, t, json.dumps(json_safe(message)).encode())

    def write_image(self, t: float, image_bgr: np.ndarray) -> None:
        """Write a BGR uint8 camera image as JPEG (foxglove.CompressedImage)."""
        ok, jpeg = cv2.imencode(".jpg", image_bgr, [cv2.IMWRITE_JPEG_QUALITY, self._jpeg_quality])
        if not ok:
            raise ValueError("could not encode the camera image as JPEG")
        msg = {"timestamp": foxglove.timestamp(_ns(t)), "frame_id": foxglove.CAMERA,
               "format": "jpeg", "data": base64.b64encode(jpeg.tobytes()).decode("ascii")}
        self._add("/camera/image", t, json.dumps(msg).encode())

    def write_camera_calibration(self, t: float, camera: Any) -> None:
        """foxglove.CameraCalibration of a ``CameraModel`` (at the images' size)."""
        self.write_message("/camera/calibration", t,
                           foxglove.camera_calibration(_ns(t), camera))

    def write_transform(self, t: float, T_parent_child: np.ndarray, parent: str,
                        child: str) -> None:
        """foxglove.FrameTransform on /tf: the pose (4x4) of ``child`` in ``parent``."""
        self.write_message("/tf", t, foxglove.frame_transform(_ns(t), T_parent_child, parent,
                                                              child))

    def write_annotations(self, t: float, detection: Any, roi: Any = None) -> None:
        """foxglove.ImageAnnotations of a detection (None: an empty one) at the image's ``t``."""
        self.write_message("/camera/annotations", t,
                           foxglove.image_annotations(_ns(t), detection, roi))

    def write_estimate_scene(self, t: float, T_world_ugv: np.ndarray, cov: np.ndarray,
                             size_wlh: tuple[float, float, float]) -> None:
        """foxglove.SceneUpdate of the estimate (body, heading, 2-sigma ellipse)."""
        self.write_message("/viz/estimate", t,
                           foxglove.estimate_scene(_ns(t), T_world_ugv, cov, size_wlh))

    def write_reference_path(self, t: float, poses: list[np.ndarray]) -> None:
        """foxglove.PosesInFrame of the reference path (4x4 poses of F^R in F^W)."""
        self.write_message("/viz/reference_path", t, foxglove.poses_in_frame(_ns(t), poses))

    def write_can(self, t: float, msg: Any, protocol: Any) -> None:
        """A CAN frame (``can.Message``) seen at ``t`` (s) on /can, decoded with ``protocol``
        (``recovery.can.protocol.Protocol``); a frame it rejects keeps its id, payload and the
        reason (``error``)."""
        name = protocol.name_of(msg.arbitration_id)
        signals: dict[str, float] = {}
        error = None
        try:
            name, values = protocol.decode(msg)
            signals = {k: float(v) for k, v in values.items()}
        except Exception as exc:  # ProtocolError and its kinds: recorded, not raised
            error = f"{type(exc).__name__}: {exc}"
        direction = "unknown"
        if name is not None:
            senders = protocol.db.get_message_by_name(name).senders
            direction = {"CARRIER": "carrier->ugv", "UGV": "ugv->carrier"}.get(
                senders[0] if senders else "", "unknown")
        self.write("/can", t, {"id": int(msg.arbitration_id), "name": name,
                               "direction": direction, "signals": signals,
                               "dlc": int(msg.dlc), "data": bytes(msg.data).hex(),
                               "error": error})

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._writer.finish()
            self._stream.close()

    def __enter__(self) -> RecordingWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


@dataclass(frozen=True)
class RecordedMessage:
    """One message of a recording: topic, time (s), the decoded JSON record, and the byte offset
    of its record in the file (of the chunk holding it, for a message in a chunk)."""

    topic: str
    t: float
    record: dict[str, Any]
    offset: int = -1


@dataclass(frozen=True)
class ScanResult:
    """What one linear pass over a recording found.

    Attributes:
        messages: in log-time order (file order among equal times).
        finished: the file has its footer and closing magic (the writer was closed).
        truncated_at: byte offset where a file without a footer stops making sense (the
            incomplete record a killed writer left), None for a finished file.
        lost_bytes: bytes after ``truncated_at`` (not read).
        chunks: complete chunks read.
        version: the recording version of its channels (1: none recorded, the untyped
            recordings before version 2).
        schemas: topic -> schema name of every channel read.
    """

    messages: list[RecordedMessage]
    finished: bool
    truncated_at: int | None
    lost_bytes: int
    chunks: int
    version: int = 1
    schemas: dict[str, str] = field(default_factory=dict)


class _Truncated(Exception):
    """The file ends inside a record."""


def _record_at(data: memoryview, pos: int) -> tuple[int, memoryview, int]:
    """(opcode, body, end) of the record at ``pos``; _Truncated if the file ends inside it."""
    if pos + 9 > len(data):
        raise _Truncated
    op = data[pos]
    (length,) = struct.unpack_from("<Q", data, pos + 1)
    if length > RECORD_SIZE_LIMIT:
        raise RecordingError(f"record length {length} above the limit {RECORD_SIZE_LIMIT}")
    end = pos + 9 + length
    if end > len(data):
        raise _Truncated
    return op, data[pos + 9:end], end


def _parse(cls: Any, body: memoryview) -> Any:
    stream = ReadDataStream(io.BytesIO(bytes(body)))
    record = cls.read(stream, len(body)) if cls is Message else cls.read(stream)
    if cls is not Message and stream.count != len(body):
        raise RecordingError(f"{cls.__name__} record of {len(body)} bytes holds "
                             f"{stream.count} bytes of fields")
    return record


def _chunk_records(chunk: Chunk) -> bytes:
    if chunk.compression == "zstd":
        import zstandard
        data = zstandard.ZstdDecompressor().decompress(
            chunk.data, max_output_size=chunk.uncompressed_size)
    elif chunk.compression == "":
        data = bytes(chunk.data)
    else:
        raise RecordingError(f"chunk compression {chunk.compression!r} is not one we write")
    if len(data) != chunk.uncompressed_size:
        raise RecordingError(f"chunk holds {len(data)} bytes, its header says "
                             f"{chunk.uncompressed_size}")
    if chunk.uncompressed_crc != 0 and zlib.crc32(data) != chunk.uncompressed_crc:
        raise RecordingError("chunk CRC mismatch (the chunk's data changed after writing)")
    return data


class _Scanner:
    def __init__(self, topics: tuple[str, ...] | None) -> None:
        self.topics = None if topics is None else set(topics)
        self.schemas: dict[int, str] = {}
        self.channels: dict[int, str] = {}
        self.topic_schemas: dict[str, str] = {}
        self.versions: set[int] = set()
        self.messages: list[tuple[int, int, RecordedMessage]] = []

    def record(self, op: int, body: memoryview, offset: int, in_chunk: bool) -> None:
        if op == Opcode.SCHEMA:
            schema = _parse(Schema, body)
            self.schemas[schema.id] = schema.name
        elif op == Opcode.CHANNEL:
            ch = _parse(Channel, body)
            if ch.schema_id != 0 and ch.schema_id not in self.schemas:
                raise RecordingError(f"channel {ch.id} refers to unknown schema {ch.schema_id}")
            self.channels[ch.id] = ch.topic
            self.topic_schemas[ch.topic] = self.schemas.get(ch.schema_id, "")
            version = ch.metadata.get(VERSION_KEY)
            if version is not None:
                if not version.isdigit():
                    raise RecordingError(f"channel {ch.topic}: {VERSION_KEY} {version!r} is not "
                                         f"a version number")
                self.versions.add(int(version))
        elif op == Opcode.MESSAGE:
            msg = _parse(Message, body)
            topic = self.channels.get(msg.channel_id)
            if topic is None:
                raise RecordingError(f"message on unknown channel {msg.channel_id}")
            if self.topics is not None and topic not in self.topics:
                return
            try:
                record = json.loads(bytes(msg.data))
            except (UnicodeDecodeError, json.JSONDecodeError) as exc:
                raise RecordingError(f"message on {topic} is not JSON: {exc}") from None
            if not isinstance(record, dict):
                raise RecordingError(f"message on {topic} is not a JSON object")
            self.messages.append((msg.log_time, len(self.messages),
                                  RecordedMessage(topic, msg.log_time / 1e9, record, offset)))
        elif in_chunk:
            raise RecordingError(f"opcode 0x{op:02x} does not belong in a chunk")


def scan_recording(path: str | Path, topics: tuple[str, ...] | None = None) -> ScanResult:
    """Read every record of an MCAP recording once, in file order (see the module docstring).

    Raises :class:`RecordingError` (with the byte offset) on anything malformed; a file without a
    footer is read up to its last complete record.
    """
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise RecordingError(f"{path}: cannot read: {exc.strerror}") from None
    data = memoryview(raw)
    if len(data) < len(MAGIC) or bytes(data[:8]) != MAGIC:
        what = "empty" if len(data) == 0 else "no MCAP magic at byte 0"
        raise RecordingError(f"{path}: {what}: not an MCAP recording")
    finished = len(data) >= 2 * len(MAGIC) + 9 and bytes(data[-8:]) == MAGIC
    scanner = _Scanner(topics)
    pos, chunks, footer, data_end = 8, 0, None, None
    truncated_at: int | None = None
    while footer is None:
        if pos == len(data):
            truncated_at = pos
            break
        op = -1
        try:
            op, body, end = _record_at(data, pos)
            if op == Opcode.CHUNK:
                chunk = _parse(Chunk, body)
                inner = memoryview(_chunk_records(chunk))
                ipos = 0
                while ipos < len(inner):
                    try:
                        iop, ibody, iend = _record_at(inner, ipos)
                    except _Truncated:
                        raise RecordingError("a record inside the chunk runs past its end") \
                            from None
                    scanner.record(iop, ibody, pos, in_chunk=True)
                    ipos = iend
                chunks += 1
            elif op == Opcode.DATA_END:
                if data_end is not None:
                    raise RecordingError("a second DataEnd record")
                data_end = _parse(DataEnd, body)
                crc = data_end.data_section_crc
                if crc != 0 and crc != zlib.crc32(data[:pos]):
                    raise RecordingError("data section CRC mismatch (the file changed after "
                                         "writing)")
            elif op == Opcode.FOOTER:
                footer = _parse(Footer, body)
                start = footer.summary_start
                if footer.summary_crc != 0:
                    first = start if start else pos
                    if not 0 < first <= pos:
                        raise RecordingError(f"footer's summary start {start} lies outside the "
                                             f"file")
                    if zlib.crc32(data[first:pos + 9 + 16]) != footer.summary_crc:
                        raise RecordingError("summary CRC mismatch")
                tail = bytes(data[end:])
                if tail != MAGIC:
                    if finished or not MAGIC.startswith(tail):
                        raise RecordingError("the footer is not followed by the closing magic")
                    truncated_at = end  # killed while writing the last 8 bytes
            elif op in (Opcode.HEADER, Opcode.SCHEMA, Opcode.CHANNEL, Opcode.MESSAGE) \
                    and data_end is None:
                if op == Opcode.HEADER and pos != 8:
                    raise RecordingError("a Header record after the start")
                if op != Opcode.HEADER:
                    scanner.record(op, body, pos, in_chunk=False)
            elif op in (Opcode.SCHEMA, Opcode.CHANNEL, Opcode.MESSAGE_INDEX,
                        Opcode.CHUNK_INDEX, Opcode.ATTACHMENT, Opcode.ATTACHMENT_INDEX,
                        Opcode.STATISTICS, Opcode.METADATA, Opcode.METADATA_INDEX,
                        Opcode.SUMMARY_OFFSET):
                pass  # indexes and summary copies: CRC-checked above, not needed to read
            else:
                raise RecordingError(f"unknown or misplaced opcode 0x{op:02x}")
        except _Truncated:
            if finished:
                raise RecordingError(f"{path}: malformed record at byte {pos}: it runs past "
                                     f"the end of a finished file") from None
            truncated_at = pos
            break
        except RecordingError as exc:
            raise RecordingError(f"{path}: malformed record at byte {pos} "
                                 f"(opcode 0x{op & 0xFF:02x}): {exc}") from None
        except Exception as exc:  # mcap's parsers, zstandard, struct: all say "malformed"
            raise RecordingError(f"{path}: malformed record at byte {pos} "
                                 f"(opcode 0x{op & 0xFF:02x}): {type(exc).__name__}: {exc}"
                                 ) from None
        pos = end
    if truncated_at is not None and finished and footer is None:
        raise RecordingError(f"{path}: malformed: the file ends with the MCAP magic but has no "
                             f"footer (records stop at byte {truncated_at})")
    lost = len(data) - truncated_at if truncated_at is not None else 0
    messages = [m for _, _, m in sorted(scanner.messages, key=lambda e: (e[0], e[1]))]
    if truncated_at is not None:
        log.warning("%s: no footer (the writer did not finish): read %d complete chunks up to "
                    "byte %d, %d bytes after it lost", path, chunks, truncated_at, lost)
    if len(scanner.versions) > 1:
        raise RecordingError(f"{path}: channels of different recording versions "
                             f"{sorted(scanner.versions)}")
    version = scanner.versions.pop() if scanner.versions else 1
    return ScanResult(messages, footer is not None and truncated_at is None, truncated_at, lost,
                      chunks, version, scanner.topic_schemas)


def read_recording(path: str | Path, topics: tuple[str, ...] | None = None
                   ) -> Iterator[RecordedMessage]:
    """Messages of an MCAP recording in log-time order (images stay base64 JPEG).

    One linear, CRC-checked pass (:func:`scan_recording`): a file whose writer was killed reads
    up to its last complete chunk; anything malformed raises :class:`RecordingError`.
    """
    yield from scan_recording(path, topics).messages


def decode_image(record: dict[str, Any]) -> np.ndarray:
    """BGR uint8 image of a /camera/image record."""
    data = np.frombuffer(base64.b64decode(record["data"]), dtype=np.uint8)
    image = cv2.imdecode(data, cv2.IMREAD_COLOR)
    if image is None:
        raise ValueError("recorded camera image is not a decodable JPEG")
    return image
