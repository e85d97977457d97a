"""KeypointDetector end to end on small contract models built in the test."""

from __future__ import annotations

import logging

import cv2
import numpy as np
import pytest

from recovery.keypoints.detector import KeypointDetector
from recovery.keypoints.model import ModelError
from recovery.keypoints.preprocess import ImageError, grid_to_input, letterbox, roi_box

from .models import encoder_model, tiny_torch_model
from .synth import QUAD_A, QUAD_B, add_ugv, blank_maps, encode_maps_image

TOL_PX = 1.5  # 0.15 grid px of refinement error at stride 8, plus 1/255 quantisation


@pytest.fixture(scope="module")
def encoder_path(tmp_path_factory):
    return encoder_model(tmp_path_factory.mktemp("models") / "encoder.onnx")


@pytest.fixture(scope="module")
def detector(encoder_path):
    return KeypointDetector(encoder_path, threads=1)


@pytest.fixture(scope="module")
def scene_image():
    hm, pafs = blank_maps()
    add_ugv(hm, pafs, QUAD_A)
    add_ugv(hm, pafs, QUAD_B, peak=0.8)
    return encode_maps_image(hm, pafs)  # 360 x 640


def test_full_frame_corners_in_original_pixels(detector, scene_image):
    res = detector.detect(scene_image, return_maps=True)
    assert res.image_size == (640, 360) and res.roi is None
    assert len(res.ugvs) == 2
    assert np.abs(res.ugvs[0].corners - grid_to_input(QUAD_A, 8)).max() < TOL_PX
    assert np.abs(res.ugvs[1].corners - grid_to_input(QUAD_B, 8)).max() < TOL_PX
    assert res.heatmaps.shape == (5, 45, 80) and res.pafs.shape == (8, 45, 80)
    assert set(res.timings_ms) == {"preprocess", "network", "assembly"}
    assert res.best is res.ugvs[0]


def test_resized_input_maps_back(detector, scene_image):
    small = detector.detect(scene_image).ugvs[0].corners
    big_img = cv2.resize(scene_image, (1280, 720), interpolation=cv2.INTER_NEAREST)
    big = detector.detect(big_img)
    assert big.image_size == (1280, 720)
    # 2x: original u = 2 u_in + 0.5 (pixel centres); INTER_AREA undoes the nearest upscale.
    assert np.allclose(big.ugvs[0].corners, 2 * small + 0.5, atol=1e-6)


def test_letterbox_pads_and_maps_back():
    img = np.zeros((300, 300, 3), np.uint8)
    blob, lb = letterbox(img, 360, 640)
    assert blob.shape == (1, 3, 360, 640) and lb.pad_x == 140 and lb.pad_y == 0
    pts = np.array([[0.0, 0.0], [299.0, 150.0]])
    assert np.allclose(lb.to_original(lb.to_input(pts)), pts)
    assert np.abs(blob[0, :, :, :100]).max() < 0.02  # padding normalises to ~0


def test_roi_mode_matches_full_frame(detector, scene_image):
    full = detector.detect(scene_image)
    pred = grid_to_input(QUAD_B, 8) + np.array([3.0, -2.0])  # a slightly wrong prediction
    res = detector.detect(scene_image, roi=pred, return_maps=True)
    assert res.roi is not None and "roi_rejected" not in res.timings_ms
    x0, y0, x1, y1 = res.roi
    assert (x1 - x0, y1 - y0) == (320, 192) and x0 % 8 == 0 and y0 % 8 == 0
    assert res.heatmaps.shape == (5, 24, 40)
    assert np.allclose(res.best.corners, full.ugvs[1].corners, atol=1e-6)
    # A box works too, and the ROI at half scale on a 2x image matches as well.
    big_img = cv2.resize(scene_image, (1280, 720), interpolation=cv2.INTER_NEAREST)
    big = detector.detect(big_img, roi=np.array([*(2 * pred.min(0)), *(2 * pred.max(0))]))
    assert big.roi is not None and (big.roi[2] - big.roi[0]) == 640
    assert np.allclose(big.best.corners, 2 * full.ugvs[1].corners + 0.5, atol=1e-6)
    # A larger UGV: a larger ROI input at the same scale, the same result.
    res = detector.detect(scene_image, roi=grid_to_input(QUAD_A, 8) - 5.0)
    assert res.roi is not None and (res.roi[2] - res.roi[0], res.roi[3] - res.roi[1]) == (320, 256)
    assert np.allclose(res.best.corners, full.ugvs[0].corners, atol=1e-6)


