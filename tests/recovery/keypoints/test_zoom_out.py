"""Zoom out for big, near UGVs (recovery.keypoints.zoom.add_coarse + KeypointDetector).

The stand-in network is test_zoom's ``MarkerNet`` with ``blind_px``: a UGV at least that big
(input px) is not seen at all, as the real stride-8 network misses near UGVs whose corners need
more context than its view holds (MODELS.md, "Zoom out"); at half scale the same UGV is under
``blind_px`` and found. Nothing here depends on wall-clock speed.
"""

from __future__ import annotations

import dataclasses
import json
import logging

import numpy as np
import pytest

from recovery.config import ConfigError, load_config
from recovery.keypoints.detector import KeypointDetector
from recovery.keypoints.zoom import ZoomSettings, add_coarse, is_big

from .models import encoder_model
from .test_zoom import BIG, SMALL, TOL_PX, MarkerNet, _config, _det, coco_set, make, quad, scene

__all__ = ["coco_set", "encoder_path"]

NEAR = quad(320.0, 180.0, 150.0)   # 150 px: unseen at full scale when blind_px = 100
BLIND_PX = 100.0


@pytest.fixture(scope="module")
def encoder_path(tmp_path_factory):
    return encoder_model(tmp_path_factory.mktemp("models") / "encoder.onnx")


def test_a_near_ugv_the_full_frame_misses_is_found_at_half_scale(encoder_path):
    plain, _ = make(encoder_path, blind_px=BLIND_PX)
    assert plain.detect(scene([NEAR])).ugvs == ()   # what the zoom out is for
    det, net = make(encoder_path, blind_px=BLIND_PX, zoom_out_scale=0.5)
    res = det.detect(scene([NEAR]))
    assert net.inputs == [(360, 640), (184, 320)]
    assert len(res.ugvs) == 1 and res.ugvs[0].n_present == 4
    assert np.abs(res.ugvs[0].corners - NEAR).max() < 2 * TOL_PX   # half scale: coarser
    assert det.zoom_out_stats == {"frames": 1, "added": 1, "replaced": 0}
    assert {"zoom_out_preprocess", "zoom_out_network", "zoom_out_assembly"} <= set(res.timings_ms)


def test_zoom_out_off_changes_nothing(encoder_path):
    det, net = make(encoder_path, blind_px=BLIND_PX)
    assert not det.zoom.out_enabled   # off unless asked for (the configuration asks)
    # BIG moved off NEAR's corners (the stand-in groups each k1 with the nearest marker of
    # every other type; at BIG's own place its k1 took NEAR's k4, a folded quad)
    res = det.detect(scene([NEAR, quad(560.0, 250.0, 60.0)]))
    assert net.inputs == [(360, 640)] and len(res.ugvs) == 1
    assert "zoom_out_network" not in res.timings_ms and det.zoom_out_stats["frames"] == 0


def test_a_complete_full_frame_detection_stays(encoder_path):
    """BIG (60 px) is complete in full frame and partial at half scale: kept as it was."""
    plain, _ = make(encoder_path)
    det, net = make(encoder_path, zoom_out_scale=0.5, zoom_out_min_px=0.0)
    ref, res = plain.detect(scene([BIG])), det.detect(scene([BIG]))
    assert len(net.inputs) == 2 and len(res.ugvs) == 1
    assert np.array_equal(res.ugvs[0].corners, ref.ugvs[0].corners)
    assert det.zoom_out_stats == {"frames": 1, "added": 0, "replaced": 0}


def test_a_partial_full_frame_look_is_replaced(encoder_path):
    det, _ = make(encoder_path, blind_px=BLIND_PX, blind_partial=True, zoom_out_scale=0.5)
    res = det.detect(scene([NEAR]))
    assert len(res.ugvs) == 1 and res.ugvs[0].n_present == 4
    assert np.abs(res.ugvs[0].corners - NEAR).max() < 2 * TOL_PX
    assert det.zoom_out_stats == {"frames": 1, "added": 0, "replaced": 1}


def test_coarse_detections_under_the_size_floor_are_not_added(encoder_path):
    """An 80 px UGV unseen in full frame (blind at 70) is found at half scale but kept only
    when at least zoom_out_min_px big."""
    mid = quad(320.0, 180.0, 80.0)
    for min_px, n in ((100.0, 0), (60.0, 1)):
        det, _ = make(encoder_path, blind_px=70.0, zoom_out_scale=0.5, zoom_out_min_px=min_px)
        assert len(det.detect(scene([mid])).ugvs) == n


def test_zoom_out_on_a_large_image_maps_back(encoder_path):
    """A 1280 x 720 frame: full-frame scale 0.5, zoom out 0.25 of the original (markers of
    9 px, so that they stay whole at that scale)."""
    near = 2 * NEAR + 0.5
    det, net = make(encoder_path, blind_px=BLIND_PX, zoom_out_scale=0.5)
    res = det.detect(scene([near], 1280, 720, half=4))
    assert net.inputs == [(360, 640), (184, 320)]
    assert len(res.ugvs) == 1 and np.abs(res.ugvs[0].corners - near).max() < 4 * TOL_PX


def test_roi_mode_is_not_zoomed_out(encoder_path):
    det, net = make(encoder_path, zoom_out_scale=0.5)
    res = det.detect(scene([BIG]), roi=BIG)
    assert res.roi is not None and len(net.inputs) == 1
    assert det.zoom_out_stats["frames"] == 0


