"""Pose from a detection: pixels rescaled to the camera, ground solve and LM."""

from __future__ import annotations

import numpy as np
import pytest

from recovery.config import load_config
from recovery.geometry import Scene
from recovery.keypoints.posing import measure_pose, pose_summary, to_camera_pixels
from recovery.keypoints.types import UgvDetection


def _det(px, visible=(True, True, True, True), inferred=(False, False, False, False)):
    present = np.array(visible) | np.array(inferred)
    return UgvDetection(corners=np.where(present[:, None], px, np.nan), present=present,
                        inferred=np.array(inferred), scores=np.ones(4), score=1.0)


@pytest.mark.parametrize("scale", [1, 3])
def test_pose_from_exact_corners_any_image_size(scale):
    scene = Scene.from_config(load_config())
    px, _ = scene.project_corners(scene.ugv_pose(0.3, 1.5, 0.4))
    img_px = (px + 0.5) * scale - 0.5  # the same corners in a 3x larger (native) image
    size = (scene.camera.width * scale, scene.camera.height * scale)
    assert np.allclose(to_camera_pixels(img_px, size, scene), px)
    out = measure_pose(_det(img_px), size, scene)
    for k in ("ground", "lm"):
        s = pose_summary(out[k])
        assert s is not None and s["x"] == pytest.approx(0.3, abs=1e-3)
        assert s["y"] == pytest.approx(1.5, abs=1e-3) and s["yaw"] == pytest.approx(0.4, abs=1e-3)


def test_partial_detection_gets_ground_pose_only():
    scene = Scene.from_config(load_config())
    px, _ = scene.project_corners(scene.ugv_pose(-0.2, 2.0, -0.3))
    out = measure_pose(_det(px, visible=(True, True, False, False)), (640, 360), scene)
    assert out["lm"] is None and pose_summary(out["ground"])["y"] == pytest.approx(2.0, abs=1e-3)
    # An inferred 4th corner allows LM, but the ground solve uses only the 3 seen corners.
    wrong = px.copy()
    wrong[3] += 5.0
    out = measure_pose(_det(wrong, visible=(True, True, True, False),
                            inferred=(False, False, False, True)), (640, 360), scene)
    assert out["ground"].n_corners == 3 and out["lm"] is not None
    assert pose_summary(out["ground"])["x"] == pytest.approx(-0.2, abs=1e-3)


def test_wrong_aspect_ratio_is_refused():
    scene = Scene.from_config(load_config())
    with pytest.raises(ValueError, match="aspect"):
        to_camera_pixels(np.zeros((4, 2)), (640, 480), scene)
