"""How uncertain the camera-to-world calibration is, and what that does to a world-frame pose.

The trackers work in the F^W that the calibration defines; an error in the calibration moves the
whole F^W, so every tracked pose is off by the same few centimetres for the whole run, and no
tracker covariance says so (issue 14, finding 9). This module gives that error a covariance:

- :func:`calibration_covariance`: the 6x6 covariance of the calibrated camera pose, as a
  perturbation ``delta`` = (rotation vector, translation) in the camera frame,
  ``T_world_cam' = T_world_cam @ exp(delta)``. CALIBRATE solves an unweighted PnP on the
  mean pixels of n frames (4 corners, or the 3 seen; :mod:`recovery.calibration`), so the
  covariance is the sandwich ``A S A^T`` with ``A = (H^T H)^-1 H^T``, ``H`` the Jacobian of
  the docked UGV's corner pixels with respect to ``delta`` and ``S`` the covariance of the mean
  pixels: the frames' own scatter per coordinate (not below the scatter pooled over all
  coordinates, nor below ``floor_px``) over n, plus ``bias_px^2``
  for the detector's systematic error, which is the same in every frame of the static scene and
  does not average out (the shipped detector on rendered frames scatters 0.05-0.7 px between
  frames, yet its calibrations are off by what 1 px per coordinate explains). A bad detection
  among the frames inflates its coordinate's scatter about as much as it moves the mean.
- :func:`world_pose_covariance`: the 3x3 covariance of (x, y, yaw) in F^W that a calibration
  error of that covariance causes for a UGV at (x, y, yaw): the ground-plane pose that
  reproduces the same corner pixels through the perturbed camera moves by
  ``J delta``, ``J = -(H_s^T H_s)^-1 H_s^T H_delta``.

Units: m, rad, pixels of the camera model. Derivatives by central differences.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from recovery.geometry import Scene, invert_transform, planar_pose, transform_points, ugv_centre_z

FloatArray = NDArray[np.float64]

_H = 1e-5   # finite-difference step, rad and m


def _rotvec(w: FloatArray) -> FloatArray:
    theta = float(np.linalg.norm(w))
    K = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    if theta < 1e-12:
        return np.eye(3) + K
    return np.eye(3) + math.sin(theta) / theta * K + (1 - math.cos(theta)) / theta ** 2 * K @ K


def _perturbed_T_cam_world(T_world_cam: FloatArray, delta: FloatArray) -> FloatArray:
    E = np.eye(4)
    E[:3, :3] = _rotvec(delta[:3])
    E[:3, 3] = delta[3:]
    return invert_transform(T_world_cam @ E)


def _pixels_many(scene: Scene, T_cam_ugvs: list[FloatArray]) -> FloatArray:
    """Corner pixels (k, 8) for k poses of the UGV in the camera frame, one projection call."""
    pts = np.concatenate([transform_points(T, scene.corners_ugv) for T in T_cam_ugvs])
    px, _ = scene.camera.project(pts)
    return np.asarray(px, float).reshape(len(T_cam_ugvs), 8)


_PERTURBED: dict[bytes, list[FloatArray]] = {}


def _perturbed_cameras(T_cam_world: FloatArray) -> list[FloatArray]:
    """The 12 T_cam_world of +-_H along each delta component (cached per camera)."""
    key = np.asarray(T_cam_world, float).tobytes()
    if key not in _PERTURBED:
        if len(_PERTURBED) > 16:
            _PERTURBED.clear()
        T_world_cam = invert_transform(T_cam_world)
        cams = []
        for i in range(6):
            d = np.zeros(6)
            d[i] = _H
            cams += [_perturbed_T_cam_world(T_world_cam, d),
                     _perturbed_T_cam_world(T_world_cam, -d)]
        _PERTURBED[key] = cams
    return _PERTURBED[key]


def _camera_jacobian(scene: Scene, T_world_ugv: FloatArray) -> FloatArray:
    """d(corner pixels, 8) / d(delta, 6) at the scene's camera."""
    px = _pixels_many(scene, [T @ T_world_ugv for T in _perturbed_cameras(scene.T_cam_world)])
    return ((px[0::2] - px[1::2]) / (2 * _H)).T


