"""The ground-plane pose solve: (x, y, yaw in F^W) from 2, 3 or 4 corner pixels.

The one solver of the project: the trackers start from it, and ``recovery.pose.solve_ground``
(the per-frame 3-DoF measurement) wraps it. The UGV stands level with its centre at the height
rule of :class:`estimators.camera.CornerCamera` (on the hanging frame or on the ground), so z,
roll and pitch are fixed. Gauss-Newton on the corner reprojection error in pixels (lens
distortion included) with the camera's analytic Jacobian, started from ``init`` when given, else
from a closed form (each visible corner's ray cut with the top-surface plane at both heights,
then a 2-D Kabsch fit of the corner model), and, when no closed-form start converges, from
several headings at the point where the ray through the corners' mean pixel meets that plane.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from estimators.camera import CornerCamera

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

#: Fewest visible corners for a ground-plane pose (2 fix x, y and yaw; 3 over-determine them).
MIN_CORNERS = 2
#: Gauss-Newton stops when no parameter moves more than this (m, rad).
STEP_TOL = 1e-9
#: A normal matrix J^T J worse conditioned than this gives no pose (degenerate geometry).
MAX_CONDITION = 1e12


def variance_factor(rms_px: float, n_corners: int, n_params: int, sigma_px: float) -> float:
    """``max(1, s^2 / sigma_px^2)``, ``s^2`` the a-posteriori residual variance of a fit of
    ``n_params`` parameters to ``n_corners`` corner pixels with RMS error ``rms_px`` per corner
    (px): the sum of squared pixel residuals over the ``2 n_corners - n_params`` residual degrees
    of freedom. 1 where the fit has no redundancy. How much noisier than ``sigma_px`` the fit
    shows the corners to be (or the model to be wrong for them)."""
    dof = 2 * n_corners - n_params
    if dof <= 0 or not math.isfinite(rms_px) or sigma_px <= 0:
        return 1.0
    s2 = n_corners * rms_px ** 2 / dof
    return max(1.0, s2 / sigma_px ** 2)


class NoGroundIntersection(ValueError):
    """The corner rays never meet the plane of the UGV's top surface (above the horizon)."""


@dataclass(frozen=True)
class GroundSolve:
    """A ground-plane pose: (x, y, yaw) in F^W (m, m, rad), ``sigma_px^2 (J^T J)^-1`` (3x3), the
    RMS corner reprojection error (px, over the visible corners) and how many were used."""

    pose: FloatArray
    cov: FloatArray
    rms_px: float
    n_corners: int


def _kabsch_2d(model: FloatArray, measured: FloatArray) -> FloatArray:
    """(x, y, yaw) that maps 2-D model points onto measured points in least squares."""
    mc, sc = model.mean(axis=0), measured.mean(axis=0)
    a, b = model - mc, measured - sc
    yaw = math.atan2(float(np.sum(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0])),
                     float(np.sum(a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1])))
    c, s = math.cos(yaw), math.sin(yaw)
    t = sc - np.array([[c, -s], [s, c]]) @ mc
    return np.array([t[0], t[1], yaw])


def _plane_points(camera: CornerCamera, rays: FloatArray, z_plane: float) -> FloatArray | None:
    """Where world rays from the optical centre meet the plane z = z_plane (None: some never)."""
    origin = camera.camera_centre_world()
    dz = rays[:, 2]
    if np.any(np.abs(dz) < 1e-12):
        return None
    s = (z_plane - origin[2]) / dz
    if np.any(s <= 0):
        return None
    return origin + s[:, None] * rays


def closed_form_starts(camera: CornerCamera, pixels: FloatArray, visible: BoolArray
                       ) -> list[FloatArray]:
    """One start per UGV height (on the frame, on the ground) whose corner rays all meet the
    top-surface plane: the rays cut with it, then a 2-D Kabsch fit of the visible corners."""
    rays = camera.rays_world(pixels[visible])
    half_h = float(camera.corners_ugv[:, 2].mean())
    starts = []
    for z_centre in (0.0, -camera.frame_height):
        pts = _plane_points(camera, rays, z_centre + half_h)
        if pts is not None:
            starts.append(_kabsch_2d(camera.corners_ugv[visible, :2], pts[:, :2]))
    return starts


