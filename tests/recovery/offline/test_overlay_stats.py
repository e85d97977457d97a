"""Overlays draw what they say; ONNX graph counts on hand-countable models."""

from __future__ import annotations

import numpy as np
import pytest

from recovery.config import load_config
from recovery.geometry import Scene
from recovery.keypoints.types import UgvDetection
from recovery.offline.overlay import EDGE_COLOURS, draw_detection, draw_pose, draw_text
from tests.recovery.keypoints.models import encoder_model, tiny_torch_model


def _det(inferred=(False, False, False, False)):
    c = np.array([[100.0, 100.0], [100.0, 200.0], [300.0, 200.0], [300.0, 100.0]])
    return UgvDetection(corners=c, present=np.ones(4, bool), inferred=np.array(inferred),
                        scores=np.full(4, 0.9), score=0.9)


def test_draw_detection_edges_in_four_colours():
    img = np.zeros((360, 640, 3), np.uint8)
    out = draw_detection(img, _det(), label=False)
    assert img.max() == 0  # the input is not modified
    mids = [(150, 100), (200, 250), (150, 300), (100, 200)]  # (y, x) on edges e0..e3
    for (y, x), colour in zip(mids, EDGE_COLOURS, strict=True):
        assert tuple(int(v) for v in out[y, x]) == colour


def test_draw_text_is_white_on_a_dark_band_as_wide_as_the_text():
    """On a bright frame every line is readable and nothing is drawn beyond its own width (an
    outline drawn thicker than the text ran wider and doubled it)."""
    import cv2

    img = np.full((120, 640, 3), 230, np.uint8)
    lines = ["#0 score 0.65", "ground: x +1.129 m  y +1.647 m  yaw +171.1 deg  reproj 14.40 px"]
    out = draw_text(img, lines)
    assert img.min() == 230                                  # the input is not modified
    changed = np.any(out != img, axis=2)
    width = cv2.getTextSize(lines[1], cv2.FONT_HERSHEY_SIMPLEX, 0.45, 1)[0][0]
    assert np.flatnonzero(changed.any(axis=0)).max() <= 8 + width + 3
    row = out[26:36, 8:8 + width]                            # the second line's band
    assert row.max() > 200 and np.median(row) < 100          # white text, dark band
    descenders = draw_text(img, ["pgyq", "next line"])[19:21, 8:40]   # not darkened by line 2
    assert descenders.max() > 200


def test_draw_detection_inferred_corner_is_hollow():
    img = np.zeros((360, 640, 3), np.uint8)
    solid = draw_detection(img, _det(), label=False)
    hollow = draw_detection(img, _det((False, False, True, False)), label=False)
    assert solid[200, 300].min() == 255 and hollow[200, 300].max() < 255


def test_draw_pose_box_and_axes_at_the_projection():
    scene = Scene.from_config(load_config())
    T = scene.ugv_pose(0.0, 0.5, 0.2)
    img = np.zeros((360, 640, 3), np.uint8)
    out = draw_pose(img, T, scene)
    quad, _ = scene.project_corners(T)
    assert out.any()
    for x, y in quad:  # the box's top corners are drawn
        assert out[int(round(y)) - 1:int(round(y)) + 2, int(round(x)) - 1:int(round(x)) + 2].any()
    big = draw_pose(np.zeros((720, 1280, 3), np.uint8), T, scene)  # scaled to the image size
    x, y = quad[0] * 2 + 0.5
    assert big[int(round(y)) - 2:int(round(y)) + 3, int(round(x)) - 2:int(round(x)) + 3].any()


def test_graph_stats_encoder_hand_count(tmp_path):
    pytest.importorskip("onnx", reason="graph_stats reads the graph with onnx")
    from recovery.offline.keypoint_eval.graph_stats import graph_stats

    g = graph_stats(encoder_model(tmp_path / "enc.onnx"), 360, 640)
    assert g["params"] == 13 * 3 * 64 + 13
    assert g["macs"] == 13 * 45 * 80 * 3 * 64


def test_graph_stats_tiny_torch_hand_count(tmp_path):
    pytest.importorskip("torch")
    from recovery.offline.keypoint_eval.graph_stats import graph_stats

    g = graph_stats(tiny_torch_model(tmp_path / "tiny.onnx"), 360, 640)
    expect = (180 * 320 * 8 * 27 + 90 * 160 * 16 * 4 * 9 + 45 * 80 * 16 * 16 * 9
              + 45 * 80 * 16 * (5 + 8))
    assert g["macs"] == expect
    assert g["gflops"] == pytest.approx(expect / 1e9)