def calibration_covariance(corner_pixels: ArrayLike, scene: Scene, floor_px: float = 0.5,
                           bias_px: float = 0.0) -> FloatArray:
    """6x6 covariance of the calibrated camera pose (see the module docstring).

    Args:
        corner_pixels: (n, 4, 2) the calibration frames' corners k1..k4, NaN rows for corners a
            frame did not see (frames with fewer than 3 corners are skipped). A corner seen in
            no frame leaves its rows out of ``H``: with 3 corners the 6 DoF are exactly
            determined and the covariance is what their 6 coordinates allow.
        scene: the *calibrated* scene (its ``T_cam_world`` from the calibration).
        floor_px: the per-coordinate standard deviation assumed at least (px), so that a few
            frames that happen to agree do not claim a perfect calibration.
        bias_px: standard deviation of the detector's systematic per-coordinate error (px):
            the part of a corner's error that is the same in every frame of a static scene, so
            averaging frames does not shrink it.
    """
    px = np.asarray(corner_pixels, float).reshape(-1, 8)
    seen = np.isfinite(px)
    seen = seen & seen[:, [1, 0, 3, 2, 5, 4, 7, 6]]       # a corner is seen with both coordinates
    used = seen.reshape(-1, 4, 2).all(axis=2).sum(axis=1) >= 3
    px, seen = px[used], seen[used]
    cols = seen.any(axis=0)                                # coordinates of the corners seen
    if not used.any() or cols.sum() < 6:
        raise ValueError("calibration_covariance: no calibration frame with 3 or 4 corners")
    n = seen.sum(axis=0)[cols]                             # frames per coordinate
    # per coordinate, but never below the pooled scatter: 10 frames give a noisy variance
    # per coordinate (its inverse is biased up by (n-1)/(n-3)), the pooled one is steady, and
    # a corner with a bad frame keeps its own, larger one
    x, w = np.where(seen, px, 0.0)[:, cols], seen[:, cols]
    resid = np.where(w, x - x.sum(axis=0) / n, 0.0)
    var = (resid ** 2).sum(axis=0) / np.maximum(n - 1, 1)
    var = np.maximum(np.maximum(var, var.mean()), floor_px ** 2)
    S = np.diag(var / n + bias_px ** 2)
    H = _camera_jacobian(scene, np.eye(4))[cols]   # the docked UGV is F^W
    A = np.linalg.pinv(H)
    cov = A @ S @ A.T
    return 0.5 * (cov + cov.T)


def world_pose_covariance(scene: Scene, cal_cov: ArrayLike, x: float, y: float, yaw: float
                          ) -> FloatArray:
    """3x3 covariance of (x, y, yaw) in F^W due to the calibration's covariance ``cal_cov``."""
    T = planar_pose(x, y, yaw, float(ugv_centre_z(x, y, scene.frame)))
    z = float(T[2, 3])
    Hd = _camera_jacobian(scene, T)
    poses = []
    for i in range(3):
        d = np.zeros(3)
        d[i] = _H
        poses += [scene.T_cam_world @ planar_pose(x + d[0], y + d[1], yaw + d[2], z),
                  scene.T_cam_world @ planar_pose(x - d[0], y - d[1], yaw - d[2], z)]
    px = _pixels_many(scene, poses)
    Hs = ((px[0::2] - px[1::2]) / (2 * _H)).T
    if not (np.all(np.isfinite(Hd)) and np.all(np.isfinite(Hs))):
        return np.zeros((3, 3))
    J = -np.linalg.pinv(Hs) @ Hd
    cov = J @ np.asarray(cal_cov, float) @ J.T
    return 0.5 * (cov + cov.T)
