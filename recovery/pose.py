"""Pose of the UGV from its top-surface corner pixels: LM, EPnP, and the ground-constrained solve.

All solvers take the corner pixels k1..k4 (``(4, 2)``, pixels of the configured camera, lens
distortion included) and a :class:`recovery.geometry.Scene` (corner model, camera, ``T_cam_world``)
and return a :class:`PnpResult` with the pose in F^C and F^W, the RMS reprojection error (px) and
a covariance from the Jacobian at the solution, ``k sigma_px^2 (J^T J)^-1``, robust to a bad fit:
``k = max(1, s^2 / sigma_px^2)`` with ``s^2`` the residual variance a posteriori (sum of squared
pixel residuals over the residual degrees of freedom, 2 for 4 corners and 6 DoF, 2n - 3 for n
corners on the ground plane). A fit that an outlier corner bends shows it in its residual, and
its covariance grows with it instead of claiming the nominal noise (issue 14, finding 9).

- :func:`solve_lm`: 6-DoF. IPPE gives both solutions of the planar ambiguity; the one whose up axis
  agrees with the world's (the UGV drives on the ground) is kept, or the one nearer a prior pose;
  then ``cv2.solvePnP`` (ITERATIVE, extrinsic guess) refined by ``cv2.solvePnPRefineLM``. When
  noise puts both IPPE solutions behind the camera (far away, nearly edge-on), LM starts from the
  ground-constrained solve instead. The
  corners are solved on z = 0 of an object frame on the top surface and shifted by H/2 afterwards:
  with the corners at z = +H/2 OpenCV's IPPE has returned poses ~100 px off while reporting success.
- :func:`solve_lm_from`: 6-DoF LM on the visible corners (3 or 4) started from a given pose, no
  IPPE: with 3 corners the pose is exactly determined and the start picks among the P3P
  solutions (CALIBRATE with one corner hidden starts from the configured mount).
- :func:`solve_epnp`: the paper's EPnP baseline.
- :func:`solve_ground`: 3-DoF (x, y, yaw in F^W) with z, roll and pitch fixed by the ground plane
  and the UGV's height (on the frame or off it); works from 2, 3 or 4 corners.

6-DoF covariances are over ``(dx, dy, dz, drx, dry, drz)``: a translation and a small rotation
about the world axes applied on the left of ``T_world_ugv`` (metres, radians). ``cov_xy_yaw`` is
the (x, y, yaw) block of it (a rotation about world Z changes Z-X-Y yaw one for one), or the
ground solve's own 3x3.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from estimators.ground import (
    MIN_CORNERS,
    NoGroundIntersection,
    solve_ground_pose,
    variance_factor,
)
from recovery.geometry import (
    FloatArray,
    Scene,
    invert_transform,
    make_transform,
    matrix_to_euler_zxy,
)

#: A corner set whose spread (smallest principal extent) is below this is degenerate, pixels.
MIN_SPREAD_PX = 0.5
#: Finite-difference steps of the 6-DoF Jacobian: metres, radians.
_FD_STEP = 1e-6


class PoseError(ValueError):
    """The corner pixels cannot give a pose (NaN, too few corners, degenerate layout)."""


@dataclass(frozen=True)
class PnpResult:
    """A pose measurement of the UGV.

    Attributes:
        ok: the solver converged to a pose in front of the camera.
        method: ``"lm"``, ``"epnp"`` or ``"ground"``.
        T_cam_ugv: 4x4, F^R into F^C.
        T_world_ugv: 4x4, F^R into F^W.
        pose_xy_yaw: (x m, y m, yaw rad) of the UGV in F^W.
        cov: 6x6 over (dx, dy, dz, drx, dry, drz) world-frame perturbations, or 3x3 over
            (x, y, yaw) for the ground solve.
        cov_xy_yaw: 3x3 covariance of ``pose_xy_yaw``.
        reproj_px: RMS reprojection error over the corners used, pixels.
        ambiguity_ratio: for LM, reprojection error of the rejected IPPE solution over the kept
            one's (large: unambiguous; near 1: the planar ambiguity was close); else None.
        n_corners: how many corners the solve used.
    """

    ok: bool
    method: str
    T_cam_ugv: FloatArray
    T_world_ugv: FloatArray
    pose_xy_yaw: FloatArray
    cov: FloatArray
    cov_xy_yaw: FloatArray
    reproj_px: float
    ambiguity_ratio: float | None
    n_corners: int


def _check_pixels(pixels: ArrayLike, visible: ArrayLike | None, needed: int) -> tuple[
        FloatArray, NDArray[np.bool_]]:
    px = np.asarray(pixels, dtype=float)
    if px.shape != (4, 2):
        raise PoseError(f"corner pixels must have shape (4, 2), got {px.shape}")
    vis = np.ones(4, dtype=bool) if visible is None else np.asarray(visible, dtype=bool)
    if vis.shape != (4,):
        raise PoseError(f"visible mask must have shape (4,), got {vis.shape}")
    if not np.all(np.isfinite(px[vis])):
        raise PoseError("corner pixels contain NaN or inf for a corner marked visible")
    if vis.sum() < needed:
        raise PoseError(f"{int(vis.sum())} visible corners, this solver needs at least {needed}")
    used = px[vis]
    if len(used) >= 2:
        centred = used - used.mean(axis=0)
        extents = np.linalg.svd(centred, compute_uv=False)
        smallest = extents[-1] if len(used) >= 3 else extents[0]
        if smallest / math.sqrt(len(used)) < MIN_SPREAD_PX:
            raise PoseError("corner pixels are degenerate (coincident or collinear)")
    return px, vis


def _pose_xy_yaw(T_world_ugv: FloatArray) -> FloatArray:
    yaw, _, _ = matrix_to_euler_zxy(T_world_ugv[:3, :3])
    return np.array([T_world_ugv[0, 3], T_world_ugv[1, 3], yaw])


def _reprojection_rms(scene: Scene, T_world_ugv: FloatArray, px: FloatArray,
                      vis: NDArray[np.bool_]) -> float:
    proj, in_front = scene.project_corners(T_world_ugv)
    if not np.all(in_front[vis]):
        return math.inf
    return float(np.sqrt(np.mean(np.sum((proj[vis] - px[vis]) ** 2, axis=1))))


def _failed(method: str, n: int, size: int) -> PnpResult:
    nan4 = np.full((4, 4), np.nan)
    return PnpResult(False, method, nan4, nan4.copy(), np.full(3, np.nan),
                     np.full((size, size), np.nan), np.full((3, 3), np.nan), math.inf, None, n)


def _perturbed(T_world_ugv: FloatArray, delta: FloatArray) -> FloatArray:
    R_delta, _ = cv2.Rodrigues(delta[3:])
    return make_transform(R_delta @ T_world_ugv[:3, :3], T_world_ugv[:3, 3] + delta[:3])


def _covariance_6dof(scene: Scene, T_world_ugv: FloatArray, sigma_px: float,
                     visible: NDArray[np.bool_] | None = None) -> FloatArray:
    """sigma^2 (J^T J)^-1 with J = d(pixels of the visible corners)/d(world-frame
    perturbation), central differences."""
    vis = np.ones(4, dtype=bool) if visible is None else visible
    J = np.zeros((4, 2, 6))
    for k in range(6):
        step = np.zeros(6)
        step[k] = _FD_STEP
        plus, _ = scene.project_corners(_perturbed(T_world_ugv, step))
        minus, _ = scene.project_corners(_perturbed(T_world_ugv, -step))
        J[:, :, k] = (plus - minus) / (2 * _FD_STEP)
    J = J[vis].reshape(-1, 6)
    return sigma_px**2 * np.linalg.pinv(J.T @ J)


def _result_6dof(method: str, scene: Scene, T_cam_ugv: FloatArray, px: FloatArray,
                 sigma_px: float, ambiguity: float | None,
                 visible: NDArray[np.bool_] | None = None) -> PnpResult:
    T_world_ugv = invert_transform(scene.T_cam_world) @ T_cam_ugv
    vis = np.ones(4, dtype=bool) if visible is None else visible
    n = int(vis.sum())
    err = _reprojection_rms(scene, T_world_ugv, px, vis)
    if not math.isfinite(err):
        return _failed(method, n, 6)
    cov = _covariance_6dof(scene, T_world_ugv, sigma_px, vis) \
        * variance_factor(err, n, 6, sigma_px)
    idx = [0, 1, 5]
    return PnpResult(True, method, T_cam_ugv, T_world_ugv, _pose_xy_yaw(T_world_ugv), cov,
                     cov[np.ix_(idx, idx)], err, ambiguity, n)


def _top_plane_object(scene: Scene) -> tuple[FloatArray, float]:
    """Corners in an object frame on the top surface (z = 0) and the shift H/2 to the centre."""
    half_h = float(scene.corners_ugv[0, 2])
    obj = scene.corners_ugv.copy()
    obj[:, 2] -= half_h
    return obj, half_h


def _top_from_centre(T_cam_ugv: FloatArray, half_h: float) -> tuple[FloatArray, FloatArray]:
    """(rvec, tvec) of the top-surface object frame for a pose of the centre frame in F^C (the
    inverse of :func:`_centre_from_top`): OpenCV's start for LM."""
    T_cam_top = np.array(T_cam_ugv, dtype=float)
    T_cam_top[:3, 3] += T_cam_top[:3, :3] @ np.array([0.0, 0.0, half_h])
    rvec, _ = cv2.Rodrigues(T_cam_top[:3, :3])
    return rvec, T_cam_top[:3, 3].reshape(3, 1).copy()