def test_static_model_warns_and_stays_off(tmp_path, caplog):
    with caplog.at_level(logging.WARNING):
        det = KeypointDetector(encoder_model(tmp_path / "s.onnx", static_hw=(360, 640)),
                               threads=1, zoom_out_scale=0.5)
    assert not det.zoom.out_enabled and "zoom out" in caplog.text
    det.session = MarkerNet()
    det.detect(scene([BIG]))
    assert det.zoom_out_stats["frames"] == 0


# ----------------------------------------------------------------------------- pure parts
def test_add_coarse_rules():
    near, piece = _det(NEAR, score=0.6), _det(NEAR, present=(1, 1, 0, 0), score=0.9)
    small = _det(SMALL, score=0.8)
    assert is_big(near, 60) and not is_big(small, 60) and is_big(piece, 60)
    # missed by the full frame: added; below the floor: not
    out, added, replaced = add_coarse([small], [near], 60)
    assert (len(out), added, replaced) == (2, 1, 0) and out[0] is small   # best score first
    assert add_coarse([], [small], 60) == ([], 0, 0)
    # a complete full-frame look of the UGV stays; partial ones are replaced by a complete one
    assert add_coarse([near], [_det(NEAR + 3.0, score=0.99)], 60) == ([near], 0, 0)
    out, added, replaced = add_coarse([piece, small], [near], 60)
    assert out == [small, near] and (added, replaced) == (0, 1)
    # complete coarse looks go first: a better-scoring coarse piece of a UGV the full frame
    # missed does not get in ahead of the UGV's complete coarse look (nor count as replaced)
    out, added, replaced = add_coarse([small], [_det(NEAR, present=(1, 1, 0, 0), score=0.95),
                                                near], 60)
    assert out == [small, near] and (added, replaced) == (1, 0)
    # a partial coarse look never replaces anything, nor duplicates a piece already there
    assert add_coarse([piece], [_det(NEAR + 2.0, present=(1, 1, 0, 0))], 60) == ([piece], 0, 0)


def test_zoom_out_settings_are_checked():
    for value in (1.0, -0.1, float("nan"), 2.0, 0.05):
        with pytest.raises(ValueError, match="zoom_out_scale"):
            ZoomSettings(out_scale=value)
    with pytest.raises(ValueError, match="zoom_out_min_px"):
        ZoomSettings(out_scale=0.5, out_min_px=-1.0)
    z = ZoomSettings(out_scale=0.5)
    assert z.out_enabled and not ZoomSettings().out_enabled
    assert z.out_input_size((360, 640), 8) == (184, 320)   # rounded up to the stride
    assert ZoomSettings(out_scale=0.1).out_input_size((360, 640), 8) == (40, 64)
    # a product a hair above a multiple of the stride (float rounding: 0.68 x 1400 / 8 =
    # 119.00000000000001) does not round up
    assert ZoomSettings(out_scale=0.68).out_input_size((1400, 640), 8) == (952, 440)


def test_a_zoom_out_input_under_two_cells_is_refused_at_load(tmp_path):
    with pytest.raises(ValueError, match="zoom_out_scale 0.1 .* 8x16"):
        KeypointDetector(encoder_model(tmp_path / "m.onnx"), threads=1, input_size=(64, 128),
                         zoom_out_scale=0.1)


def test_config_keys_validated_and_passed(encoder_path):
    d = load_config().detector
    assert (d.zoom_out_scale, d.zoom_out_min_px) == (0.5, 60.0)   # shipped: on
    assert _config(zoom_out_scale=0).detector.zoom_out_scale == 0.0   # 0 = off
    for key, bad in (("zoom_out_scale", 1.0), ("zoom_out_scale", -0.5),
                     ("zoom_out_scale", 0.05), ("zoom_out_min_px", -1.0)):
        with pytest.raises(ConfigError, match=f"detector.{key}"):
            _config(**{key: bad})
    cfg = _config(zoom_out_scale=0.25, zoom_out_min_px=90).detector
    det = KeypointDetector.from_config(dataclasses.replace(cfg, model=str(encoder_path)))
    assert (det.zoom.out_scale, det.zoom.out_min_px) == (0.25, 90.0)


def test_eval_cli_reports_the_zoom_out(coco_set, capsys):
    from recovery.cli import main

    root, model = coco_set
    args = ["eval", "--data", str(root / "val.json"), "--model", str(model), "--json"]
    assert main(args) == 0   # the shipped config: on
    out = capsys.readouterr().out
    row = json.loads(out.strip().splitlines()[-1])
    assert "zoom out (x0.5, >= 60 px)" in out
    assert row["zoom_out"]["scale"] == 0.5 and row["zoom_out"]["frames"] == row["n_images"]
    assert "zoom_out_network" in row["timings_ms"]
    assert main([*args, "--zoom", '{"zoom_out_scale": 0}']) == 0
    out = capsys.readouterr().out
    assert "zoom out (" not in out and json.loads(out.strip().splitlines()[-1])["recall"] == 1.0
    assert main([*args, "--zoom", '{"zoom_out_scale": 1.5}']) == 2
    assert "zoom_out_scale" in capsys.readouterr().err