def test_roi_box_dynamic_model_keeps_full_frame_scale():
    full = (360, 640)
    # Small region: the minimum ROI input at full-frame scale, origin snapped to the stride.
    assert roi_box(np.array([100.0, 100.0, 140.0, 130.0]), 640, 360, 320, 192, 1.0, 8,
                   full_input=full) == ((0, 16, 320, 208), (192, 320))
    # Large region: the input grows in steps of 32 px, the scale stays 1.
    quad = grid_to_input(QUAD_A, 8)  # 176 x 152 px, + 44 px margin each side
    (x0, y0, x1, y1), (h, w) = roi_box(quad, 640, 360, 320, 192, 1.0, 8, full_input=full)
    assert (w, h) == (x1 - x0, y1 - y0) == (320, 256)
    assert x0 <= quad[:, 0].min() - 40 and x1 >= quad[:, 0].max() + 40 and x0 % 8 == 0
    # Near the border: shifted inside, never shrunk below the ROI size.
    assert roi_box(np.array([620.0, 340.0, 630.0, 350.0]), 640, 360, 320, 192, 1.0, 8,
                   full_input=full) == ((320, 168, 640, 360), (192, 320))
    # 1920 x 1080 at full-frame scale 1/3: crop 960 x 576 for the 320 x 192 input.
    b, size = roi_box(np.array([900.0, 500.0, 950.0, 540.0]), 1920, 1080, 320, 192, 1 / 3, 8,
                      full_input=full)
    assert (b[2] - b[0], b[3] - b[1]) == (960, 576) and b[0] % 24 == 0 and size == (192, 320)
    # A region as large as the image: the full frame.
    assert roi_box(np.array([0.0, 0.0, 639.0, 359.0]), 640, 360, 320, 192, 1.0, 8,
                   full_input=full) == ((0, 0, 640, 360), (360, 640))
    assert roi_box(np.array([[np.nan, np.nan], [-50.0, -60.0]]), 640, 360, 320, 192, 1.0, 8) \
        is None


def test_roi_box_static_model_takes_the_roi_aspect():
    (x0, y0, x1, y1), size = roi_box(grid_to_input(QUAD_A, 8), 640, 360, 320, 192, 1.0, 8)
    assert size == (192, 320)
    assert (x1 - x0) * 3 == pytest.approx((y1 - y0) * 5, abs=5)


@pytest.fixture(scope="module")
def image_b():
    hm, pafs = blank_maps()
    add_ugv(hm, pafs, QUAD_B)
    return encode_maps_image(hm, pafs)


def test_roi_falls_back_to_full_frame(detector, image_b):
    empty_area = np.array([[40.0, 300.0], [80.0, 340.0]])
    res = detector.detect(image_b, roi=empty_area)
    assert res.roi is None and "roi_rejected" in res.timings_ms
    assert len(res.ugvs) == 1
    res = detector.detect(image_b, roi=empty_area, fallback=False)
    assert res.roi == (0, 168, 320, 360) and res.ugvs == ()
    outside = detector.detect(image_b, roi=np.array([2000.0, 2000.0, 2100.0, 2100.0]))
    assert outside.roi is None and len(outside.ugvs) == 1
    with pytest.raises(ValueError, match="roi"):
        detector.detect(image_b, roi=np.zeros(3))


def test_roi_rejects_ugv_cut_by_crop(detector, scene_image):
    # The crop (0, 64, 320, 256) holds only k1, k2 of UGV A (x 244 and 228; k3, k4 at x ~400).
    res = detector.detect(scene_image, roi=np.array([150.0, 150.0, 170.0, 170.0]), fallback=False)
    assert res.roi == (0, 64, 320, 256) and res.best.visible_mask().sum() == 2
    res = detector.detect(scene_image, roi=np.array([150.0, 150.0, 170.0, 170.0]))
    assert res.roi is None and len(res.ugvs) == 2 and res.best.present.all()


