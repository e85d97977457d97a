"""Foxglove-native recordings (issue 15): typed channels on one time base, real schemas on every
channel, version handling, and ``replay --redetect`` on the recorded camera images."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import Writer

from hil.scenario import Scenario, ScenarioParams
from recovery.cli import main
from recovery.config import load_config
from recovery.offline.foxglove import (
    TOPIC_SCHEMAS,
    frame_transform,
    missing_required,
    transform_matrix,
)
from recovery.offline.recording import RECORDING_VERSION, VERSION_KEY, RecordingWriter
from recovery.offline.replay import RecordingError, load_recording, replay


def record(path: Path, perception: str, max_time_s: float, seed: int = 1) -> Path:
    """A short closed-loop run recorded to ``path`` (it need not dock)."""
    with RecordingWriter(path) as rec:
        Scenario(load_config(), ScenarioParams(seed=seed, perception=perception,
                                               max_time_s=max_time_s), recording=rec).run()
    return path


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory) -> Path:
    return record(tmp_path_factory.mktemp("fx") / "run.mcap", "synthetic", 3.0)


@pytest.fixture(scope="module")
def rendered(tmp_path_factory) -> Path:
    # 10 CALIBRATE frames (the UGV on the frame: complete detections) and 1 s coming back
    return record(tmp_path_factory.mktemp("fx") / "run.mcap", "rendered", 1.0)


def stock_read(path: Path):
    """Schemas by topic and decoded (topic, log_time, message) with the stock mcap reader."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        schemas = {ch.topic: summary.schemas.get(ch.schema_id)
                   for ch in summary.channels.values()}
        channels = dict(summary.channels)
        messages = [(ch.topic, m.log_time, json.loads(m.data))
                    for _, ch, m in reader.iter_messages()]
    return schemas, channels, messages


def test_every_channel_has_a_real_schema_and_its_messages_the_required_fields(synthetic):
    schemas, channels, messages = stock_read(synthetic)
    assert set(schemas) == set(TOPIC_SCHEMAS)
    for topic, schema in schemas.items():
        assert schema is not None and schema.encoding == "jsonschema", topic
        body = json.loads(schema.data)
        assert body["title"] == schema.name and body["properties"], topic
        assert body != {"type": "object"} and body["required"], topic
    assert {schemas[t].name for t in ("/tf", "/camera/annotations", "/camera/calibration")} == {
        "foxglove.FrameTransform", "foxglove.ImageAnnotations", "foxglove.CameraCalibration"}
    for ch in channels.values():
        assert ch.message_encoding == "json"
        assert ch.metadata[VERSION_KEY] == str(RECORDING_VERSION)
    seen = {topic for topic, _, _ in messages}
    assert seen >= {"/tf", "/camera/annotations", "/camera/calibration", "/can", "/supervisor",
                    "/viz/estimate", "/viz/reference_path", "/detection", "/estimate"}
    for topic, _, msg in messages:
        assert missing_required(TOPIC_SCHEMAS[topic], msg) == [], topic
    assert missing_required(TOPIC_SCHEMAS["/tf"], {"translation": {"x": 0}}) == [
        ".timestamp", ".parent_frame_id", ".child_frame_id", ".rotation", ".translation.y",
        ".translation.z"]


def test_one_time_base_and_the_transforms(synthetic):
    schemas, _, messages = stock_read(synthetic)
    for topic, log_time, msg in messages:
        if "timestamp" in msg:  # every Foxglove timestamp is the message's log time
            assert msg["timestamp"]["sec"] * 10**9 + msg["timestamp"]["nsec"] == log_time, topic
        for ann in msg.get("points", []) + msg.get("texts", []) + msg.get("circles", []):
            assert ann["timestamp"]["sec"] * 10**9 + ann["timestamp"]["nsec"] == log_time
        if "t" in msg:  # our records: "t" is the log time
            assert round(msg["t"] * 1e9) == log_time, topic
    tfs = [(lt, m) for tp, lt, m in messages if tp == "/tf"]
    children = {m["child_frame_id"] for _, m in tfs}
    assert children == {"camera", "ugv", "camera_true", "ugv_true"}
    assert {m["parent_frame_id"] for _, m in tfs} == {"world"}
    rec = load_recording(synthetic)
    cam = next(m for _, m in tfs if m["child_frame_id"] == "camera")
    assert np.allclose(transform_matrix(cam), rec.calibration.T_world_cam, atol=1e-9)
    # world->ugv is the estimate at each frame: its translation is (x, y) of /estimate
    est = {round(m["t"] * 1e9): m for tp, _, m in messages if tp == "/estimate"}
    ugv = [(lt, m) for lt, m in tfs if m["child_frame_id"] == "ugv"]
    assert len(ugv) == len(est) > 10
    for lt, m in ugv:
        T = transform_matrix(m)
        assert T[0, 3] == pytest.approx(est[lt]["x"]) and T[1, 3] == pytest.approx(est[lt]["y"])
        assert np.arctan2(T[1, 0], T[0, 0]) == pytest.approx(est[lt]["yaw"], abs=1e-9)
    # the camera calibration is the configuration's camera
    cal = [m for tp, _, m in messages if tp == "/camera/calibration"]
    c = load_config().camera
    assert len(cal) == 1 and (cal[0]["width"], cal[0]["height"]) == (c.width, c.height)
    assert cal[0]["K"] == [c.fx, 0.0, c.cx, 0.0, c.fy, c.cy, 0.0, 0.0, 1.0]
    assert cal[0]["distortion_model"] == "plumb_bob" and len(cal[0]["D"]) == 5


