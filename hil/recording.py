"""MCAP recordings of recovery runs: camera images, detections, estimates, commands, ground truth.

Messages are JSON (message encoding ``json``, JSON-Schema schemas), so the ``mcap`` Python reader
and Foxglove read them without our code. Camera images use Foxglove's ``foxglove.CompressedImage``
schema (JPEG, base64 in JSON) and show as a video in Foxglove; the top-down poses use
``foxglove.PosesInFrame``-like plain records. Log times are the run's simulated time (ns).

Topics:
    /camera/image       foxglove.CompressedImage
    /detection          {"t", "corners" (4x2 px, null where missing), "present", "inferred",
                         "scores"}
    /estimate           {"t", "x", "y", "yaw", "v", "omega", "cov" (5x5)}
    /command            {"t", "v_left", "v_right", "status", "state"}
    /ground_truth       {"t", "x", "y", "yaw"}
    /calibration        {"T_world_cam_true" 4x4} at t = 0 (the simulated world's camera), then
                        {"T_world_cam" 4x4, "reproj_px", "n_frames"} at the frame the live system
                        calibrated (what it used)
    /tracks             {"t", "left", "right"}: measured track speeds (m/s, UGV_STATUS) the live
                        system was given at ``t`` (before that frame's detection)

A /detection record also carries "image_size" [width, height] of the image its corners are in.
"""

from __future__ import annotations

import base64
import json
import math
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import cv2
import numpy as np
from mcap.reader import make_reader
from mcap.writer import Writer

_IMAGE_SCHEMA = {
    "title": "foxglove.CompressedImage",
    "type": "object",
    "properties": {
        "timestamp": {"type": "object", "properties": {"sec": {"type": "integer"},
                                                       "nsec": {"type": "integer"}}},
        "frame_id": {"type": "string"},
        "data": {"type": "string", "contentEncoding": "base64"},
        "format": {"type": "string"},
    },
}
_RECORD_SCHEMA = {"type": "object"}

TOPICS = ("/camera/image", "/detection", "/estimate", "/command", "/ground_truth",
          "/calibration", "/tracks")


def _ns(t: float) -> int:
    return int(round(t * 1e9))


def _clean(value: Any) -> Any:
    """numpy to JSON: arrays to lists, NaN to null."""
    if isinstance(value, np.ndarray):
        return _clean(value.tolist())
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, (np.floating, float)):
        return None if not math.isfinite(float(value)) else float(value)
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    return value


class RecordingWriter:
    """Writes one run to an MCAP file; use as a context manager so the file is always finished."""

    def __init__(self, path: str | Path, jpeg_quality: int = 80) -> None:
        self.path = Path(path)
        self._stream: IO[bytes] = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        self._writer = Writer(self._stream)
        self._writer.start(profile="", library="ugv-recovery")
        self._jpeg_quality = jpeg_quality
        image_schema = self._writer.register_schema(
            "foxglove.CompressedImage", "jsonschema", json.dumps(_IMAGE_SCHEMA).encode())
        record_schema = self._writer.register_schema("ugv_recovery.Record", "jsonschema",
                                                     json.dumps(_RECORD_SCHEMA).encode())
        self._channels = {
            topic: self._writer.register_channel(
                topic, "json", image_schema if topic == "/camera/image" else record_schema)
            for topic in TOPICS}
        self._seq = 0
        self._closed = False

    def write(self, topic: str, t: float, record: dict[str, Any]) -> None:
        """Write a JSON record on ``topic`` at time ``t`` (s)."""
        if topic not in self._channels:
            raise ValueError(f"unknown recording topic {topic!r}; known: {TOPICS}")
        data = json.dumps(_clean({"t": t, **record})).encode()
        self._seq += 1
        self._writer.add_message(self._channels[topic], log_time=_ns(t), data=data,
                                 publish_time=_ns(t), sequence=self._seq)

    def write_image(self, t: float, image_bgr: np.ndarray) -> None:
        """Write a BGR uint8 camera image as JPEG (foxglove.CompressedImage)."""
        ok, jpeg = cv2.imencode(".jpg", image_bgr, [cv2.IMWRITE_JPEG_QUALITY, self._jpeg_quality])
        if not ok:
            raise ValueError("could not encode the camera image as JPEG")
        ns = _ns(t)
        msg = {"timestamp": {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000},
               "frame_id": "camera", "format": "jpeg",
               "data": base64.b64encode(jpeg.tobytes()).decode("ascii")}
        self._seq += 1
        self._writer.add_message(self._channels["/camera/image"], log_time=ns,
                                 data=json.dumps(msg).encode(), publish_time=ns,
                                 sequence=self._seq)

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
    """One message of a recording: topic, time (s) and the decoded JSON record."""

    topic: str
    t: float
    record: dict[str, Any]


def read_recording(path: str | Path, topics: tuple[str, ...] | None = None
                   ) -> Iterator[RecordedMessage]:
    """Messages of an MCAP recording in log-time order (images stay base64 JPEG)."""
    with open(path, "rb") as stream:
        reader = make_reader(stream)
        for _, channel, message in reader.iter_messages(topics=topics, log_time_order=True):
            yield RecordedMessage(channel.topic, message.log_time / 1e9,
                                  json.loads(message.data))


def decode_image(record: dict[str, Any]) -> np.ndarray:
    """BGR uint8 image of a /camera/image record."""
    data = np.frombuffer(base64.b64decode(record["data"]), dtype=np.uint8)
    image = cv2.imdecode(data, cv2.IMREAD_COLOR)
    if image is None:
        raise ValueError("recorded camera image is not a decodable JPEG")
    return image