def _lm(obj: FloatArray, img: FloatArray, K: FloatArray, dist: FloatArray, rvec: FloatArray,
        tvec: FloatArray) -> tuple[FloatArray, FloatArray] | None:
    """``cv2.solvePnP`` (ITERATIVE from the given start) refined by ``cv2.solvePnPRefineLM``;
    None when OpenCV fails."""
    ok, rvec, tvec = cv2.solvePnP(obj, img, K, dist, rvec, tvec,
                                  useExtrinsicGuess=True, flags=cv2.SOLVEPNP_ITERATIVE)
    if not ok:
        return None
    return cv2.solvePnPRefineLM(obj, img, K, dist, rvec, tvec)


def _centre_from_top(rvec: ArrayLike, tvec: ArrayLike, half_h: float) -> FloatArray:
    R, _ = cv2.Rodrigues(np.asarray(rvec, dtype=float))
    t = np.asarray(tvec, dtype=float).reshape(3)
    # p_cam = R (p_ugv - h) + t: the centre frame has translation t - R h.
    return make_transform(R, t - R @ np.array([0.0, 0.0, half_h]))


def solve_lm(pixels: ArrayLike, scene: Scene, prior_T_world_ugv: ArrayLike | None = None,
             sigma_px: float = 2.2) -> PnpResult:
    """6-DoF Levenberg-Marquardt PnP from the 4 corners, initialised from IPPE.

    Args:
        pixels: (4, 2) corner pixels k1..k4.
        scene: corner model, camera and ``T_cam_world``.
        prior_T_world_ugv: a previous pose in F^W; when given, the IPPE solution nearer to it is
            kept, else the one whose up axis is nearer the world's.
        sigma_px: pixel noise for the covariance.

    Raises:
        PoseError: NaN pixels, wrong shape, degenerate corners.
    """
    px, _ = _check_pixels(pixels, None, 4)
    cam = scene.camera
    obj, half_h = _top_plane_object(scene)
    img, K, dist = cam.pnp_inputs(px)  # a fisheye camera: ideal pinhole pixels
    n, rvecs, tvecs, errors = cv2.solvePnPGeneric(obj, img, K, dist, flags=cv2.SOLVEPNP_IPPE)
    T_world_cam = invert_transform(scene.T_cam_world)
    prior = None if prior_T_world_ugv is None else np.asarray(prior_T_world_ugv, dtype=float)
    errs = np.asarray(errors, dtype=float).reshape(-1)
    # Far away and nearly edge-on, noise can push both IPPE solutions behind the camera.
    candidates = [i for i in range(n) if _centre_from_top(rvecs[i], tvecs[i], half_h)[2, 3] > 0]

    def badness(i: int) -> float:
        T_world_ugv = T_world_cam @ _centre_from_top(rvecs[i], tvecs[i], half_h)
        if prior is not None:
            return float(np.linalg.norm(T_world_ugv[:3, 3] - prior[:3, 3])
                         + np.linalg.norm(T_world_ugv[:3, :3] - prior[:3, :3]))
        return float(1.0 - T_world_ugv[2, 2])  # the UGV's up axis against the world's

    ambiguity = None
    if candidates:
        order = sorted(candidates, key=badness)
        rvec, tvec = rvecs[order[0]].copy(), tvecs[order[0]].copy()
        if n > 1:
            other = 1 - order[0]
            ambiguity = float(errs[other] / max(errs[order[0]], 1e-9))
    else:
        try:
            start = solve_ground(px, None, scene, sigma_px=sigma_px)
        except PoseError:
            return _failed("lm", 4, 6)
        if not start.ok:
            return _failed("lm", 4, 6)
        rvec, tvec = _top_from_centre(start.T_cam_ugv, half_h)
    solved = _lm(obj, img, K, dist, rvec, tvec)
    if solved is None:
        return _failed("lm", 4, 6)
    return _result_6dof("lm", scene, _centre_from_top(*solved, half_h), px, sigma_px,
                        ambiguity)