@pytest.mark.parametrize("bad, message", [
    (None, "None"),
    ("not an image", "numpy array"),
    (np.zeros((0, 10, 3), np.uint8), "empty"),
    (np.full((40, 40, 3), np.nan, np.float32), "all NaN"),
    (np.where(np.eye(40)[..., None] > 0, np.nan, 0).repeat(3, 2), "NaN"),
    (np.zeros((40, 40, 3), np.float32), "uint8"),
    (np.zeros((40, 40), np.uint8), "1 channel"),
    (np.zeros((40, 40, 4), np.uint8), r"\(H, W, 3\)"),
    (np.zeros((4, 40, 3), np.uint8), "too small"),
])
def test_bad_images_raise(detector, bad, message):
    with pytest.raises(ImageError, match=message):
        detector.detect(bad)


def test_bad_models_raise(tmp_path):
    with pytest.raises(ModelError, match="not found"):
        KeypointDetector(tmp_path / "missing.onnx")
    corrupt = tmp_path / "corrupt.onnx"
    corrupt.write_bytes(b"\x08\x07 this is not a protobuf" * 10)
    with pytest.raises(ModelError, match="corrupt"):
        KeypointDetector(corrupt)
    with pytest.raises(ModelError, match="heatmaps.*5 channels"):
        KeypointDetector(encoder_model(tmp_path / "hm4.onnx", n_heatmaps=4))
    with pytest.raises(ModelError, match="pafs.*8 channels"):
        KeypointDetector(encoder_model(tmp_path / "paf6.onnx", n_pafs=6))


def test_static_model_runs_roi_at_static_size(tmp_path, scene_image, caplog):
    path = encoder_model(tmp_path / "static.onnx", static_hw=(360, 640))
    with caplog.at_level(logging.WARNING):
        det = KeypointDetector(path)
    assert "static input" in caplog.text and det.roi_input_size == (360, 640)
    res = det.detect(scene_image, roi=grid_to_input(QUAD_A, 8))
    assert res.best is not None
    with pytest.raises(ModelError, match="static input"):
        KeypointDetector(path, input_size=(192, 320))


def test_from_config(encoder_path):
    from recovery.config import load_config

    cfg = load_config().detector
    import dataclasses

    det = KeypointDetector.from_config(dataclasses.replace(cfg, model=str(encoder_path)))
    assert det.input_size == (cfg.input_height, cfg.input_width)
    assert det.roi_input_size == (cfg.roi_input_height, cfg.roi_input_width)


def _cv2_outputs(path, blob):
    net = cv2.dnn.readNetFromONNX(str(path))
    net.setInput(blob, "image")
    return net.forward(["heatmaps", "pafs"])


def test_encoder_model_same_in_opencv_dnn(detector, encoder_path, scene_image):
    blob, _ = letterbox(scene_image, 360, 640)
    hm, pafs = detector.run_network(blob)
    hm2, pafs2 = _cv2_outputs(encoder_path, blob)
    assert np.allclose(hm, hm2, atol=1e-4) and np.allclose(pafs, pafs2, atol=1e-4)


def test_untrained_torch_model_end_to_end_and_opencv_dnn(tmp_path):
    pytest.importorskip("torch", reason="torch exports the untrained test network")
    path = tiny_torch_model(tmp_path / "tiny.onnx")
    det = KeypointDetector(path, threads=1)
    rng = np.random.default_rng(3)
    img = rng.integers(0, 256, (480, 800, 3), dtype=np.uint8)
    res = det.detect(img, return_maps=True)
    assert res.heatmaps.shape == (5, 45, 80) and res.pafs.shape == (8, 45, 80)
    for u in res.ugvs:
        assert u.corners.shape == (4, 2) and np.all(np.isfinite(u.corners[u.present]))
    assert [u.score for u in res.ugvs] == sorted((u.score for u in res.ugvs), reverse=True)
    roi = det.detect(img, roi=np.array([100.0, 100.0, 300.0, 250.0]), fallback=False,
                     return_maps=True)
    assert roi.heatmaps.shape == (5, 24, 40)
    blob, _ = letterbox(img, 360, 640)
    hm, pafs = det.run_network(blob)
    hm2, pafs2 = _cv2_outputs(path, blob)
    assert np.allclose(hm, hm2, atol=1e-4) and np.allclose(pafs, pafs2, atol=1e-4)
