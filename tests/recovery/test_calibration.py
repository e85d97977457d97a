"""CALIBRATE: camera-to-world from the UGV on the frame."""

import numpy as np
import pytest

from recovery.calibration import Calibration, CalibrationError, calibrate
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


def test_save_and_load(tmp_path, scene):
    px, _ = scene.project_corners(np.eye(4))
    cal = calibrate(px[None], scene)
    cal.save(tmp_path / "cal.json")
    back = Calibration.load(tmp_path / "cal.json")
    np.testing.assert_allclose(back.T_world_cam, cal.T_world_cam)
    (tmp_path / "bad.json").write_text('{"T_world_cam": [[1, 0], [0, 1]], "reproj_px": 0, '
                                       '"n_frames": 1}')
    with pytest.raises(CalibrationError, match="4x4"):
        Calibration.load(tmp_path / "bad.json")
    with pytest.raises(CalibrationError, match="not a calibration file"):
        Calibration.load(tmp_path / "missing.json")


def test_no_usable_frame(scene):
    with pytest.raises(CalibrationError, match="all 4 corners"):
        calibrate(np.full((3, 4, 2), np.nan), scene)
    with pytest.raises(CalibrationError, match="shape"):
        calibrate(np.zeros((4, 2)), scene)
