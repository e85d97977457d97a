"""The camera model and the corner camera: projection against OpenCV, analytic Jacobians against
finite differences."""

import math

import cv2
import numpy as np
import pytest

from estimators.camera import CameraModel, CornerCamera
from tests.estimators.fixtures import default_camera

FULL_DIST = (-0.08, 0.02, 0.004, -0.003, 0.006)


def _cv_project(cam: CornerCamera, x: float, y: float, yaw: float) -> np.ndarray:
    T = cam.T_world_ugv(x, y, yaw)
    pw = cam.corners_ugv @ T[:3, :3].T + T[:3, 3]
    pc = pw @ cam.T_cam_world[:3, :3].T + cam.T_cam_world[:3, 3]
    px, _ = cv2.projectPoints(pc, np.zeros(3), np.zeros(3), cam.camera.K, cam.camera.distortion)
    return px.reshape(-1, 2)


@pytest.mark.parametrize("dist", [(-0.05, 0.01, 0.0, 0.0, 0.0), FULL_DIST])
@pytest.mark.parametrize("pose", [(0.0, 0.0, 0.0), (0.3, 2.5, 0.7), (-1.0, 6.0, -2.5),
                                  (0.8, 1.0, math.pi)])
def test_projection_matches_opencv(dist, pose):
    cam = default_camera(dist)
    px, _, front = cam.project(*pose)
    assert front.all()
    np.testing.assert_allclose(px, _cv_project(cam, *pose), atol=1e-9)


@pytest.mark.parametrize("dist", [(-0.05, 0.01, 0.0, 0.0, 0.0), FULL_DIST])
@pytest.mark.parametrize("pose", [(0.3, 2.5, 0.7), (-1.0, 6.0, -2.5), (1.2, 1.5, 2.0)])
def test_jacobian_matches_finite_differences(dist, pose):
    cam = default_camera(dist)
    _, J, _ = cam.project(*pose)
    h = 1e-6
    for i in range(3):
        dp = np.zeros(3)
        dp[i] = h
        plus, _, _ = cam.project(*(np.array(pose) + dp))
        minus, _, _ = cam.project(*(np.array(pose) - dp))
        np.testing.assert_allclose(J[:, :, i], (plus - minus) / (2 * h), rtol=1e-5, atol=1e-4)


def test_distortion_jacobian_matches_finite_differences():
    cam = default_camera(FULL_DIST)
    ab = np.array([[0.3, -0.2], [-0.5, 0.4], [0.05, 0.01]])
    _, J = cam.camera.distort(ab)
    h = 1e-7
    for i in range(2):
        d = np.zeros(2)
        d[i] = h
        num = (cam.camera.distort(ab + d)[0] - cam.camera.distort(ab - d)[0]) / (2 * h)
        np.testing.assert_allclose(J[:, :, i], num, rtol=1e-6, atol=1e-8)


def test_scalar_path_agrees_with_vector_path():
    cam = default_camera(FULL_DIST)
    px, J, _ = cam.project(0.4, 3.0, -1.1)
    for j in range(4):
        u, v, Jj = cam.project_one(j, 0.4, 3.0, -1.1)
        np.testing.assert_allclose((u, v), px[j], atol=1e-9)
        np.testing.assert_allclose(np.reshape(Jj, (2, 3)), J[j], atol=1e-9)


def test_height_rule_on_and_off_the_frame():
    cam = default_camera()
    assert cam.centre_z(0.0, 0.0) == 0.0
    assert cam.centre_z(0.32, 0.44) == 0.0
    assert cam.centre_z(0.33, 0.0) == -0.05
    assert cam.centre_z(0.0, -0.46) == -0.05
    # 5 cm of height moves the corners by pixels near the camera: the rule matters
    on, _, _ = cam.project(0.0, 0.45, 0.0)
    off, _, _ = cam.project(0.0, 0.4501, 0.0)
    assert np.abs(on - off).max() > 5.0


def test_behind_camera_gives_nan_and_flag():
    cam = default_camera()
    px, J, front = cam.project(0.0, -3.0, 0.0)
    assert not front.any()
    assert np.isnan(px).all() and not J.any()
    assert cam.project_one(0, 0.0, -3.0, 0.0) is None


def test_undistort_round_trip():
    cam = default_camera(FULL_DIST)
    ab = np.array([[0.3, -0.2], [-0.4, 0.25]])
    d, _ = cam.camera.distort(ab)
    px = d @ cam.camera.K[:2, :2].T + cam.camera.K[:2, 2]
    np.testing.assert_allclose(cam.camera.unproject(px)[:, :2], ab, atol=1e-9)