def solve_lm_from(pixels: ArrayLike, visible: ArrayLike | None, scene: Scene,
                  start_T_world_ugv: ArrayLike, sigma_px: float = 2.2) -> PnpResult:
    """6-DoF LM PnP on the visible corners (at least 3), started from ``start_T_world_ugv``.

    No IPPE: ``cv2.solvePnP`` (ITERATIVE from the start pose, which OpenCV allows with 3 points)
    refined by ``cv2.solvePnPRefineLM``. With 3 corners the 6 DoF are exactly determined (zero
    residual, the covariance is the nominal ``sigma_px`` one) and P3P has up to 4 solutions:
    the start must lie near the true pose (CALIBRATE starts from the configured mount).

    Args:
        pixels: (4, 2) corner pixels k1..k4; rows of hidden corners are ignored.
        visible: (4,) bool, the corners to use (None: all).
        scene: corner model, camera and ``T_cam_world``.
        start_T_world_ugv: 4x4, the start pose in F^W.
        sigma_px: pixel noise for the covariance.

    Raises:
        PoseError: fewer than 3 visible corners, NaN pixels for a visible one, degenerate
            corners, a start pose that is not a finite 4x4.
    """
    px, vis = _check_pixels(pixels, visible, 3)
    start = np.asarray(start_T_world_ugv, dtype=float)
    if start.shape != (4, 4) or not np.all(np.isfinite(start)):
        raise PoseError(f"the start pose must be a finite 4x4, got shape {start.shape}")
    n = int(vis.sum())
    obj, half_h = _top_plane_object(scene)
    img_v, K, dist = scene.camera.pnp_inputs(px[vis])  # a fisheye camera: ideal pinhole pixels
    rvec, tvec = _top_from_centre(scene.T_cam_world @ start, half_h)
    solved = _lm(np.ascontiguousarray(obj[vis]), img_v, K, dist, rvec, tvec)
    if solved is None:
        return _failed("lm", n, 6)
    return _result_6dof("lm", scene, _centre_from_top(*solved, half_h), px, sigma_px, None,
                        vis)


