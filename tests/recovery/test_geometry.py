"""Frames, rotations and the camera model."""

import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from estimators.angles import wrap_angle
from recovery.config import load_config
from recovery.geometry import (
    Scene,
    camera_model,
    camera_pose_from_mount,
    euler_zxy_to_matrix,
    invert_transform,
    make_transform,
    matrix_to_euler_zxy,
    rot_x,
    rot_y,
    rot_z,
    ugv_centre_z,
    ugv_corners,
    ugv_pose_in_world,
    world_from_initial_pose,
)

angles = st.floats(-math.pi, math.pi, allow_nan=False)
pitches = st.floats(-math.pi / 2 + 1e-3, math.pi / 2 - 1e-3, allow_nan=False)


@settings(max_examples=300, deadline=None)
@given(angles, pitches, angles)
def test_zxy_euler_round_trips(yaw, pitch, roll):
    R = euler_zxy_to_matrix(yaw, pitch, roll)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    y2, p2, r2 = matrix_to_euler_zxy(R)
    np.testing.assert_allclose(euler_zxy_to_matrix(y2, p2, r2), R, atol=1e-9)
    assert abs(wrap_angle(y2 - yaw)) < 1e-6 and abs(p2 - pitch) < 1e-6
    assert abs(wrap_angle(r2 - roll)) < 1e-6


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(-1, 1), min_size=4, max_size=4).filter(lambda q: np.linalg.norm(q) > 0.1))
@example([0.0, 1e-09, 1.0, 1.0])     # cos(pitch) 1.4e-9: just off gimbal lock (found by hypothesis)
def test_zxy_extraction_of_any_rotation(q):
    w, x, y, z = np.asarray(q) / np.linalg.norm(q)
    R = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                  [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                  [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
    np.testing.assert_allclose(euler_zxy_to_matrix(*matrix_to_euler_zxy(R)), R, atol=1e-7)


def test_product_order_is_z_x_y():
    np.testing.assert_allclose(euler_zxy_to_matrix(0.3, 0.2, 0.1),
                               rot_z(0.3) @ rot_x(0.2) @ rot_y(0.1))


def test_corner_model_in_the_papers_order():
    c = ugv_corners(load_config().ugv)
    np.testing.assert_allclose(c, [[-0.24, 0.36, 0.115], [-0.24, -0.36, 0.115],
                                   [0.24, -0.36, 0.115], [0.24, 0.36, 0.115]])


def test_paper_calibration_formulas_recover_world_poses():
    rng = np.random.default_rng(1)
    T_world_cam = make_transform(euler_zxy_to_matrix(*rng.uniform(-1, 1, 3)), rng.normal(size=3))
    T_cam_world = invert_transform(T_world_cam)
    # The initial pose: the UGV's frame is the world frame, so PnP returns T_cam_world.
    R0, T0 = T_cam_world[:3, :3], T_cam_world[:3, 3]
    np.testing.assert_allclose(world_from_initial_pose(R0, T0), T_world_cam, atol=1e-12)
    T_world_ugv = make_transform(rot_z(0.7), (1.0, 3.0, -0.05))
    T_cam_ugv = T_cam_world @ T_world_ugv
    np.testing.assert_allclose(
        ugv_pose_in_world(T_world_cam, T_cam_ugv[:3, :3], T_cam_ugv[:3, 3]), T_world_ugv,
        atol=1e-12)


def test_camera_looks_back_and_down_at_the_frame():
    c = load_config()
    T = camera_pose_from_mount(c.mount)
    axis = T[:3, 2]
    assert axis[1] > 0 and axis[2] < 0  # along +Y, pitched down
    assert math.degrees(math.asin(-axis[2])) == pytest.approx(c.mount.pitch_down_deg)
    scene = Scene.from_config(c)
    for y in (0.0, 8.0):  # the docked UGV and one 8 m out are in view
        px, front = scene.project_corners(scene.ugv_pose(0.0, y, 0.0))
        assert front.all() and scene.camera.in_image(px).all()


def test_project_unproject_round_trip_with_distortion():
    cam = camera_model(load_config().camera)
    rng = np.random.default_rng(2)
    pts = np.column_stack([rng.uniform(-2, 2, 50), rng.uniform(-1, 1, 50), rng.uniform(1, 10, 50)])
    px, front = cam.project(pts)
    assert front.all()
    rays = cam.unproject(px)
    np.testing.assert_allclose(rays[:, :2], pts[:, :2] / pts[:, 2:], atol=1e-7)


def test_points_behind_the_camera_get_no_pixels():
    cam = camera_model(load_config().camera)
    px, front = cam.project([[0.0, 0.0, -1.0], [0.0, 0.0, 2.0]])
    assert not front[0] and np.isnan(px[0]).all() and front[1]
    assert list(cam.in_image([[10, 10], [-1, 10], [639, 359], [640, 0]])) == [True, False, True,
                                                                               False]


def test_height_on_and_off_the_frame():
    frame = load_config().frame
    assert ugv_centre_z(0.0, 0.2, frame) == 0.0
    assert ugv_centre_z(0.0, 1.0, frame) == -0.05
    np.testing.assert_allclose(ugv_centre_z(np.array([0.0, 0.4]), np.array([0.0, 0.0]), frame),
                               [0.0, -0.05])
