"""CALIBRATE inside RecoverySystem: the region it searches, and its gate."""

import logging

import numpy as np
import pytest

from hil.render import SimulatedCamera
from recovery.config import load_config
from recovery.geometry import Scene
from recovery.keypoints.types import UgvDetection
from recovery.supervisor import State
from recovery.system import RecoverySystem


def _detection(px: np.ndarray) -> UgvDetection:
    return UgvDetection(corners=px, present=np.ones(4, bool), inferred=np.zeros(4, bool),
                        scores=np.ones(4), score=1.0)


def test_calibration_keeps_only_detections_where_the_mount_puts_the_docked_ugv(caplog):
    config = load_config()
    system = RecoverySystem(config, calibration_frames=3, calibration_gate_px=40.0)
    expected = system.expected_docked_corners()
    scene = Scene.from_config(config)
    np.testing.assert_allclose(expected, scene.project_corners(np.eye(4))[0])
    far = expected + np.array([[60.0, 0.0], [0, 0], [0, 0], [0, 0]])   # one corner 60 px off
    with caplog.at_level(logging.WARNING, logger="recovery.system"):
        for i in range(5):
            assert system.observe(_detection(far), 0.1 * i)[0] == "calibrating"
    assert system.calibration is None
    warned = [r for r in caplog.records if "configured [mount]" in r.getMessage()]
    assert len(warned) == 1 and "60 px" in warned[0].getMessage()   # once, naming the gap
    for i in range(3):
        system.observe(_detection(expected + 2.0), 0.5 + 0.1 * i)
    assert system.calibration is not None and system.calibration.n_frames == 3


def test_calibrate_completes_with_one_corner_hidden_and_ignores_an_inferred_one():
    """k4 is never found (the network inferred it, 30 px off): 3 found corners calibrate, the
    inferred pixel is not used; with calibration_min_corners = 4 CALIBRATE waits."""
    config = load_config()
    expected = RecoverySystem(config).expected_docked_corners()
    inferred_far = expected.copy()
    inferred_far[3] += 30.0
    det = UgvDetection(corners=inferred_far, present=np.ones(4, bool),
                       inferred=np.array([False, False, False, True]), scores=np.ones(4),
                       score=0.8)
    waiting = RecoverySystem(config, calibration_frames=3, calibration_min_corners=4)
    system = RecoverySystem(config, calibration_frames=3)        # the shipped 3
    for i in range(3):
        waiting.observe(det, 0.1 * i)
        system.observe(det, 0.1 * i)
    assert waiting.calibration is None
    assert system.calibration is not None and system.calibration.n_frames == 3
    # the mount's own pixels of the 3 found corners give the mount back exactly
    np.testing.assert_allclose(system.calibration.T_world_cam,
                               np.linalg.inv(Scene.from_config(config).T_cam_world), atol=1e-6)
    assert np.all(np.isfinite(system.calibration_cov))


def test_calibrate_searches_where_the_mount_puts_the_docked_ugv():
    config = load_config()
    scene = Scene.from_config(config)
    system = RecoverySystem(config)
    camera = SimulatedCamera(scene, seed=3)
    step = system.step(camera.capture(np.eye(4)).image, 0.0)
    assert step.state is State.CALIBRATE
    x0, y0, x1, y1 = step.roi                     # a crop, not the whole 640 x 360 image
    assert (x1 - x0) * (y1 - y0) < 0.6 * 640 * 360
    expected = system.expected_docked_corners()
    assert np.all((expected >= [x0, y0]) & (expected <= [x1, y1]))
    assert step.detection is not None and step.detection.visible_mask().all()


def test_a_malformed_frame_is_a_clear_error_in_every_state():
    from recovery.keypoints.preprocess import ImageError

    system = RecoverySystem(load_config())
    for bad in (None, np.zeros(5, np.uint8), np.zeros((360, 640), np.float32) * np.nan):
        with pytest.raises(ImageError):
            system.step(bad, 0.0)


