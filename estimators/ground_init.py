"""Start a tracker from corner pixels alone: a small ground-plane solve (x, y, yaw in F^W).

Gauss-Newton on the corner reprojection error with the camera model's analytic Jacobian, started
from several headings at the point where the ray through the visible corners' mean pixel meets the
plane of the UGV's top surface. Needs at least 3 visible corners (2 leave the heading ambiguous).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from estimators.camera import CornerCamera

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


@dataclass(frozen=True)
class GroundSolve:
    """A ground-plane pose: (x, y, yaw), its 3x3 covariance, and the RMS reprojection error, px."""

    pose: FloatArray
    cov: FloatArray
    rms_px: float


def _gauss_newton(camera: CornerCamera, pixels: FloatArray, visible: BoolArray,
                  start: FloatArray, iterations: int) -> tuple[FloatArray, float, FloatArray]:
    p = start.copy()
    J = np.zeros((0, 3))
    for _ in range(iterations):
        pred, J4, front = camera.project(*p)
        if not np.all(front[visible]):
            return p, math.inf, J
        r = (pixels[visible] - pred[visible]).reshape(-1)
        J = J4[visible].reshape(-1, 3)
        try:
            step = np.linalg.lstsq(J, r, rcond=None)[0]
        except np.linalg.LinAlgError:
            return p, math.inf, J
        p = p + step
        if np.abs(step).max() < 1e-9:
            break
    pred, J4, front = camera.project(*p)
    if not np.all(front[visible]):
        return p, math.inf, J
    r = (pixels[visible] - pred[visible]).reshape(-1)
    return p, float(r @ r), J4[visible].reshape(-1, 3)


def solve_ground_pose(camera: CornerCamera, pixels: FloatArray, visible: BoolArray,
                      sigma_px: float, headings: int = 8, iterations: int = 12
                      ) -> GroundSolve | None:
    """Best ground-plane pose for >= 3 visible corners, or None if no start converges."""
    vis = np.asarray(visible, dtype=bool)
    if vis.sum() < 3:
        return None
    ray = camera.rays_world(pixels[vis].mean(axis=0, keepdims=True))[0]
    origin = camera.camera_centre_world()
    top = -camera.frame_height + float(camera.corners_ugv[:, 2].mean())
    if ray[2] >= -1e-9:
        return None
    s = (top - origin[2]) / ray[2]
    x0, y0 = origin[0] + s * ray[0], origin[1] + s * ray[1]
    best: tuple[float, FloatArray, FloatArray] | None = None
    for k in range(headings):
        start = np.array([x0, y0, -math.pi + 2 * math.pi * k / headings])
        p, cost, J = _gauss_newton(camera, pixels, vis, start, iterations)
        if math.isfinite(cost) and (best is None or cost < best[0]):
            best = (cost, p, J)
    if best is None:
        return None
    cost, p, J = best
    JtJ = J.T @ J
    if np.linalg.cond(JtJ) > 1e12:
        return None
    p[2] = math.atan2(math.sin(p[2]), math.cos(p[2]))
    cov = np.asarray(sigma_px ** 2 * np.linalg.inv(JtJ), dtype=np.float64)
    return GroundSolve(p, cov, math.sqrt(cost / vis.sum()))