def heading_starts(camera: CornerCamera, pixels: FloatArray, visible: BoolArray,
                   headings: int) -> list[FloatArray]:
    """``headings`` starts, evenly spaced in yaw, where the ray through the visible corners'
    mean pixel meets the top-surface plane off the frame (none if it never does)."""
    ray = camera.rays_world(pixels[visible].mean(axis=0, keepdims=True))
    top = -camera.frame_height + float(camera.corners_ugv[:, 2].mean())
    pts = _plane_points(camera, ray, top)
    if pts is None:
        return []
    x0, y0 = pts[0, 0], pts[0, 1]
    return [np.array([x0, y0, -math.pi + 2 * math.pi * k / headings]) for k in range(headings)]


def refine(camera: CornerCamera, pixels: FloatArray, visible: BoolArray, start: ArrayLike,
           iterations: int) -> tuple[FloatArray, float, FloatArray]:
    """Gauss-Newton from ``start``: the pose, the sum of squared pixel residuals (inf when a
    visible corner falls behind the camera) and the residual Jacobian at the pose (2n, 3)."""
    p = np.array(start, dtype=float)
    for _ in range(iterations):
        pred, J4, front = camera.project(*p)
        if not np.all(front[visible]):
            return p, math.inf, np.zeros((0, 3))
        r = (pixels[visible] - pred[visible]).reshape(-1)
        step = np.linalg.lstsq(J4[visible].reshape(-1, 3), r, rcond=None)[0]
        p = p + step
        if np.abs(step).max() < STEP_TOL:
            break
    pred, J4, front = camera.project(*p)
    if not np.all(front[visible]):
        return p, math.inf, np.zeros((0, 3))
    r = (pixels[visible] - pred[visible]).reshape(-1)
    return p, float(r @ r), J4[visible].reshape(-1, 3)


def solve_ground_pose(camera: CornerCamera, pixels: ArrayLike, visible: ArrayLike,
                      sigma_px: float, init: ArrayLike | None = None, headings: int = 8,
                      iterations: int = 15) -> GroundSolve | None:
    """The best ground-plane pose for the visible corners, or None when no start converges or
    the geometry is degenerate.

    Args:
        camera: the fixed camera and the UGV's corner model.
        pixels: (4, 2) corner pixels k1..k4 (those not visible are ignored).
        visible: (4,) which corners were seen; at least :data:`MIN_CORNERS`.
        sigma_px: corner pixel noise (1 sigma) for the covariance.
        init: a start (x, y, yaw); None: the closed-form starts, then the heading starts.

    Raises:
        ValueError: fewer than :data:`MIN_CORNERS` visible corners, or non-finite pixels.
        NoGroundIntersection: no start exists because the rays never meet the ground.
    """
    px = np.asarray(pixels, dtype=float).reshape(4, 2)
    vis = np.asarray(visible, dtype=bool).reshape(4)
    n = int(vis.sum())
    if n < MIN_CORNERS:
        raise ValueError(f"{n} visible corners, a ground-plane pose needs at least {MIN_CORNERS}")
    if not np.all(np.isfinite(px[vis])):
        raise ValueError("corner pixels contain NaN or inf for a corner marked visible")
    if init is not None:
        start_sets = [[np.asarray(init, dtype=float).reshape(3)]]
    else:
        start_sets = [closed_form_starts(camera, px, vis),
                      heading_starts(camera, px, vis, headings)]
        if not start_sets[0] and not start_sets[1]:
            raise NoGroundIntersection("corner rays do not meet the ground plane "
                                       "(corners above the horizon)")
    best: tuple[float, FloatArray, FloatArray] | None = None
    for starts in start_sets:
        for start in starts:
            p, cost, J = refine(camera, px, vis, start, iterations)
            if math.isfinite(cost) and (best is None or cost < best[0]):
                best = (cost, p, J)
        if best is not None:
            break  # the heading starts only where no closed-form start converged
    if best is None:
        return None
    cost, p, J = best
    JtJ = J.T @ J
    if np.linalg.cond(JtJ) > MAX_CONDITION:
        return None
    p[2] = math.atan2(math.sin(p[2]), math.cos(p[2]))
    cov = np.asarray(sigma_px ** 2 * np.linalg.inv(JtJ), dtype=np.float64)
    return GroundSolve(p, cov, math.sqrt(cost / n), n)
