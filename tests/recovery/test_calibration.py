"""CALIBRATE: camera-to-world from the UGV on the frame."""

import json

import numpy as np
import pytest

from recovery.calibration import (
    Calibration,
    CalibrationError,
    MountToleranceError,
    calibrate,
    check_against_mount,
    mount_offset,
)
from recovery.config import load_config
from recovery.geometry import Scene, euler_zxy_to_matrix, invert_transform, make_transform


@pytest.fixture(scope="module")
def scene():
    return Scene.from_config(load_config())


def test_calibration_recovers_the_true_camera(scene):
    # The real camera differs from the configured mount by a few cm and a degree.
    T_world_cam_true = invert_transform(scene.T_cam_world) @ make_transform(
        euler_zxy_to_matrix(0.01, -0.015, 0.008), (0.03, -0.02, 0.02))
    true_scene = Scene(scene.corners_ugv, scene.camera, invert_transform(T_world_cam_true),
                       scene.ugv, scene.frame)
    px, _ = true_scene.project_corners(np.eye(4))
    rng = np.random.default_rng(0)
    frames = px + rng.normal(0, 1.0, (60, 4, 2))
    frames[3, 2] = np.nan  # an incomplete frame is skipped
    cal = calibrate(frames, scene)
    assert cal.n_frames == 59
    assert np.linalg.norm(cal.T_world_cam[:3, 3] - T_world_cam_true[:3, 3]) < 0.02
    # What matters downstream: the docked UGV reprojects where it was seen.
    cal_scene = Scene(scene.corners_ugv, scene.camera, invert_transform(cal.T_world_cam),
                      scene.ugv, scene.frame)
    np.testing.assert_allclose(cal_scene.project_corners(np.eye(4))[0], px, atol=0.5)


def _true_scene(scene):
    """The real camera: the configured mount off by a few cm and a degree."""
    T_world_cam_true = invert_transform(scene.T_cam_world) @ make_transform(
        euler_zxy_to_matrix(0.01, -0.015, 0.008), (0.03, -0.02, 0.02))
    return T_world_cam_true, Scene(scene.corners_ugv, scene.camera,
                                   invert_transform(T_world_cam_true), scene.ugv, scene.frame)


@pytest.mark.parametrize("hidden", [0, 1, 2, 3])
def test_three_corners_calibrate_when_one_stays_hidden(scene, hidden):
    T_world_cam_true, true_scene = _true_scene(scene)
    px, _ = true_scene.project_corners(np.eye(4))
    exact = np.repeat(px[None], 3, axis=0)
    exact[:, hidden] = np.nan                       # that corner is never seen
    with pytest.raises(CalibrationError, match="all 4 corners"):
        calibrate(exact, scene)                     # the default needs all 4
    cal = calibrate(exact, scene, min_corners=3)
    assert cal.n_frames == 3 and cal.n_corners == 3 and cal.reproj_px < 1e-3
    np.testing.assert_allclose(cal.T_world_cam, T_world_cam_true, atol=1e-5)
    # with pixel noise it stays near the truth, and the hidden corner reprojects nearby
    rng = np.random.default_rng(hidden)
    noisy = px + rng.normal(0, 1.0, (60, 4, 2))
    noisy[:, hidden] = np.nan
    cal = calibrate(noisy, scene, min_corners=3)
    assert np.linalg.norm(cal.T_world_cam[:3, 3] - T_world_cam_true[:3, 3]) < 0.03
    cal_scene = Scene(scene.corners_ugv, scene.camera, invert_transform(cal.T_world_cam),
                      scene.ugv, scene.frame)
    np.testing.assert_allclose(cal_scene.project_corners(np.eye(4))[0], px, atol=2.0)


def test_frames_with_three_and_four_corners_average_per_corner(scene):
    T_world_cam_true, true_scene = _true_scene(scene)
    px, _ = true_scene.project_corners(np.eye(4))
    frames = np.repeat(px[None], 4, axis=0)
    frames[0, 1] = frames[2, 3] = np.nan            # each frame misses at most one corner
    frames[3, :2] = np.nan                          # two missing: not a calibration frame
    cal = calibrate(frames, scene, min_corners=3)
    assert cal.n_frames == 3
    np.testing.assert_allclose(cal.T_world_cam, T_world_cam_true, atol=1e-5)