def test_bad_camera_is_rejected():
    good = default_camera()
    K, d = good.camera.K, good.camera.distortion
    with pytest.raises(ValueError, match="distortion"):
        CameraModel(K, np.zeros(6), 640, 360)
    with pytest.raises(ValueError, match="distortion"):
        CameraModel(K, np.zeros(5), 640, 360, model="fisheye")
    with pytest.raises(ValueError, match="model"):
        CameraModel(K, np.zeros(5), 640, 360, model="orthographic")
    with pytest.raises(ValueError, match="K"):
        CameraModel(np.full((3, 3), np.nan), d, 640, 360)
    with pytest.raises(ValueError, match="size"):
        CameraModel(K, d, 0, 360)
    T = good.T_cam_world.copy()
    T[0, 0] = 2.0
    with pytest.raises(ValueError, match="rigid"):
        CornerCamera(good.camera, T, good.corners_ugv, 0.3, 0.4, 0.05)
    with pytest.raises(ValueError, match="frame_height"):
        CornerCamera(good.camera, good.T_cam_world, good.corners_ugv, 0.3, 0.4, -1.0)
    with pytest.raises(TypeError, match="CameraModel"):
        CornerCamera(K, good.T_cam_world, good.corners_ugv, 0.3, 0.4, 0.05)


# OpenCV's longer pinhole vectors (rational, thin prism, tilted sensor) and cv2.fisheye.
LONG_DISTS = {
    4: (-0.06, 0.015, 0.002, -0.001),
    8: (-0.08, 0.02, 0.004, -0.003, 0.006, 0.01, -0.004, 0.002),
    12: (-0.08, 0.02, 0.004, -0.003, 0.006, 0.01, -0.004, 0.002, 0.003, -0.001, 0.002, 0.0005),
    14: (-0.08, 0.02, 0.004, -0.003, 0.006, 0.01, -0.004, 0.002, 0.003, -0.001, 0.002, 0.0005,
         0.01, -0.02),
}
FISHEYE = (-0.02, 0.004, -0.001, 0.0002)


def _camera(dist, model="pinhole") -> CornerCamera:
    cam = default_camera()
    lens = CameraModel(cam.camera.K, np.array(dist), 640, 360, model=model)
    return CornerCamera(lens, cam.T_cam_world, cam.corners_ugv, cam.frame_half_width,
                        cam.frame_half_length, cam.frame_height)


def _cv_project_any(cam: CornerCamera, x: float, y: float, yaw: float) -> np.ndarray:
    T = cam.T_world_ugv(x, y, yaw)
    pw = cam.corners_ugv @ T[:3, :3].T + T[:3, 3]
    pc = pw @ cam.T_cam_world[:3, :3].T + cam.T_cam_world[:3, 3]
    if cam.camera.model == "fisheye":
        px, _ = cv2.fisheye.projectPoints(pc.reshape(-1, 1, 3), np.zeros(3), np.zeros(3),
                                          cam.camera.K, cam.camera.distortion)
    else:
        px, _ = cv2.projectPoints(pc, np.zeros(3), np.zeros(3), cam.camera.K, cam.camera.distortion)
    return px.reshape(-1, 2)


CASES = [(d, "pinhole") for d in LONG_DISTS.values()] + [(FISHEYE, "fisheye")]
IDS = [f"pinhole{n}" for n in LONG_DISTS] + ["fisheye"]


@pytest.mark.parametrize(("dist", "model"), CASES, ids=IDS)
@pytest.mark.parametrize("pose", [(0.3, 2.5, 0.7), (-1.0, 6.0, -2.5), (0.8, 1.0, math.pi)])
def test_every_opencv_model_projects_like_opencv(dist, model, pose):
    cam = _camera(dist, model)
    px, J, front = cam.project(*pose)
    assert front.all()
    np.testing.assert_allclose(px, _cv_project_any(cam, *pose), atol=1e-6)
    h = 1e-6
    for i in range(3):
        dp = np.zeros(3)
        dp[i] = h
        plus, _, _ = cam.project(*(np.array(pose) + dp))
        minus, _, _ = cam.project(*(np.array(pose) - dp))
        np.testing.assert_allclose(J[:, :, i], (plus - minus) / (2 * h), rtol=1e-5, atol=1e-4)
    for j in range(4):  # the scalar path agrees
        u, v, jac = cam.project_one(j, *pose)
        np.testing.assert_allclose((u, v), px[j], atol=1e-9)
        np.testing.assert_allclose(np.reshape(jac, (2, 3)), J[j], atol=1e-9)


@pytest.mark.parametrize(("dist", "model"), CASES, ids=IDS)
def test_every_model_distortion_jacobian_and_undistort(dist, model):
    cam = _camera(dist, model)
    ab = np.array([[0.3, -0.2], [-0.5, 0.4], [0.05, 0.01], [0.0, 0.0]])
    d, J = cam.camera.distort(ab)
    h = 1e-7
    for i in range(2):
        e = np.zeros(2)
        e[i] = h
        num = (cam.camera.distort(ab + e)[0] - cam.camera.distort(ab - e)[0]) / (2 * h)
        np.testing.assert_allclose(J[:, :, i], num, rtol=1e-6, atol=1e-7)
    px = d @ cam.camera.K[:2, :2].T + cam.camera.K[:2, 2]
    np.testing.assert_allclose(cam.camera.unproject(px)[:, :2], ab, atol=1e-9)
