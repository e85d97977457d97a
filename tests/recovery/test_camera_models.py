"""One camera model (OpenCV's, 4/5/8/12/14 coefficients, and fisheye) from the config to the
trackers: CameraModel, CornerCamera and PnP agree, and config --check accepts every length."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from estimators.camera import CameraModel
from recovery.config import ConfigError, load_config, replace
from recovery.geometry import Scene
from recovery.pose import solve_ground, solve_lm

DISTS = {
    "pinhole4": ((-0.06, 0.015, 0.002, -0.001), "pinhole"),
    "pinhole5": ((-0.05, 0.01, 0.0, 0.0, 0.0), "pinhole"),
    "pinhole8": ((-0.08, 0.02, 0.004, -0.003, 0.006, 0.01, -0.004, 0.002), "pinhole"),
    "pinhole12": ((-0.08, 0.02, 0.004, -0.003, 0.006, 0.01, -0.004, 0.002, 0.003, -0.001, 0.002,
                   0.0005), "pinhole"),
    "pinhole14": ((-0.08, 0.02, 0.004, -0.003, 0.006, 0.01, -0.004, 0.002, 0.003, -0.001, 0.002,
                   0.0005, 0.01, -0.02), "pinhole"),
    "fisheye": ((-0.02, 0.004, -0.001, 0.0002), "fisheye"),
}


def _config(dist, model):
    config = load_config()
    return replace(config, camera=dataclasses.replace(config.camera, distortion=tuple(dist),
                                                      model=model))


@pytest.mark.parametrize("name", list(DISTS))
def test_camera_model_round_trip_and_tracker_agree(name):
    config = _config(*DISTS[name])
    scene = Scene.from_config(config)
    cam = scene.camera
    assert cam.model == DISTS[name][1] and len(cam.distortion) == len(DISTS[name][0])
    pts = np.array([[0.3, -0.2, 2.0], [-0.8, 0.4, 3.0], [0.0, 0.0, 1.0], [1.0, 0.5, 2.5]])
    px, front = cam.project(pts)
    assert front.all()
    rays = cam.unproject(px)
    np.testing.assert_allclose(rays[:, :2], pts[:, :2] / pts[:, 2:], atol=1e-7)
    # the trackers' camera projects exactly like the system's
    corner_cam = scene.corner_camera
    for pose in ((0.3, 2.5, 0.7), (-0.5, 4.0, 2.0)):
        want, _ = scene.project_corners(scene.ugv_pose(*pose))
        got, _, _ = corner_cam.project(*pose)
        np.testing.assert_allclose(got, want, atol=1e-6)
    # PnP (6-DoF LM and the ground-plane solve) recovers the pose through the same model
    T = scene.ugv_pose(0.2, 3.0, 0.5)
    corners, _ = scene.project_corners(T)
    lm = solve_lm(corners, scene)
    ground = solve_ground(corners, None, scene)
    assert lm.ok and ground.ok
    np.testing.assert_allclose(lm.T_world_ugv[:3, 3], T[:3, 3], atol=1e-4)
    np.testing.assert_allclose(ground.T_world_ugv[:3, 3], T[:3, 3], atol=1e-6)


def test_config_accepts_opencv_lengths_and_refuses_others(tmp_path):
    import tomllib

    import tomli_w

    from recovery.cli import main
    from recovery.config import default_config_path
    data = tomllib.loads(default_config_path().read_text())
    for n in (4, 5, 8, 12, 14):
        data["camera"]["distortion"] = [0.0] * n
        path = tmp_path / f"c{n}.toml"
        path.write_text(tomli_w.dumps(data))
        assert main(["config", "--check", str(path)]) == 0, n
    for n, model in ((6, "pinhole"), (5, "fisheye"), (4, "spherical")):
        data["camera"]["distortion"] = [0.0] * n
        data["camera"]["model"] = model
        path = tmp_path / "bad.toml"
        path.write_text(tomli_w.dumps(data))
        with pytest.raises(ConfigError, match="camera"):
            load_config(path)


def test_optional_keys_may_be_left_out(tmp_path):
    import tomllib

    import tomli_w

    from recovery.config import default_config_path

    data = tomllib.loads(default_config_path().read_text())
    del data["camera"]["model"], data["detector"]["providers"], data["detector"]["sha256"]
    path = tmp_path / "old.toml"
    path.write_text(tomli_w.dumps(data))
    config = load_config(path)
    assert config.camera.model == "pinhole" and config.detector.providers == ()
    del data["camera"]["fx"]
    path.write_text(tomli_w.dumps(data))
    with pytest.raises(ConfigError, match="camera.fx: missing"):
        load_config(path)


def test_scaled_intrinsics_follow_the_pixel_centre_convention():
    cam = CameraModel(K=np.array([[1440.0, 0, 959.5], [0, 1440.0, 539.5], [0, 0, 1]]),
                      distortion=np.zeros(5), width=1920, height=1080)
    small = cam.scaled(640, 360)
    np.testing.assert_allclose(small.K, [[480.0, 0, 319.5], [0, 480.0, 179.5], [0, 0, 1]])
    # a point's pixel at 1920 maps to its pixel at 640 by u' = (u + 0.5) / 3 - 0.5
    p = np.array([[0.2, -0.1, 2.0]])
    big_px, _ = cam.project(p)
    small_px, _ = small.project(p)
    np.testing.assert_allclose(small_px, (big_px + 0.5) / 3 - 0.5, atol=1e-9)


def test_camera_model_refuses_bad_lengths():
    with pytest.raises(ValueError, match="4, 5, 8, 12 or 14"):
        CameraModel(K=np.eye(3), distortion=np.zeros(6), width=10, height=10)
    with pytest.raises(ValueError, match="fisheye"):
        CameraModel(K=np.eye(3), distortion=np.zeros(5), width=10, height=10, model="fisheye")


@pytest.mark.parametrize("name", ["pinhole8", "pinhole14", "fisheye"])
def test_closed_loop_docks_with_the_camera_model(name):
    """Issue 15's bar: a camera with 8 (or 14, or fisheye) coefficients runs the whole loop
    (perception through the camera model, CALIBRATE, the trackers' CornerCamera, MPC, CAN) to
    DOCKED; before, the 8-coefficient config raised "expected shape (5,)" after CALIBRATE."""
    import math

    from hil.scenario import Scenario, ScenarioParams

    config = _config(*DISTS[name])
    params = ScenarioParams(seed=1, perception="synthetic", start=(1.0, 4.0, math.radians(150)),
                            max_time_s=45.0)
    result = Scenario(config, params).run()
    assert result.docked, result.summary()
    assert abs(result.lateral_err_cm) <= 3.0 and abs(result.yaw_err_deg) <= 2.0
