"""Frame sources: one small interface over image files, a video file, a camera device and ROS 2
bags.

Every source is an iterable of :class:`Frame` (a BGR uint8 image, a timestamp in seconds, its index
and a name for messages) and a context manager that releases what it opened::

    from recovery.sources import open_source

    with open_source(video="clip.mp4") as frames:
        for frame in frames:
            result = detector.detect(frame.image)

Timestamps: image files ``index * period_s``; a video file ``index / fps`` (the container's frame
rate; 30 when it has none); a camera device the ``clock`` at capture (default
``time.monotonic``); a bag the message's ``header.stamp``. They are the times the tracker sees.

For :class:`recovery.runner.ThreadedRunner`, :meth:`FrameSource.grabber` turns a source into its
``grab()`` callable (``(image, t)``, or None once the source is exhausted).

ROS 2 bags need the ``rosbags`` package (``pip install "ugv-recovery[bags]"``); it reads
sensor_msgs/msg/Image (bgr8, rgb8, bgra8, rgba8, mono8, mono16, bayer_* and yuv422 encodings) and
sensor_msgs/msg/CompressedImage (JPEG / PNG) without a ROS installation.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["Frame", "FrameSource", "ImageFiles", "VideoFile", "CameraDevice", "RosBag",
           "SourceError", "open_source", "image_from_ros"]


class SourceError(ValueError):
    """A frame source that cannot be opened or read (the message names it)."""


@dataclass(frozen=True)
class Frame:
    """One camera frame: BGR uint8 ``image`` (H, W, 3), time ``t`` (s), ``index`` in the source,
    and ``name`` (file path, "clip.mp4#12", "bag:/topic#12") for messages."""

    image: np.ndarray
    t: float
    index: int
    name: str


class FrameSource:
    """Base class: iterate for frames; ``with`` closes. Subclasses implement :meth:`_frames`."""

    #: a short description for messages and JSON ("video clip.mp4")
    description: str = "frames"

    def _frames(self) -> Iterator[Frame]:
        raise NotImplementedError

    def __iter__(self) -> Iterator[Frame]:
        return self._frames()

    def close(self) -> None:
        """Release the file or device (idempotent)."""

    def __enter__(self) -> FrameSource:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def grabber(self) -> Callable[[], tuple[np.ndarray, float] | None]:
        """A thread-safe ``grab()`` for :class:`recovery.runner.ThreadedRunner`: the next frame as
        ``(image, t)``, None once the source is exhausted."""
        it = iter(self)
        lock = threading.Lock()
        done = False

        def grab() -> tuple[np.ndarray, float] | None:
            nonlocal done
            with lock:
                if done:
                    return None
                frame = next(it, None)
                if frame is None:
                    done = True
                    return None
                return frame.image, frame.t

        return grab


def _as_bgr(image: np.ndarray, name: str) -> np.ndarray:
    """BGR uint8 (H, W, 3) from a grey, BGR or BGRA image (8 or 16 bit)."""
    import cv2

    if image.dtype == np.uint16:
        image = (image >> 8).astype(np.uint8)
    if image.dtype != np.uint8:
        raise SourceError(f"{name}: unsupported pixel type {image.dtype}")
    if image.ndim == 2:
        return cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
    if image.ndim == 3 and image.shape[2] == 4:
        return cv2.cvtColor(image, cv2.COLOR_BGRA2BGR)
    if image.ndim == 3 and image.shape[2] == 3:
        return image
    raise SourceError(f"{name}: unsupported image shape {image.shape}")


class ImageFiles(FrameSource):
    """Image files in the given order; frame ``i`` at ``t = i * period_s``. An unreadable file
    raises SourceError unless ``skip_unreadable``, which yields a Frame whose image is None."""

    def __init__(self, paths: Iterable[str | Path], period_s: float = 1.0 / 30.0,
                 skip_unreadable: bool = False) -> None:
        self.paths = [Path(p) for p in paths]
        if period_s <= 0:
            raise ValueError(f"period_s must be > 0, got {period_s}")
        self.period_s = float(period_s)
        self.skip_unreadable = skip_unreadable
        self.description = f"{len(self.paths)} image file(s)"

    def _frames(self) -> Iterator[Frame]:
        import cv2

        for i, path in enumerate(self.paths):
            image = cv2.imread(str(path), cv2.IMREAD_COLOR)  # EXIF orientation applied
            if image is None:
                if self.skip_unreadable:
                    yield Frame(None, i * self.period_s, i, str(path))  # type: ignore[arg-type]
                    continue
                raise SourceError(f"{path}: cannot read image")
            yield Frame(_as_bgr(image, str(path)), i * self.period_s, i, str(path))


class _Capture(FrameSource):
    """Frames of a cv2.VideoCapture."""

    def __init__(self, target: str | int, name: str) -> None:
        import cv2

        self.name = name
        self.cap = cv2.VideoCapture(target)
        if not self.cap.isOpened():
            self.cap.release()
            raise SourceError(f"{name}: cannot open (OpenCV VideoCapture)")

    def _stamp(self, index: int) -> float:
        raise NotImplementedError

    def _frames(self) -> Iterator[Frame]:
        index = 0
        while self.cap is not None:
            ok, image = self.cap.read()
            if not ok or image is None:
                return
            t = self._stamp(index)
            yield Frame(_as_bgr(image, self.name), t, index, f"{self.name}#{index}")
            index += 1

    def close(self) -> None:
        if self.cap is not None:
            self.cap.release()
            self.cap = None


class VideoFile(_Capture):
    """A video file (anything OpenCV's FFmpeg backend reads: MP4, AVI, MKV, ...); frame ``i`` at
    ``t = t0 + i / fps`` with the container's frame rate (``fps`` overrides it)."""

    def __init__(self, path: str | Path, fps: float | None = None, t0: float = 0.0) -> None:
        import cv2

        path = Path(path)
        if not path.is_file():
            raise SourceError(f"{path}: no such video file")
        super().__init__(str(path), str(path))
        rate = fps if fps else self.cap.get(cv2.CAP_PROP_FPS)
        self.fps = float(rate) if rate and rate > 0 else 30.0
        self.t0 = float(t0)
        self.frame_count = int(self.cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0)
        self.description = f"video {path} ({self.fps:g} fps)"

    def _stamp(self, index: int) -> float:
        return self.t0 + index / self.fps


class CameraDevice(_Capture):
    """A live camera through cv2.VideoCapture: a device index (0 = /dev/video0), a device path,
    or a stream URL (rtsp://, http://, a GStreamer pipeline). Each frame is stamped with
    ``clock()`` when it is read. ``width``/``height``/``fps`` are requested from the driver."""

    def __init__(self, device: int | str, width: int | None = None, height: int | None = None,
                 fps: float | None = None, clock: Callable[[], float] = time.monotonic) -> None:
        import cv2

        target: int | str = int(device) if isinstance(device, str) and device.isdigit() \
            else device
        super().__init__(target, f"camera {device}")
        for prop, value in ((cv2.CAP_PROP_FRAME_WIDTH, width), (cv2.CAP_PROP_FRAME_HEIGHT, height),
                            (cv2.CAP_PROP_FPS, fps)):
            if value:
                self.cap.set(prop, float(value))
        self.clock = clock
        self.description = f"camera {device}"

    def _stamp(self, index: int) -> float:
        return float(self.clock())


# ---------------------------------------------------------------------------------------- bags
IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")


def image_from_ros(msg, msgtype: str) -> np.ndarray:
    """BGR uint8 image from a deserialised sensor_msgs Image or CompressedImage message."""
    import cv2

    if msgtype.endswith("CompressedImage"):
        buf = np.frombuffer(bytes(msg.data), dtype=np.uint8)
        image = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED)
        if image is None:
            raise SourceError(f"CompressedImage ({msg.format!r}): cannot decode")
        return _as_bgr(image, "CompressedImage")
    enc = msg.encoding.lower()
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    raw = np.frombuffer(bytes(msg.data), dtype=np.uint8)
    channels = {"bgr8": 3, "rgb8": 3, "bgra8": 4, "rgba8": 4, "mono8": 1, "8uc1": 1, "8uc3": 3,
                "mono16": 2, "16uc1": 2, "yuv422": 2, "uyvy": 2, "yuyv": 2}
    if enc.startswith("bayer_"):
        nbytes = 2 if enc.endswith("16") else 1
    elif enc in channels:
        nbytes = channels[enc]
    else:
        raise SourceError(f"sensor_msgs/Image encoding {msg.encoding!r} is not supported")
    if step < w * nbytes or raw.size < h * step:
        raise SourceError(f"sensor_msgs/Image: {raw.size} bytes do not hold {h} rows of "
                          f"step {step} for {w} px of {msg.encoding}")
    rows = raw[:h * step].reshape(h, step)[:, :w * nbytes]
    big_endian = bool(getattr(msg, "is_bigendian", 0))
    if enc in ("mono16", "16uc1") or (enc.startswith("bayer_") and nbytes == 2):
        image = rows.copy().view(">u2" if big_endian else "<u2").reshape(h, w).astype(np.uint16)
        if enc.startswith("bayer_"):
            image = (image >> 8).astype(np.uint8)
    else:
        image = rows.reshape(h, w, nbytes) if nbytes > 1 else rows.reshape(h, w)
    if enc.startswith("bayer_"):
        code = {"rggb": cv2.COLOR_BayerRG2BGR, "bggr": cv2.COLOR_BayerBG2BGR,
                "gbrg": cv2.COLOR_BayerGB2BGR, "grbg": cv2.COLOR_BayerGR2BGR}[enc[6:10]]
        return cv2.cvtColor(np.ascontiguousarray(image), code)
    if enc in ("rgb8",):
        return cv2.cvtColor(image, cv2.COLOR_RGB2BGR)
    if enc in ("rgba8",):
        return cv2.cvtColor(image, cv2.COLOR_RGBA2BGR)
    if enc in ("yuv422", "uyvy"):
        return cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_YUV2BGR_UYVY)
    if enc == "yuyv":
        return cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_YUV2BGR_YUYV)
    return _as_bgr(np.ascontiguousarray(image), f"sensor_msgs/Image {msg.encoding}")


