"""recovery.loop.calibration_step: gated CALIBRATE frames, the calibration and its covariance."""

import logging

import numpy as np
import pytest

from recovery.calibration import Calibration
from recovery.config import load_config
from recovery.geometry import Scene
from recovery.loop.calibration_step import (
    REPORT_EVERY_FRAMES,
    CalibrationStep,
    check_covariance,
    expected_docked_corners,
)


@pytest.fixture(scope="module")
def scene():
    return Scene.from_config(load_config())


ALL = np.ones(4, bool)


def test_only_detections_near_the_docked_corners_count(scene):
    step = CalibrationStep(frames=2, gate_px=10.0, bias_px=1.0)
    px = expected_docked_corners(scene)
    assert step.offer(px + 30.0, ALL, scene) is None          # outside the gate: not used
    assert step.offer(px + 3.0, ~ALL, scene) is None          # incomplete: not used
    assert step.offer(px + 3.0, ALL, scene) is None           # 1 of 2
    frames = step.offer(px - 3.0, ALL, scene)
    assert frames.shape == (2, 4, 2)


def test_three_found_corners_count_when_one_may_stay_hidden(scene):
    px = expected_docked_corners(scene)
    three = np.array([True, True, False, True])
    four_only = CalibrationStep(frames=1, gate_px=10.0, bias_px=1.0)
    assert four_only.offer(px, three, scene) is None           # the default needs 4
    step = CalibrationStep(frames=2, gate_px=10.0, bias_px=1.0, min_corners=3)
    assert step.offer(px, np.array([True, True, False, False]), scene) is None   # 2: not used
    far = px.copy()
    far[2] += 50.0                                 # the hidden corner's row is not gated
    assert step.offer(far, three, scene) is None
    frames = step.offer(px + 1.0, ALL, scene)
    assert frames.shape == (2, 4, 2)
    assert np.all(np.isnan(frames[0, 2])) and np.all(np.isfinite(frames[1]))
    cal = step.calibrate(frames, scene)
    assert cal.n_frames == 2
    cov = step.covariance(frames, Scene.from_config(load_config(),
                                                    T_world_cam=cal.T_world_cam))
    assert cov.shape == (6, 6) and np.all(np.isfinite(cov))


def test_a_calibration_that_does_not_complete_says_how_it_stands(scene, caplog):
    step = CalibrationStep(frames=10, gate_px=40.0, bias_px=1.0, min_corners=3)
    px = expected_docked_corners(scene)
    with caplog.at_level(logging.WARNING, logger="recovery.loop.calibration_step"):
        for _ in range(REPORT_EVERY_FRAMES - 1):
            step.missed()
        assert not caplog.records                        # not before the first report
        step.missed()
        assert len(caplog.records) == 1
        assert "50 frames, 0 of 10 usable" in caplog.text and "no UGV detected" in caplog.text
        caplog.clear()
        two = np.array([True, False, False, True])
        for _ in range(REPORT_EVERY_FRAMES - 1):
            step.offer(px, two, scene)
        step.offer(px, ALL, scene)                       # one usable detection
        assert len(caplog.records) == 1
        assert "100 frames, 1 of 10 usable" in caplog.text
        assert "best found 4 corner(s)" in caplog.text and ">= 3 found corners" in caplog.text


@pytest.mark.parametrize("level, says", [(4, "brightness 4/255 (under-exposed"),
                                          (120, "brightness 120/255. Check"),
                                          (250, "brightness 250/255 (over-exposed")])
def test_the_report_says_when_the_frames_are_too_dark_or_too_bright(level, says, caplog):
    step = CalibrationStep(frames=10, gate_px=40.0, bias_px=1.0)
    frame = np.full((360, 640, 3), level, np.uint8)
    with caplog.at_level(logging.WARNING, logger="recovery.loop.calibration_step"):
        for _ in range(REPORT_EVERY_FRAMES):
            step.note_image(frame)
            step.missed()
    assert len(caplog.records) == 1 and says in caplog.text


def test_the_report_leaves_out_brightness_when_no_frame_was_noted(caplog):
    step = CalibrationStep(frames=10, gate_px=40.0, bias_px=1.0)
    with caplog.at_level(logging.WARNING, logger="recovery.loop.calibration_step"):
        for _ in range(REPORT_EVERY_FRAMES):
            step.missed()
    assert "brightness" not in caplog.text


def test_the_calibration_of_the_mounts_own_pixels_is_the_mount(scene):
    step = CalibrationStep(frames=3, gate_px=40.0, bias_px=0.0)
    px = expected_docked_corners(scene)
    frames = None
    for _ in range(3):
        frames = step.offer(px, ALL, scene)
    cal = step.calibrate(frames, scene)
    assert isinstance(cal, Calibration) and cal.n_frames == 3
    np.testing.assert_allclose(cal.T_world_cam, np.linalg.inv(scene.T_cam_world), atol=1e-6)
    cov = step.covariance(frames, Scene.from_config(load_config(),
                                                    T_world_cam=cal.T_world_cam))
    assert cov.shape == (6, 6) and np.all(np.isfinite(cov))