def test_can_frames_and_supervisor(synthetic):
    _, _, messages = stock_read(synthetic)
    can = [m for tp, _, m in messages if tp == "/can"]
    names = {m["name"]: m["direction"] for m in can}
    assert names["TRACK_CMD"] == "carrier->ugv" and names["UGV_STATUS"] == "ugv->carrier"
    assert all(m["error"] is None for m in can)
    assert all(m["signals"] for m in can)
    status = [m for m in can if m["name"] == "UGV_STATUS"]
    assert {"LeftSpeed", "RightSpeed"} <= set(status[0]["signals"])
    ts = [m["t"] for m in can]
    assert ts == sorted(ts) and len(set(np.round(ts, 6))) > 20  # stamped at the physics steps
    sup = [m for tp, _, m in messages if tp == "/supervisor"]
    cmd = [m for tp, _, m in messages if tp == "/command"]
    assert [m["state"] for m in sup] == [m["state"] for m in cmd]
    moves = [tr for m in sup for tr in m["transitions"]]
    assert moves and moves[0]["from"] == "CALIBRATE"


def test_rendered_annotations_sit_on_their_images(rendered):
    _, _, messages = stock_read(rendered)
    images = {lt: m for tp, lt, m in messages if tp == "/camera/image"}
    ann = {lt: m for tp, lt, m in messages if tp == "/camera/annotations"}
    assert images and set(ann) == set(images)
    dets = {round(m["t"] * 1e9): m for tp, _, m in messages if tp == "/detection"}
    quads = 0
    for lt, image in images.items():
        assert image["frame_id"] == "camera"
        for a in ann[lt]["points"] + ann[lt]["texts"]:
            assert a["timestamp"] == image["timestamp"]
        corners = dets[lt]["corners"]
        loops = [p for p in ann[lt]["points"] if p["type"] == 2]
        if corners is not None and all(c[0] is not None for c in corners):
            quad = loops[-1]["points"]  # the last loop is the quad (the ROI box comes first)
            assert np.allclose([[p["x"], p["y"]] for p in quad], np.array(corners) + 0.5)
            quads += 1
    assert quads >= 10  # the CALIBRATE frames at least


def test_replay_redetect_agrees_with_the_live_detections(rendered, capsys):
    assert main(["replay", str(rendered), "--redetect", "--tracker", "ekf", "--json"]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    d = out["redetect"]["ekf"]
    n_images = load_recording(rendered, images=True).images
    assert n_images >= 15 and d["frames"] == n_images
    assert d["compared"] >= 10 and d["corners"] >= 40
    assert d["median_px"] < 1.0  # the same model on the JPEG of the frame it saw live
    assert out["version"] == RECORDING_VERSION


def test_redetect_feeds_the_trackers(rendered):
    rec = load_recording(rendered, images=True)
    config = load_config()
    base = replay(rec, config, "ekf")
    again = replay(rec, config, "ekf", redetect=True)
    assert base.redetect is None and again.redetect is not None
    assert again.redetect.frames == rec.images
    assert base.metrics().live_max_abs_diff <= 1e-9   # the recorded detections: the live run
    assert len(again.t) == len(base.t)
    assert again.metrics().live_max_abs_diff > 0      # other (JPEG) detections, other estimates


def test_redetect_needs_images(synthetic, capsys):
    assert main(["replay", str(synthetic), "--redetect"]) == 2
    assert "nothing to re-detect" in capsys.readouterr().err
    with pytest.raises(RecordingError, match="nothing to re-detect"):
        replay(load_recording(synthetic), load_config(), "ekf", redetect=True)


def _untyped(path: Path, version: str | None) -> Path:
    """A recording as version 1 wrote it (one empty-schema record type, no version), or with
    ``version`` in its channel metadata."""
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema("ugv_recovery.Record", "jsonschema", b'{"type":"object"}')
        meta = {} if version is None else {VERSION_KEY: version}
        ch = w.register_channel("/detection", "json", sid, metadata=meta)
        for k in range(3):
            t = 0.1 * k
            rec = {"t": t, "corners": [[100.0 + k, 50.0]] * 4, "present": [True] * 4,
                   "inferred": [False] * 4, "scores": [0.9] * 4, "score": 0.9,
                   "image_size": [640, 360]}
            w.add_message(ch, log_time=round(t * 1e9), data=json.dumps(rec).encode(),
                          publish_time=round(t * 1e9))
        w.finish()
    return path


def test_version_1_reads_and_a_newer_version_is_refused(tmp_path, capsys):
    old = load_recording(_untyped(tmp_path / "v1.mcap", None))
    assert old.version == 1 and len(old.frames) == 3 and old.camera is None
    newer = _untyped(tmp_path / "v3.mcap", "3")
    with pytest.raises(RecordingError, match="recording version 3"):
        load_recording(newer)
    assert main(["replay", str(newer)]) == 2
    assert "version 3" in capsys.readouterr().err


def test_frame_transform_round_trips():
    from recovery.geometry import planar_pose

    T = planar_pose(1.2, -3.4, 2.5, -0.05)
    T[:3, :3] = T[:3, :3] @ np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])  # any rotation
    msg = frame_transform(7, T, "world", "ugv")
    assert np.allclose(transform_matrix(msg), T, atol=1e-12)
    assert msg["timestamp"] == {"sec": 0, "nsec": 7}


def test_foxglove_topics_take_messages_not_records(tmp_path):
    with RecordingWriter(tmp_path / "x.mcap") as rec:
        with pytest.raises(ValueError, match="write_message"):
            rec.write("/tf", 0.0, {})
        with pytest.raises(ValueError, match="not a Foxglove topic"):
            rec.write_message("/detection", 0.0, {})