def solve_epnp(pixels: ArrayLike, scene: Scene, sigma_px: float = 2.2) -> PnpResult:
    """6-DoF EPnP from the 4 corners: the paper's baseline (no refinement)."""
    px, _ = _check_pixels(pixels, None, 4)
    cam = scene.camera
    obj, half_h = _top_plane_object(scene)
    img, K, dist = cam.pnp_inputs(px)
    ok, rvec, tvec = cv2.solvePnP(obj, img, K, dist, flags=cv2.SOLVEPNP_EPNP)
    if not ok:
        return _failed("epnp", 4, 6)
    return _result_6dof("epnp", scene, _centre_from_top(rvec, tvec, half_h), px, sigma_px, None)


def solve_ground(pixels: ArrayLike, visible: ArrayLike | None, scene: Scene,
                 init: ArrayLike | None = None, sigma_px: float = 2.2,
                 iterations: int = 15) -> PnpResult:
    """3-DoF pose (x, y, yaw in F^W) on the ground plane from 2, 3 or 4 visible corners.

    z, roll and pitch are fixed: the UGV stands level with its centre at
    :func:`recovery.geometry.ugv_centre_z` (0 m on the frame, -frame.height on the ground). The
    solve is the estimators' :func:`estimators.ground.solve_ground_pose` (pixel residuals, lens
    distortion included, Gauss-Newton with the analytic Jacobian, started from ``init`` or from a
    closed form); its covariance is scaled by the a-posteriori variance factor.

    Raises:
        PoseError: NaN pixels for a visible corner, fewer than 2 visible corners, degenerate
            corners, or corner rays that never meet the ground.
    """
    px, vis = _check_pixels(pixels, visible, MIN_CORNERS)
    try:
        solve = solve_ground_pose(scene.corner_camera, np.where(vis[:, None], px, 0.0), vis,
                                  sigma_px, init=init, iterations=iterations)
    except NoGroundIntersection as exc:
        raise PoseError(str(exc)) from None
    if solve is None:
        return _failed("ground", int(vis.sum()), 3)
    x, y, yaw = (float(v) for v in solve.pose)
    T_world_ugv = scene.ugv_pose(x, y, yaw)
    cov = solve.cov * variance_factor(solve.rms_px, solve.n_corners, 3, sigma_px)
    return PnpResult(True, "ground", scene.T_cam_world @ T_world_ugv, T_world_ugv,
                     np.array([x, y, yaw]), cov, cov.copy(), solve.rms_px, None,
                     solve.n_corners)
