"""MCAP recordings: what is written reads back, with the stock mcap reader too."""

import json

import numpy as np
import pytest
from mcap.reader import make_reader

from recovery.offline.recording import RecordingWriter, decode_image, read_recording


def test_round_trip(tmp_path):
    path = tmp_path / "run.mcap"
    image = np.zeros((36, 64, 3), np.uint8)
    image[10:20, 10:30] = (0, 128, 255)
    with RecordingWriter(path) as rec:
        rec.write("/calibration", 0.0, {"T_world_cam": np.eye(4)})
        for i in range(5):
            t = 0.1 * i
            rec.write_image(t, image)
            rec.write("/detection", t, {"corners": np.array([[1.0, 2.0], [np.nan, np.nan],
                                                             [3, 4], [5, 6]]),
                                        "present": np.array([True, False, True, True])})
            rec.write("/ground_truth", t, {"x": 1.0 + i, "y": 2.0, "yaw": 0.1})
    messages = list(read_recording(path))
    assert [m.topic for m in messages[:4]] == ["/calibration", "/camera/image", "/detection",
                                               "/ground_truth"]
    det = [m for m in messages if m.topic == "/detection"][2]
    assert det.t == pytest.approx(0.2) and det.record["corners"][1] == [None, None]
    img = decode_image([m for m in messages if m.topic == "/camera/image"][0].record)
    assert img.shape == image.shape and abs(int(img[15, 20, 2]) - 255) < 30
    gt = [m.record["x"] for m in read_recording(path, topics=("/ground_truth",))]
    assert gt == [1.0, 2.0, 3.0, 4.0, 5.0]
    # The stock reader sees the schemas Foxglove needs.
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    names = {s.name for s in summary.schemas.values()}
    assert "foxglove.CompressedImage" in names
    assert json.loads(next(s for s in summary.schemas.values()
                           if s.name == "foxglove.CompressedImage").data)["title"] == \
        "foxglove.CompressedImage"


def test_unknown_topic_is_refused(tmp_path):
    with RecordingWriter(tmp_path / "x.mcap") as rec, pytest.raises(ValueError, match="unknown"):
        rec.write("/nope", 0.0, {})