def test_save_and_load(tmp_path, scene):
    px, _ = scene.project_corners(np.eye(4))
    cal = calibrate(px[None], scene)
    cal.save(tmp_path / "cal.json")
    back = Calibration.load(tmp_path / "cal.json")
    np.testing.assert_allclose(back.T_world_cam, cal.T_world_cam)
    assert back.n_corners == cal.n_corners == 4
    three = Calibration(cal.T_world_cam, 0.0, 5, n_corners=3)
    three.save(tmp_path / "three.json")
    assert Calibration.load(tmp_path / "three.json").n_corners == 3
    older = json.loads((tmp_path / "cal.json").read_text())
    del older["n_corners"]                      # a file written before n_corners: 4 corners
    (tmp_path / "older.json").write_text(json.dumps(older))
    assert Calibration.load(tmp_path / "older.json").n_corners == 4
    (tmp_path / "bad.json").write_text('{"T_world_cam": [[1, 0], [0, 1]], "reproj_px": 0, '
                                       '"n_frames": 1}')
    with pytest.raises(CalibrationError, match="4x4"):
        Calibration.load(tmp_path / "bad.json")
    with pytest.raises(CalibrationError, match="not a calibration file"):
        Calibration.load(tmp_path / "missing.json")


def test_no_usable_frame(scene):
    with pytest.raises(CalibrationError, match="all 4 corners"):
        calibrate(np.full((3, 4, 2), np.nan), scene)
    two = np.repeat(scene.project_corners(np.eye(4))[0][None], 2, axis=0)
    two[:, :2] = np.nan
    with pytest.raises(CalibrationError, match="at least 3 corners"):
        calibrate(two, scene, min_corners=3)
    with pytest.raises(CalibrationError, match="3 or 4"):
        calibrate(two, scene, min_corners=2)
    with pytest.raises(CalibrationError, match="shape"):
        calibrate(np.zeros((4, 2)), scene)


def _biased_k4(scene, offset=(8.3, 11.3)):
    """10 frames of the true camera's view with k4 biased by ``offset`` px (as the network's peak
    slid along an edge, sweep run 21) and the corners' heatmap scores (k4 the least sure)."""
    T_world_cam_true, true_scene = _true_scene(scene)
    px, _ = true_scene.project_corners(np.eye(4))
    rng = np.random.default_rng(21)
    frames = px + rng.normal(0, 0.2, (10, 4, 2))
    frames[:, 3] += offset
    scores = np.tile([1.0, 0.86, 0.93, 0.56], (10, 1))
    return T_world_cam_true, frames, scores


def test_four_corners_that_do_not_fit_leave_the_least_sure_one_out(scene, caplog):
    T_world_cam_true, frames, scores = _biased_k4(scene)
    plain = calibrate(frames, scene, min_corners=3)              # no check: the old result
    assert plain.n_corners == 4 and plain.reproj_px > 3.0
    with caplog.at_level("WARNING", logger="recovery.calibration"):
        cal = calibrate(frames, scene, min_corners=3, scores=scores, max_residual_px=3.0)
    assert cal.n_corners == 3 and cal.left_out == 3 and cal.reproj_px < 0.5
    assert "k4 (mean score 0.56, the lowest) left out" in caplog.text
    err = np.linalg.norm(cal.T_world_cam[:3, 3] - T_world_cam_true[:3, 3])
    plain_err = np.linalg.norm(plain.T_world_cam[:3, 3] - T_world_cam_true[:3, 3])
    assert err < 0.03 and err < plain_err / 3


@pytest.mark.parametrize("kwargs, why", [({"min_corners": 4}, "4 corners required"),
                                         ({"min_corners": 3, "scores": None}, "no corner scores")])
def test_a_bad_fit_is_kept_with_a_warning_when_no_corner_may_go(scene, caplog, kwargs, why):
    _, frames, scores = _biased_k4(scene)
    kw = {"scores": scores, **kwargs}
    with caplog.at_level("WARNING", logger="recovery.calibration"):
        cal = calibrate(frames, scene, max_residual_px=3.0, **kw)
    assert cal.n_corners == 4 and cal.reproj_px > 3.0 and why in caplog.text


def test_corners_that_fit_keep_all_four(scene):
    _, frames, scores = _biased_k4(scene, offset=(1.0, 1.0))    # within the detector's noise
    cal = calibrate(frames, scene, min_corners=3, scores=scores, max_residual_px=3.0)
    assert cal.n_corners == 4 and 0 < cal.reproj_px < 3.0


def test_residual_check_arguments_are_checked(scene):
    _, frames, scores = _biased_k4(scene)
    with pytest.raises(CalibrationError, match="max_residual_px"):
        calibrate(frames, scene, max_residual_px=-1.0)
    with pytest.raises(CalibrationError, match="scores must have shape"):
        calibrate(frames, scene, scores=scores[:, :3], max_residual_px=3.0)