class RosBag(FrameSource):
    """Image messages of one topic in a ROS 2 bag (a folder with metadata.yaml and .db3 / .mcap
    files) or a ROS 1 .bag, read with ``rosbags``; ``t`` is ``header.stamp`` (``use_header_stamp
    = False``: the bag's receive time). ``topic`` None: the only image topic in the bag."""

    def __init__(self, path: str | Path, topic: str | None = None,
                 use_header_stamp: bool = True) -> None:
        try:
            from rosbags.highlevel import AnyReader
        except ImportError as exc:
            raise SourceError("reading ROS bags needs the rosbags package: "
                              "pip install 'ugv-recovery[bags]'") from exc
        self.path = Path(path)
        if not self.path.exists():
            raise SourceError(f"{self.path}: no such bag")
        try:
            from rosbags.typesys import Stores, get_typestore

            # message definitions for bags that do not embed them (ROS 2 before Iron)
            self.reader = AnyReader([self.path],
                                    default_typestore=get_typestore(Stores.ROS2_HUMBLE))
            self.reader.open()
        except Exception as exc:  # rosbags raises its own error types
            raise SourceError(f"{self.path}: cannot open bag ({exc})") from exc
        images = {c.topic: c.msgtype for c in self.reader.connections if c.msgtype in IMAGE_TYPES}
        if topic is None:
            if len(images) != 1:
                self.close()
                raise SourceError(f"{self.path}: give --topic, the bag has image topics "
                                  f"{sorted(images) or 'none'}")
            topic = next(iter(images))
        if topic not in images:
            all_topics = sorted({c.topic for c in self.reader.connections})
            self.close()
            raise SourceError(f"{self.path}: no sensor_msgs Image/CompressedImage topic "
                              f"{topic!r} (topics: {all_topics})")
        self.topic = topic
        self.msgtype = images[topic]
        self.use_header_stamp = use_header_stamp
        self.connections = [c for c in self.reader.connections if c.topic == topic]
        self.message_count = sum(c.msgcount for c in self.connections)
        self.description = f"bag {self.path} topic {topic} ({self.msgtype})"

    def _frames(self) -> Iterator[Frame]:
        for index, (conn, stamp_ns, raw) in enumerate(
                self.reader.messages(connections=self.connections)):
            msg = self.reader.deserialize(raw, conn.msgtype)
            if self.use_header_stamp and hasattr(msg, "header"):
                t = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
            else:
                t = stamp_ns * 1e-9
            yield Frame(image_from_ros(msg, conn.msgtype), float(t), index,
                        f"bag:{self.topic}#{index}")

    def close(self) -> None:
        reader = getattr(self, "reader", None)
        if reader is not None:
            try:
                reader.close()
            finally:
                self.reader = None


def open_source(images: Iterable[str | Path] | None = None, video: str | Path | None = None,
                camera: int | str | None = None, bag: str | Path | None = None,
                topic: str | None = None, **kwargs) -> FrameSource:
    """The source given by exactly one of ``images``, ``video``, ``camera`` or ``bag`` (with
    ``topic``); ``kwargs`` go to its constructor."""
    given = [name for name, v in (("images", images), ("video", video), ("camera", camera),
                                  ("bag", bag)) if v not in (None, [], ())]
    if len(given) != 1:
        raise SourceError(f"give exactly one frame source (images, video, camera or bag), got "
                          f"{given or 'none'}")
    if images:
        return ImageFiles(images, **kwargs)
    if video is not None:
        return VideoFile(video, **kwargs)
    if camera is not None:
        return CameraDevice(camera, **kwargs)
    return RosBag(bag, topic, **kwargs)  # type: ignore[arg-type]