def test_an_under_exposed_camera_is_named_while_calibrate_waits(caplog):
    """The sweep's darkest scene (run 35 of ``sweep --perception rendered --n 40``: exposure
    0.37 under contrast 1.25, frames of mean grey level 4): the shipped network finds too few
    corners to calibrate, and CALIBRATE's report names the exposure."""
    from recovery.loop.calibration_step import REPORT_EVERY_FRAMES

    config = load_config()
    scene = Scene.from_config(config)
    camera = SimulatedCamera(scene, seed=1117118221, kind="grass")
    system = RecoverySystem(config)
    with caplog.at_level(logging.WARNING, logger="recovery.loop.calibration_step"):
        for i in range(REPORT_EVERY_FRAMES):
            system.perceive(camera.capture(np.eye(4)).image, 0.1 * i)
    assert system.calibration is None
    assert "under-exposed" in caplog.text and "brightness 4/255" in caplog.text


def test_calibrate_leaves_out_a_biased_corner_the_network_was_least_sure_of():
    """The shipped check (calibration_max_residual_px = 3): detections whose k4 lies 14 px off
    with the lowest score give a 3-corner calibration at the mount, not a 4-corner one 5 px off."""
    config = load_config()
    expected = RecoverySystem(config).expected_docked_corners()
    biased = expected.copy()
    biased[3] += (8.3, 11.3)
    det = UgvDetection(corners=biased, present=np.ones(4, bool), inferred=np.zeros(4, bool),
                       scores=np.array([1.0, 0.86, 0.93, 0.56]), score=0.8)
    system = RecoverySystem(config, calibration_frames=3)
    unchecked = RecoverySystem(config, calibration_frames=3, calibration_max_residual_px=0.0)
    for i in range(3):
        system.observe(det, 0.1 * i)
        unchecked.observe(det, 0.1 * i)
    assert unchecked.calibration.n_corners == 4 and unchecked.calibration.reproj_px > 3.0
    assert system.calibration.n_corners == 3 and system.calibration.left_out == 3
    np.testing.assert_allclose(system.calibration.T_world_cam,
                               np.linalg.inv(Scene.from_config(config).T_cam_world), atol=1e-6)
    # its covariance is that of the 3 corners used: larger than the 4-corner one
    assert np.trace(system.calibration_cov) > np.trace(unchecked.calibration_cov)


def _seen_from(scene: Scene, T_world_cam: np.ndarray) -> UgvDetection:
    """Exact corners of the docked UGV seen from a camera at ``T_world_cam``."""
    return _detection(scene.with_camera(T_world_cam).project_corners(np.eye(4))[0])


def test_a_calibration_far_from_the_mount_is_refused_and_calibrate_starts_over(caplog):
    """A camera 0.4 m behind its configured mount along the optical axis (its corners stay
    within the 40 px gate): the calibration is refused with a warning naming the offset, the
    vehicle stays in CALIBRATE, the frames are collected anew; with the check off it calibrates
    there."""
    from recovery.geometry import invert_transform, make_transform

    config = load_config()
    scene = Scene.from_config(config)
    moved = invert_transform(scene.T_cam_world) @ make_transform(np.eye(3), (0.0, 0.0, -0.4))
    det = _seen_from(scene, moved)
    system = RecoverySystem(config, calibration_frames=3)
    unchecked = RecoverySystem(config, calibration_frames=3, calibration_max_mount_shift_m=0.0)
    with caplog.at_level(logging.WARNING, logger="recovery.loop.calibration_step"):
        for i in range(7):
            assert system.observe(det, 0.1 * i)[0] == "calibrating"
            unchecked.observe(det, 0.1 * i)
    assert system.calibration is None and system.calibration_step.refused == 2
    refused = [r.getMessage() for r in caplog.records if "calibration refused" in r.getMessage()]
    assert len(refused) == 1 and "0.40 m" in refused[0]          # warned once, naming it
    from recovery.loop.calibration_step import REPORT_EVERY_FRAMES

    with caplog.at_level(logging.WARNING, logger="recovery.loop.calibration_step"):
        for i in range(2 * REPORT_EVERY_FRAMES):     # 1 in 3 completes a (refused) set
            system.observe(det, 0.7 + 0.001 * i)
    assert "calibration(s) refused, the last: calibration refused" in caplog.text
    state, command, _, _ = system.control(1.0)
    assert state is State.CALIBRATE and command.status == "stop"
    np.testing.assert_allclose(unchecked.calibration.T_world_cam, moved, atol=1e-6)
    # a camera where the mount says calibrates with the check on
    at_mount = RecoverySystem(config, calibration_frames=3)
    for i in range(3):
        at_mount.observe(_seen_from(scene, invert_transform(scene.T_cam_world)), 0.1 * i)
    np.testing.assert_allclose(at_mount.calibration.T_world_cam,
                               invert_transform(scene.T_cam_world), atol=1e-6)


