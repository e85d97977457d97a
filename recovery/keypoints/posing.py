"""Pose measurements from a detection: pixels rescaled to the configured camera, then PnP.

The detector returns corners in the pixels of the image it was given; the camera model is
calibrated at ``camera.width x camera.height``. Images of another size with the same aspect ratio
(e.g. the native 1920 x 1080) are rescaled by camera size / image size with the pixel-centre
convention u_cam = s (u + 0.5) - 0.5.
"""

from __future__ import annotations

import numpy as np

from recovery.geometry import Scene
from recovery.keypoints.types import UgvDetection


def to_camera_pixels(corners: np.ndarray, image_size: tuple[int, int], scene: Scene) -> np.ndarray:
    """(4, 2) image pixels -> pixels of the scene's camera resolution (same aspect ratio needed)."""
    w, h = image_size
    sx, sy = scene.camera.width / w, scene.camera.height / h
    if abs(sx - sy) > 0.01 * max(sx, sy):
        raise ValueError(f"image {w}x{h} and camera {scene.camera.width}x{scene.camera.height} "
                         "differ in aspect ratio: cannot use the camera model")
    return (np.asarray(corners, dtype=float) + 0.5) * np.array([sx, sy]) - 0.5


def measure_pose(det: UgvDetection, image_size: tuple[int, int], scene: Scene) -> dict:
    """PnP of one detection: ``{"ground": PnpResult | None, "lm": PnpResult | None, "errors": {}}``.

    "ground": 3-DoF solve on the ground plane from the corners the network saw (2-4);
    "lm": 6-DoF Levenberg-Marquardt when all 4 corners are present (inferred ones included).
    A solver that refuses (PoseError) is reported in "errors" with its message.
    """
    from recovery.pose import PoseError, solve_ground, solve_lm

    px = to_camera_pixels(det.corners, image_size, scene)
    out: dict = {"ground": None, "lm": None, "errors": {}}
    vis = det.visible_mask()
    try:
        out["ground"] = solve_ground(np.where(vis[:, None], px, 0.0), vis, scene)
    except PoseError as exc:
        out["errors"]["ground"] = str(exc)
    if det.present.all():
        try:
            out["lm"] = solve_lm(px, scene)
        except PoseError as exc:
            out["errors"]["lm"] = str(exc)
    return out


def pose_summary(result) -> dict | None:
    """JSON-friendly (x m, y m, yaw rad, reprojection px) of a PnpResult, None when it failed."""
    if result is None or not result.ok:
        return None
    x, y, yaw = (float(v) for v in result.pose_xy_yaw)
    return {"method": result.method, "x": x, "y": y, "yaw": yaw,
            "reproj_px": float(result.reproj_px), "n_corners": int(result.n_corners)}
