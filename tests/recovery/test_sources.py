"""Frame sources (image files, a video file, a camera device, ROS 2 bags) and `detect` on them;
every file is made by the test (cv2.VideoWriter, rosbags' writer)."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from recovery.cli import main
from recovery.sources import (
    CameraDevice,
    ImageFiles,
    RosBag,
    SourceError,
    VideoFile,
    image_from_ros,
    open_source,
)

N_FRAMES = 4


@pytest.fixture(scope="module")
def frames():
    """4 rendered 640 x 360 frames of the UGV driving towards the camera."""
    from hil.render import SimulatedCamera
    from recovery.config import load_config
    from recovery.geometry import Scene

    scene = Scene.from_config(load_config())
    cam = SimulatedCamera(scene, seed=5)
    return [cam.capture(scene.ugv_pose(0.2, 3.0 - 0.2 * i, 0.3)).image for i in range(N_FRAMES)]


@pytest.fixture(scope="module")
def clip(frames, tmp_path_factory):
    path = tmp_path_factory.mktemp("video") / "clip.mp4"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 10.0, (640, 360))
    assert writer.isOpened()
    for f in frames:
        writer.write(f)
    writer.release()
    return path


def _ros_types():
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    return ts, ts.types["sensor_msgs/msg/Image"], ts.types["sensor_msgs/msg/CompressedImage"], \
        ts.types["std_msgs/msg/Header"], ts.types["builtin_interfaces/msg/Time"]


def _write_bag(path, frames, compressed_too: bool = True):
    from rosbags.rosbag2 import Writer

    ts, Image, Compressed, Header, Time = _ros_types()
    with Writer(path, version=9) as w:
        raw = w.add_connection("/camera/image", Image.__msgtype__, typestore=ts)
        comp = w.add_connection("/camera/image/compressed", Compressed.__msgtype__, typestore=ts) \
            if compressed_too else None
        for i, f in enumerate(frames):
            stamp = Time(sec=1700000000 + i // 10, nanosec=(i % 10) * 100_000_000)
            header = Header(stamp=stamp, frame_id="camera")
            rgb = cv2.cvtColor(f, cv2.COLOR_BGR2RGB)
            msg = Image(header=header, height=f.shape[0], width=f.shape[1], encoding="rgb8",
                        is_bigendian=0, step=f.shape[1] * 3, data=rgb.reshape(-1))
            # receive time 50 ms after the stamp: t must come from the header
            recv = (1700000000 + i // 10) * 10**9 + (i % 10) * 100_000_000 + 50_000_000
            w.write(raw, recv, ts.serialize_cdr(msg, Image.__msgtype__))
            if comp is not None:
                ok, jpg = cv2.imencode(".jpg", f, [cv2.IMWRITE_JPEG_QUALITY, 95])
                cmsg = Compressed(header=header, format="jpeg", data=jpg.reshape(-1))
                w.write(comp, recv, ts.serialize_cdr(cmsg, Compressed.__msgtype__))
    return path


@pytest.fixture(scope="module")
def bag(frames, tmp_path_factory):
    pytest.importorskip("rosbags")
    return _write_bag(tmp_path_factory.mktemp("bag") / "run", frames)


def test_image_files(frames, tmp_path):
    paths = []
    for i, f in enumerate(frames[:2]):
        paths.append(tmp_path / f"{i}.png")
        cv2.imwrite(str(paths[-1]), f)
    gray = tmp_path / "gray.png"
    cv2.imwrite(str(gray), cv2.cvtColor(frames[0], cv2.COLOR_BGR2GRAY))
    with ImageFiles([*paths, gray], period_s=0.5) as src:
        got = list(src)
    assert [f.t for f in got] == [0.0, 0.5, 1.0] and [f.index for f in got] == [0, 1, 2]
    np.testing.assert_array_equal(got[1].image, frames[1])
    assert got[2].image.shape == (360, 640, 3)
    with pytest.raises(SourceError, match="cannot read"):
        list(ImageFiles([tmp_path / "missing.png"]))


def test_video_file_frames_and_times(clip, frames):
    with VideoFile(clip) as src:
        assert src.fps == pytest.approx(10.0)
        got = list(src)
    assert len(got) == N_FRAMES
    assert [f.t for f in got] == pytest.approx([i / 10.0 for i in range(N_FRAMES)])
    assert got[0].image.shape == (360, 640, 3) and got[0].name.endswith("clip.mp4#0")
    # lossy codec: close to the written frames, not equal
    assert np.abs(got[2].image.astype(int) - frames[2]).mean() < 12
    with pytest.raises(SourceError, match="no such video"):
        VideoFile(clip.parent / "missing.mp4")


def test_camera_device_through_videocapture(clip):
    """cv2.VideoCapture opens a device index, a device path or a URL alike: the file stands in
    for a camera, stamped by the given clock."""
    ticks = iter(np.arange(100.0, 200.0, 0.25))
    with CameraDevice(str(clip), clock=lambda: next(ticks)) as cam:
        grab = cam.grabber()
        first, second = grab(), grab()
        assert first[1] == 100.0 and second[1] == 100.25
        assert first[0].shape == (360, 640, 3)
        rest = [grab() for _ in range(N_FRAMES)]
        assert rest[-1] is None and grab() is None  # exhausted
    with pytest.raises(SourceError, match="cannot open"):
        CameraDevice("/dev/no-such-camera-device")


def test_ros2_bag_header_stamps_raw_and_compressed(bag, frames):
    with RosBag(bag, "/camera/image") as src:
        assert src.message_count == N_FRAMES and src.msgtype == "sensor_msgs/msg/Image"
        got = list(src)
    assert [f.t for f in got] == pytest.approx([1700000000 + 0.1 * i for i in range(N_FRAMES)])
    np.testing.assert_array_equal(got[3].image, frames[3])  # rgb8 -> BGR, lossless
    with RosBag(bag, "/camera/image/compressed") as src:
        comp = list(src)
    assert len(comp) == N_FRAMES and comp[0].t == got[0].t
    assert np.abs(comp[1].image.astype(int) - frames[1]).mean() < 6
    with RosBag(bag, "/camera/image", use_header_stamp=False) as src:
        assert next(iter(src)).t == pytest.approx(1700000000.05)
    with pytest.raises(SourceError, match="give --topic"):
        RosBag(bag)
    with pytest.raises(SourceError, match="no sensor_msgs"):
        RosBag(bag, "/nope")


def test_ros_image_encodings():
    _, Image, _, Header, Time = _ros_types()
    header = Header(stamp=Time(sec=0, nanosec=0), frame_id="c")
    bgr = np.random.default_rng(0).integers(0, 255, (4, 6, 3), dtype=np.uint8)

    def msg(enc, data, step):
        return Image(header=header, height=4, width=6, encoding=enc, is_bigendian=0, step=step,
                     data=np.ascontiguousarray(data).reshape(-1).view(np.uint8))

    t = "sensor_msgs/msg/Image"
    np.testing.assert_array_equal(image_from_ros(msg("bgr8", bgr, 18), t), bgr)
    bgra = np.dstack([bgr, np.full((4, 6), 255, np.uint8)])
    np.testing.assert_array_equal(image_from_ros(msg("bgra8", bgra, 24), t), bgr)
    mono = bgr[:, :, 0].copy()
    out = image_from_ros(msg("mono8", mono, 6), t)
    assert out.shape == (4, 6, 3) and (out[:, :, 1] == mono).all()
    mono16 = mono.astype(np.uint16) << 8
    assert (image_from_ros(msg("mono16", mono16, 12), t)[:, :, 2] == mono).all()
    padded = np.zeros((4, 20, 3), np.uint8)  # a row step longer than the row
    padded[:, :6] = bgr
    np.testing.assert_array_equal(image_from_ros(msg("bgr8", padded, 60), t), bgr)
    with pytest.raises(SourceError, match="not supported"):
        image_from_ros(msg("32FC1", mono, 6), t)


def test_open_source_needs_exactly_one():
    with pytest.raises(SourceError, match="exactly one"):
        open_source()
    with pytest.raises(SourceError, match="exactly one"):
        open_source(images=["a.png"], video="b.mp4")


def _json_lines(capsys):
    out = capsys.readouterr().out.strip().splitlines()
    return [json.loads(line) for line in out]


def test_detect_video_json_prints_one_result_per_frame(clip, capsys):
    assert main(["detect", "--video", str(clip), "--json"]) == 0
    lines = _json_lines(capsys)  # stdout holds only JSON
    assert len(lines) == N_FRAMES
    assert [r["frame"] for r in lines] == list(range(N_FRAMES))
    assert [r["t"] for r in lines] == pytest.approx([i / 10.0 for i in range(N_FRAMES)])
    assert all(r["image_size"] == [640, 360] and "ugvs" in r for r in lines)


def test_detect_bag_json_prints_one_result_per_frame(bag, capsys, tmp_path):
    assert main(["detect", "--bag", str(bag), "--topic", "/camera/image", "--json",
                 "--max-frames", "3", "--overlay", str(tmp_path)]) == 0
    lines = _json_lines(capsys)
    assert len(lines) == 3
    assert lines[1]["t"] == pytest.approx(1700000000.1)
    assert all((tmp_path / f"frame_{i:06d}_overlay.png").is_file() for i in range(3))
    assert main(["detect", "--bag", str(bag), "--topic", "/nope"]) == 2
    assert "no sensor_msgs" in capsys.readouterr().err
    assert main(["detect", "--bag", str(bag), "--video", "x.mp4"]) == 2


def test_source_feeds_the_threaded_runner(clip):
    """A source's grabber is the ThreadedRunner's grab: every frame reaches perception."""
    import threading
    import time

    from recovery.config import load_config
    from recovery.runner import ThreadedRunner
    from recovery.system import RecoverySystem

    system = RecoverySystem(load_config(), solver_deadline_s=None)
    stamps, lock = [], threading.Lock()
    perceive = system.perceive

    def recording_perceive(image, t):
        with lock:
            stamps.append(t)
        return perceive(image, t)

    system.perceive = recording_perceive
    with VideoFile(clip) as src:
        grab = src.grabber()
        fed = []

        def one_at_a_time():  # hand a frame only once the previous one was taken
            with lock:
                if len(stamps) < len(fed):
                    return None
            frame = grab()
            if frame is not None:
                fed.append(frame[1])
            return frame

        runner = ThreadedRunner(system, one_at_a_time, lambda cmd: None, control_period=0.05)
        with runner:
            end = time.monotonic() + 120.0
            while time.monotonic() < end and len(stamps) < N_FRAMES and runner.error is None:
                time.sleep(0.01)
    assert runner.error is None
    assert stamps == pytest.approx([i / 10.0 for i in range(N_FRAMES)])


def test_mcap_storage_and_ros1_bags(frames, tmp_path):
    """ROS 2 bags in MCAP storage (the default since Iron) and ROS 1 .bag files read alike."""
    pytest.importorskip("rosbags")
    from rosbags.rosbag1 import Writer as Writer1
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    ts, Image, _, Header, Time = _ros_types()
    with Writer(tmp_path / "mcapbag", version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conn = w.add_connection("/cam", Image.__msgtype__, typestore=ts)
        for i, f in enumerate(frames[:2]):
            msg = Image(header=Header(stamp=Time(sec=10 + i, nanosec=0), frame_id="c"),
                        height=360, width=640, encoding="bgr8", is_bigendian=0, step=640 * 3,
                        data=f.reshape(-1))
            w.write(conn, (10 + i) * 10**9, ts.serialize_cdr(msg, Image.__msgtype__))
    with RosBag(tmp_path / "mcapbag") as src:  # the only image topic
        got = list(src)
    assert [f.t for f in got] == [10.0, 11.0]
    np.testing.assert_array_equal(got[1].image, frames[1])

    ts1 = get_typestore(Stores.ROS1_NOETIC)
    Image1, Header1 = ts1.types["sensor_msgs/msg/Image"], ts1.types["std_msgs/msg/Header"]
    Time1 = ts1.types["builtin_interfaces/msg/Time"]
    with Writer1(tmp_path / "run.bag") as w:
        conn = w.add_connection("/cam", Image1.__msgtype__, typestore=ts1)
        msg = Image1(header=Header1(seq=0, stamp=Time1(sec=5, nanosec=500_000_000),
                                    frame_id="c"), height=360, width=640, encoding="bgr8",
                     is_bigendian=0, step=640 * 3, data=frames[0].reshape(-1))
        w.write(conn, 6 * 10**9, ts1.serialize_ros1(msg, Image1.__msgtype__))
    with RosBag(tmp_path / "run.bag", "/cam") as src:
        (one,) = list(src)
    assert one.t == 5.5
    np.testing.assert_array_equal(one.image, frames[0])
