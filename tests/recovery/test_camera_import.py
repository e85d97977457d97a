"""`ugv-recovery camera import`: OpenCV calibration YAML/XML (cv2.FileStorage) and ROS CameraInfo
YAML (plumb_bob, rational_polynomial, equidistant), scaled to the working size; files written
by the tests."""

from __future__ import annotations

import json
import tomllib

import cv2
import numpy as np
import pytest

from recovery.camera_import import CameraImportError, read_camera_file
from recovery.cli import main
from recovery.config import config_from_dict, default_config_path

K_1920 = np.array([[1400.0, 0.0, 961.5], [0.0, 1402.0, 538.25], [0.0, 0.0, 1.0]])
D8 = np.array([-0.21, 0.05, 0.001, -0.0007, -0.004, 0.02, -0.01, 0.003])


def _expected(K, s):
    return (K[0, 0] * s, K[1, 1] * s, (K[0, 2] + 0.5) * s - 0.5, (K[1, 2] + 0.5) * s - 0.5)


def _block(capsys):
    return tomllib.loads(capsys.readouterr().out)["camera"]


def _check_block(cam, K, dist, model, s=1 / 3, native=(1920, 1080)):
    fx, fy, cx, cy = _expected(K, s)
    assert (cam["native_width"], cam["native_height"]) == native
    assert (cam["width"], cam["height"]) == (640, 360)
    assert cam["fx"] == pytest.approx(fx) and cam["fy"] == pytest.approx(fy)
    assert cam["cx"] == pytest.approx(cx) and cam["cy"] == pytest.approx(cy)
    assert cam["distortion"] == pytest.approx(list(dist))
    assert cam["model"] == model
    # the block drops into the shipped configuration as its [camera] section
    base = tomllib.loads(default_config_path().read_text())
    config = config_from_dict({**base, "camera": cam})
    assert config.camera.model == model


@pytest.mark.parametrize("ext", ["yml", "xml"])
def test_opencv_filestorage_file(tmp_path, capsys, ext):
    path = tmp_path / f"calib.{ext}"
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.write("calibration_time", "2026-12-16")
    fs.write("image_width", 1920)
    fs.write("image_height", 1080)
    fs.write("camera_matrix", K_1920)
    fs.write("distortion_coefficients", D8.reshape(1, -1))
    fs.write("avg_reprojection_error", 0.31)
    fs.release()
    assert main(["camera", "import", str(path)]) == 0
    _check_block(_block(capsys), K_1920, D8, "pinhole")


def test_opencv_fisheye_xml_with_image_size_and_model_flag(tmp_path, capsys):
    path = tmp_path / "fisheye.xml"
    D4 = np.array([0.01, -0.02, 0.003, -0.0004])
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.write("imageSize", np.array([1280, 720], dtype=np.int32))
    fs.write("cameraMatrix", K_1920 * [[2 / 3], [2 / 3], [1]])
    fs.write("distCoeffs", D4.reshape(-1, 1))
    fs.release()
    assert main(["camera", "import", str(path), "--model", "fisheye"]) == 0
    _check_block(_block(capsys), K_1920 * [[2 / 3], [2 / 3], [1]], D4, "fisheye", s=0.5,
                 native=(1280, 720))


ROS_YAML = """image_width: 1920
image_height: 1080
camera_name: carrier_cam
camera_matrix:
  rows: 3
  cols: 3
  data: [{fx}, 0, {cx}, 0, {fy}, {cy}, 0, 0, 1]
distortion_model: {model}
distortion_coefficients:
  rows: 1
  cols: {n}
  data: [{d}]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1, 0, 0, 0, 1, 0, 0, 0, 1]
projection_matrix:
  rows: 3
  cols: 4
  data: [{fx}, 0, {cx}, 0, 0, {fy}, {cy}, 0, 0, 0, 1, 0]
"""


@pytest.mark.parametrize(("ros_model", "dist", "model"), [
    ("plumb_bob", D8[:5], "pinhole"),
    ("rational_polynomial", D8, "pinhole"),
    ("equidistant", np.array([0.01, -0.02, 0.003, -0.0004]), "fisheye"),
])
def test_ros_camera_info_yaml(tmp_path, capsys, ros_model, dist, model):
    path = tmp_path / "camera_info.yaml"
    path.write_text(ROS_YAML.format(fx=K_1920[0, 0], fy=K_1920[1, 1], cx=K_1920[0, 2],
                                    cy=K_1920[1, 2], model=ros_model, n=len(dist),
                                    d=", ".join(repr(float(v)) for v in dist)))
    out = tmp_path / "camera.toml"
    assert main(["camera", "import", str(path), "--out", str(out)]) == 0
    cam = tomllib.loads(out.read_text())["camera"]
    _check_block(cam, K_1920, dist, model)
    assert "carrier_cam" in out.read_text()


def test_ros2_camera_info_message_dump_and_json(tmp_path, capsys):
    path = tmp_path / "info.yaml"
    path.write_text("header:\n  stamp:\n    sec: 12\n    nanosec: 0\n  frame_id: camera\n"
                    "height: 1080\nwidth: 1920\ndistortion_model: plumb_bob\n"
                    f"d: [{', '.join(map(str, D8[:5]))}]\n"
                    f"k: [{', '.join(map(str, K_1920.reshape(-1)))}]\n"
                    "r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]\n"
                    "binning_x: 0\nbinning_y: 0\n")
    assert main(["camera", "import", str(path), "--width", "960", "--height", "540",
                 "--json"]) == 0
    cam = json.loads(capsys.readouterr().out.strip().splitlines()[-1])["camera"]
    assert (cam["width"], cam["height"]) == (960, 540)
    assert cam["fx"] == pytest.approx(700.0) and cam["cx"] == pytest.approx(480.5)


def test_clear_errors(tmp_path, capsys):
    path = tmp_path / "bad.yaml"
    path.write_text("image_width: 1920\nimage_height: 1080\ndistortion_model: plumb_bob\n")
    with pytest.raises(CameraImportError, match="no camera matrix"):
        read_camera_file(path)
    path.write_text(ROS_YAML.format(fx=1400, fy=1400, cx=960, cy=540, model="kannala", n=4,
                                    d="0, 0, 0, 0"))
    with pytest.raises(CameraImportError, match="distortion_model 'kannala'"):
        read_camera_file(path)
    path.write_text(ROS_YAML.format(fx=1400, fy=1400, cx=960, cy=540, model="plumb_bob", n=5,
                                    d="0, 0, 0, 0, 0").replace("image_width: 1920\n", ""))
    with pytest.raises(CameraImportError, match="calibrated image size"):
        read_camera_file(path)
    four_three = tmp_path / "43.yaml"
    four_three.write_text(ROS_YAML.format(fx=600, fy=600, cx=320, cy=240, model="plumb_bob",
                                          n=5, d="0, 0, 0, 0, 0")
                          .replace("1920", "640").replace("1080", "480"))
    assert main(["camera", "import", str(four_three)]) == 2  # 4:3 into the 16:9 working size
    assert "aspect ratios differ" in capsys.readouterr().err
    assert main(["camera", "import", str(four_three), "--width", "320", "--height", "240"]) == 0
    capsys.readouterr()
    garbage = tmp_path / "garbage.yaml"
    garbage.write_text("this: [is: not yaml")
    assert main(["camera", "import", str(garbage)]) == 2
    assert "camera import" in capsys.readouterr().err