def test_a_left_out_corner_is_saved_and_loaded(tmp_path, scene):
    _, frames, scores = _biased_k4(scene)
    cal = calibrate(frames, scene, min_corners=3, scores=scores, max_residual_px=3.0)
    cal.save(tmp_path / "cal.json")
    assert Calibration.load(tmp_path / "cal.json").left_out == 3
    data = json.loads((tmp_path / "cal.json").read_text())
    data["left_out"] = 7
    (tmp_path / "bad.json").write_text(json.dumps(data))
    with pytest.raises(CalibrationError, match="left_out must be a corner 0..3"):
        Calibration.load(tmp_path / "bad.json")


def test_mount_offset_is_the_centres_distance_and_the_turn_angle():
    a = make_transform(euler_zxy_to_matrix(0.3, -0.2, 0.1), (1.0, -2.0, 1.4))
    turned = a @ make_transform(euler_zxy_to_matrix(np.radians(4.0), 0.0, 0.0), (0.0, 0.0, 0.0))
    shifted = make_transform(a[:3, :3], a[:3, 3] + (0.3, 0.0, -0.4))
    np.testing.assert_allclose(mount_offset(a, a), (0.0, 0.0), atol=1e-9)
    np.testing.assert_allclose(mount_offset(turned, a), (0.0, 4.0), atol=1e-9)
    np.testing.assert_allclose(mount_offset(a, shifted), (0.5, 0.0), atol=1e-9)
    tiny = a @ make_transform(euler_zxy_to_matrix(0.0, 1e-7, 0.0), (0.0, 0.0, 0.0))
    assert mount_offset(tiny, a)[1] == pytest.approx(np.degrees(1e-7), rel=1e-6)
    flipped = a @ make_transform(euler_zxy_to_matrix(np.pi - 1e-7, 0.0, 0.0), (0.0, 0.0, 0.0))
    assert mount_offset(flipped, a)[1] == pytest.approx(180.0, abs=1e-4)


def _calibration_at(scene, shift_along_axis_m: float) -> Calibration:
    """The calibration of exact corners seen from the mount moved along its optical axis."""
    T_mount = invert_transform(scene.T_cam_world)
    moved = scene.with_camera(T_mount @ make_transform(np.eye(3), (0.0, 0.0, shift_along_axis_m)))
    px, _ = moved.project_corners(np.eye(4))
    return calibrate(np.repeat(px[None], 3, axis=0), scene)


def test_a_calibration_far_from_the_mount_is_refused_naming_the_offset(scene):
    near, far = _calibration_at(scene, 0.1), _calibration_at(scene, -0.4)
    check_against_mount(near, scene, max_shift_m=0.25, max_turn_deg=5.0)   # within: no error
    with pytest.raises(CalibrationError, match=r"0\.40 m and 0\.0 deg from the configured "
                                               r"\[mount\] \(limits 0\.25 m, 5 deg"):
        check_against_mount(far, scene, max_shift_m=0.25, max_turn_deg=5.0)
    check_against_mount(far, scene, max_shift_m=0.0, max_turn_deg=5.0)     # 0: not checked
    turned = Calibration(invert_transform(scene.T_cam_world) @ make_transform(
        euler_zxy_to_matrix(0.0, np.radians(6.0), 0.0), (0.0, 0.0, 0.0)), 0.5, 10)
    with pytest.raises(CalibrationError, match=r"6\.0 deg"):
        check_against_mount(turned, scene, max_shift_m=0.25, max_turn_deg=5.0)
    for bad in (-0.1, float("nan")):
        with pytest.raises(CalibrationError, match="max_shift_m must be finite"):
            check_against_mount(near, scene, max_shift_m=bad, max_turn_deg=5.0)
    with pytest.raises(MountToleranceError, match="limits 0.25 m, no deg limit"):
        check_against_mount(far, scene, max_shift_m=0.25, max_turn_deg=0.0)


def test_a_pose_without_a_finite_offset_is_refused(scene):
    broken = Calibration(np.full((4, 4), np.nan), 0.0, 10)
    with pytest.raises(MountToleranceError):
        check_against_mount(broken, scene, max_shift_m=0.3, max_turn_deg=0.0)
    with pytest.raises(MountToleranceError):
        check_against_mount(broken, scene, max_shift_m=0.0, max_turn_deg=8.0)


def test_the_fit_checks_warning_can_be_kept_to_debug_level(scene, caplog):
    _, frames, scores = _biased_k4(scene)
    with caplog.at_level("DEBUG", logger="recovery.calibration"):
        cal = calibrate(frames, scene, min_corners=3, scores=scores, max_residual_px=3.0,
                        warn=False)
    assert cal.left_out == 3
    assert [r.levelname for r in caplog.records if "left out" in r.getMessage()] == ["DEBUG"]