def test_a_saved_calibration_far_from_the_mount_is_refused_by_the_system():
    """A calibration file of a camera that has moved 0.4 m since (or a mount configured
    wrongly) is refused when the system is built with it, naming the check that refuses it;
    with the check off it is used."""
    from recovery.calibration import Calibration, CalibrationError
    from recovery.geometry import invert_transform, make_transform

    config = load_config()
    mount = invert_transform(Scene.from_config(config).T_cam_world)
    moved = Calibration(mount @ make_transform(np.eye(3), (0.4, 0.0, 0.0)), 0.5, 10)
    with pytest.raises(CalibrationError, match="0.40 m .* calibration_max_mount_shift_m"):
        RecoverySystem(config, calibration=moved)
    system = RecoverySystem(config, calibration=moved, calibration_max_mount_shift_m=0.0)
    assert system.calibration is moved and system.tracker is not None


def test_a_calibration_without_a_pose_is_refused_not_raised(caplog):
    """Corners that give PnP no pose (all four on one pixel) are refused like a far camera:
    a warning, the frames discarded, never an exception out of the frame loop."""
    from recovery.loop.calibration_step import CalibrationStep

    scene = Scene.from_config(load_config())
    step = CalibrationStep(2, 40.0, 0.5, min_corners=3, max_mount_shift_m=0.25)
    frames = np.full((2, 4, 2), 300.0)
    with caplog.at_level(logging.WARNING, logger="recovery.loop.calibration_step"):
        assert step.finish(frames, scene) is None
    assert step.refused == 1 and "calibration PnP" in caplog.text


def test_a_calibration_from_two_weak_biased_corners_is_refused():
    """What ``sweep --perception rendered --n 40 --seed 1`` run 3 met with session 7's network:
    the far corners k1 and k4 of the docked UGV weak (mean scores 0.36, 0.58) and both slid
    12 px down and inwards. The 4 corners fit badly, the fit check leaves k1 out, and the 3 left
    put the camera 0.32 m and 8.6 deg from its mount: refused, CALIBRATE waits; with the mount
    tolerance off the system would drive on that calibration."""
    config = load_config()
    expected = RecoverySystem(config).expected_docked_corners()
    biased = expected.copy()
    biased[0] += (12.0, 12.0)
    biased[3] += (-12.0, 12.0)
    det = UgvDetection(corners=biased, present=np.ones(4, bool), inferred=np.zeros(4, bool),
                       scores=np.array([0.36, 0.97, 0.98, 0.58]), score=0.7)
    system = RecoverySystem(config)
    unchecked = RecoverySystem(config, calibration_max_mount_shift_m=0.0,
                               calibration_max_mount_turn_deg=0.0)
    for i in range(config.supervisor.calibration_frames):
        system.observe(det, 0.1 * i)
        unchecked.observe(det, 0.1 * i)
    assert system.calibration is None and system.calibration_step.refused == 1
    assert unchecked.calibration is not None and unchecked.calibration.left_out == 0