@pytest.mark.parametrize("kw", [dict(frames=0, gate_px=40.0, bias_px=1.0),
                                dict(frames=1, gate_px=0.0, bias_px=1.0),
                                dict(frames=1, gate_px=40.0, bias_px=-1.0),
                                dict(frames=1, gate_px=40.0, bias_px=1.0, min_corners=2),
                                dict(frames=1, gate_px=40.0, bias_px=1.0, max_residual_px=-1.0),
                                dict(frames=1, gate_px=40.0, bias_px=1.0,
                                     max_mount_shift_m=-0.1),
                                dict(frames=1, gate_px=40.0, bias_px=1.0,
                                     max_mount_turn_deg=float("nan"))])
def test_bad_settings_are_refused(kw):
    with pytest.raises(ValueError):
        CalibrationStep(**kw)


def test_each_kind_of_refusal_warns_once(scene, caplog):
    """No pose (all corners on one pixel), then beyond the mount (the mount's corners shrunk
    about their centre: a camera farther back): each kind warns the first time only."""
    step = CalibrationStep(frames=2, gate_px=40.0, bias_px=0.0, min_corners=3,
                           max_mount_shift_m=0.3, max_mount_turn_deg=8.0)
    px = expected_docked_corners(scene)
    far = px.mean(axis=0) + 0.8 * (px - px.mean(axis=0))
    with caplog.at_level("WARNING", logger="recovery.loop.calibration_step"):
        for frames in (np.full((2, 4, 2), 300.0), np.full((2, 4, 2), 300.0),
                       np.stack([far, far]), np.stack([far, far])):
            assert step.finish(frames, scene) is None
    warned = [r.getMessage() for r in caplog.records]
    assert step.refused == 4 and len(warned) == 2
    assert "calibration PnP" in warned[0] and "from the configured [mount]" in warned[1]


def test_a_saved_covariance_must_be_a_finite_6x6():
    assert check_covariance(None) is None
    assert check_covariance(np.eye(6).tolist()).dtype == float
    with pytest.raises(ValueError, match="finite 6x6"):
        check_covariance(np.eye(3))
    with pytest.raises(ValueError, match="finite 6x6"):
        check_covariance(np.full((6, 6), np.nan))


def test_a_docked_ugv_read_end_for_end_is_relabelled_by_the_mount(scene, caplog):
    """k1..k4 detected as k3, k4, k1, k2 (front taken for the rear): the same four pixels of
    the docked rectangle, so the gate takes the half-turned labelling, scores turned with it."""
    step = CalibrationStep(frames=2, gate_px=10.0, bias_px=1.0, min_corners=3)
    px = expected_docked_corners(scene)
    turned = px[[2, 3, 0, 1]] + 1.0
    seen = np.array([True, True, True, False])    # k4 not found: in truth k2 is missing
    scores = np.array([0.9, 0.8, 0.7, np.nan])
    with caplog.at_level(logging.INFO, logger="recovery.loop.calibration_step"):
        assert step.offer(turned, seen, scene, scores) is None
    assert step.half_turns == 1 and "read end for end" in caplog.text
    frames = step.offer(px, ALL, scene)
    assert frames.shape == (2, 4, 2)
    np.testing.assert_allclose(frames[0, [0, 2, 3]], px[[0, 2, 3]] + 1.0)
    assert np.all(np.isnan(frames[0, 1]))          # the corner not found, in its true slot
    np.testing.assert_array_equal(step._scores[0], [0.7, np.nan, 0.9, 0.8])
    assert step.half_turns == 1                    # the second was read right: kept as given


def test_a_detection_that_fits_neither_labelling_is_not_used(scene):
    step = CalibrationStep(frames=1, gate_px=10.0, bias_px=1.0)
    px = expected_docked_corners(scene)
    assert step.offer(px[[2, 3, 0, 1]] + 30.0, ALL, scene) is None   # turned, and off
    mirrored = px[[1, 0, 3, 2]]                    # port and starboard swapped: no symmetry
    assert step.offer(mirrored, ALL, scene) is None
    assert step.half_turns == 0


def test_with_a_gate_wider_than_the_quad_the_nearer_labelling_is_taken(scene):
    """A gate above half the docked quad's diagonal lets both labellings pass: the one whose
    corners lie nearer the docked ones on average is taken, so an end-for-end reading is still
    turned (and a right one kept)."""
    px = expected_docked_corners(scene)
    half_diagonal = np.linalg.norm(px[0] - px[2]) / 2
    step = CalibrationStep(frames=2, gate_px=2.5 * half_diagonal, bias_px=1.0)
    step.offer(px[[2, 3, 0, 1]] + 2.0, ALL, scene)
    frames = step.offer(px - 2.0, ALL, scene)
    np.testing.assert_allclose(frames[0], px + 2.0)
    np.testing.assert_allclose(frames[1], px - 2.0)
    assert step.half_turns == 1


def test_a_detection_with_too_few_corners_is_never_relabelled(scene, caplog):
    step = CalibrationStep(frames=1, gate_px=10.0, bias_px=1.0, min_corners=3)
    px = expected_docked_corners(scene)
    two = np.array([True, True, False, False])
    with caplog.at_level(logging.INFO, logger="recovery.loop.calibration_step"):
        assert step.offer(px[[2, 3, 0, 1]], two, scene) is None
    assert step.half_turns == 0 and "read end for end" not in caplog.text
