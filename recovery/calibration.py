"""CALIBRATE: the camera-to-world transform from the UGV standing on the frame, as the paper
does it.

F^W is defined as F^R while the UGV stands on the hanging frame before it leaves. The corner pixels
of that pose over several frames are averaged (the scene is static, so averaging the pixels is the
least-squares combination), one LM PnP gives (R0, T0) = the pose of F^R in F^C, and
R_c = R0^T, T_c = -R0^T T0 place the camera in the world
(:func:`recovery.geometry.world_from_initial_pose`). A corner hidden in every frame (by the frame's
structure, a shadow, the light) can be left out: 3 corners determine the pose exactly, solved from
the configured mount (``[supervisor] calibration_min_corners``). Four corners that do not fit the
UGV's rectangle (RMS reprojection error above ``[supervisor] calibration_max_residual_px``: one
corner biased, e.g. the network's peak slid along an edge) cannot say which corner is wrong by
geometry alone (4 corners leave 2 redundant coordinates); with 3 corners allowed, the corner the
network was least sure of (lowest mean heatmap score) is left out and the other 3 give the pose.
A calibration that puts the camera far from the configured mount (``[supervisor]
calibration_max_mount_shift_m`` / ``calibration_max_mount_turn_deg``) is refused
(:func:`check_against_mount`). The result is saved as JSON and reloadable.
"""

from __future__ import annotations

import json
import logging
import math
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from recovery.geometry import FloatArray, Scene, invert_transform, world_from_initial_pose
from recovery.pose import PoseError, solve_lm, solve_lm_from

log = logging.getLogger(__name__)


class CalibrationError(ValueError):
    """The calibration frames cannot give a camera pose, or a calibration file is invalid."""


@dataclass(frozen=True)
class Calibration:
    """``T_world_cam`` (4x4, camera into F^W), its RMS reprojection error (px), frames used and
    corners used (3: exactly determined, so ``reproj_px`` is 0 whatever the error), and the
    corner (0..3 for k1..k4) that the fit check left out although it was seen (None: none)."""

    T_world_cam: FloatArray
    reproj_px: float
    n_frames: int
    n_corners: int = 4
    left_out: int | None = None

    def save(self, path: str | Path) -> None:
        """Write as JSON (metres; the 4x4 row-major)."""
        Path(path).write_text(json.dumps({
            "T_world_cam": self.T_world_cam.tolist(), "reproj_px": self.reproj_px,
            "n_frames": self.n_frames, "n_corners": self.n_corners, "left_out": self.left_out},
            indent=2),
            encoding="utf-8")

    @classmethod
    def load(cls, path: str | Path) -> Calibration:
        """Read a file written by :meth:`save` (one without ``n_corners``: 4, without
        ``left_out``: None); raises :class:`CalibrationError` if invalid."""
        try:
            data = json.loads(Path(path).read_text(encoding="utf-8"))
            T = np.asarray(data["T_world_cam"], dtype=float)
            reproj, n = float(data["reproj_px"]), int(data["n_frames"])
            n_corners = int(data.get("n_corners", 4))
            left_out = data.get("left_out")
            left_out = None if left_out is None else int(left_out)
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise CalibrationError(f"{path}: not a calibration file: {exc}") from exc
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise CalibrationError(f"{path}: T_world_cam must be a finite 4x4 matrix")
        R = T[:3, :3]
        if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
            raise CalibrationError(f"{path}: T_world_cam's rotation is not a rotation")
        if n_corners not in (3, 4):
            raise CalibrationError(f"{path}: n_corners must be 3 or 4, got {n_corners}")
        if left_out is not None and not (0 <= left_out <= 3 and n_corners == 3):
            raise CalibrationError(f"{path}: left_out must be a corner 0..3 of a 3-corner "
                                   f"calibration, got {left_out} with {n_corners} corners")
        return cls(T, reproj, n, n_corners, left_out)


def calibrate(corner_pixels: ArrayLike, scene: Scene, min_corners: int = 4,
              scores: ArrayLike | None = None, max_residual_px: float = 0.0,
              warn: bool = True) -> Calibration:
    """Calibrate from frames of the UGV on the frame.

    Each corner's pixel is its mean over the frames that saw it (the scene is static); a corner
    no frame saw is left out. With all 4 corners, one LM PnP from IPPE (:func:`solve_lm`); with 3
    (``min_corners=3``: one corner hidden by the frame, a shadow or the light), LM on those 3
    started from the configured mount (:func:`solve_lm_from`): 3 corners determine the 6 DoF
    exactly, so the result has no residual to check it by and its covariance is larger
    (:func:`recovery.calibration_cov.calibration_covariance`).

    Args:
        corner_pixels: (n_frames, 4, 2) detected corners k1..k4, pixels; NaN rows for corners a
            frame did not see.
        scene: corner model and camera; its ``T_cam_world`` (e.g. from the configured mount)
            picks between the two planar PnP solutions, or starts the 3-corner LM.
        min_corners: corners that must have been seen (3 or 4).
        scores: (n_frames, 4) the detector's heatmap score of each corner (NaN: not seen);
            None: unknown (then no corner is left out for the residual).
        max_residual_px: with all 4 corners seen, an RMS reprojection error above this (px)
            leaves out the corner of the lowest mean score when ``min_corners`` is 3 and
            ``scores`` are given, else only warns; 0: no check.
        warn: log the fit check's action as a warning (False: at debug level, e.g. for a
            retry of a calibration already refused and reported).

    Raises:
        CalibrationError: fewer than ``min_corners`` corners seen in any frame, or PnP fails.
    """
    if min_corners not in (3, 4):
        raise CalibrationError(f"min_corners must be 3 or 4, got {min_corners!r}")
    if not (np.isfinite(max_residual_px) and max_residual_px >= 0):
        raise CalibrationError(f"max_residual_px must be finite and >= 0, got {max_residual_px!r}")
    px = np.asarray(corner_pixels, dtype=float)
    if px.ndim != 3 or px.shape[1:] != (4, 2):
        raise CalibrationError(f"corner pixels must have shape (n, 4, 2), got {px.shape}")
    if scores is not None:
        scores = np.asarray(scores, dtype=float)
        if scores.shape != px.shape[:2]:
            raise CalibrationError(f"scores must have shape {px.shape[:2]}, got {scores.shape}")
    seen = np.all(np.isfinite(px), axis=2)            # (n, 4)
    used = seen.sum(axis=1) >= min_corners            # frames that count
    if not used.any():
        needed = "all 4" if min_corners == 4 else "at least 3"
        raise CalibrationError(f"no calibration frame has {needed} corners")
    seen_by = seen[used].any(axis=0)                  # corners seen in some counted frame
    mean_px = np.full((4, 2), np.nan)
    with np.errstate(invalid="ignore"):
        mean_px[seen_by] = np.nanmean(px[used][:, seen_by], axis=0)
    T_world_cam, reproj = _solve(mean_px, seen_by, scene)
    report = log.warning if warn else log.debug
    left_out = None
    if seen_by.all() and max_residual_px > 0 and reproj > max_residual_px:
        mean_score = np.full(4, np.nan)
        if scores is not None:
            with np.errstate(invalid="ignore"), warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)   # a corner without scores
                mean_score = np.nanmean(np.where(seen, scores, np.nan)[used], axis=0)
        if min_corners == 3 and np.all(np.isfinite(mean_score)):
            worst = int(np.argmin(mean_score))
            report("calibration: the 4 corners fit the UGV's rectangle to %.1f px only "
                   "(limit %.1f px); k%d (mean score %.2f, the lowest) left out, the other 3 "
                   "give the camera", reproj, max_residual_px, worst + 1, mean_score[worst])
            seen_by[worst], left_out = False, worst
            T_world_cam, reproj = _solve(mean_px, seen_by, scene)
        else:
            report("calibration: the 4 corners fit the UGV's rectangle to %.1f px only "
                   "(limit %.1f px); kept (%s)", reproj, max_residual_px,
                   "4 corners required" if min_corners == 4 else "no corner scores")
    return Calibration(T_world_cam, reproj, int(used.sum()), int(seen_by.sum()), left_out)


def _solve(mean_px: np.ndarray, use: np.ndarray, scene: Scene) -> tuple[FloatArray, float]:
    """T_world_cam from the corners ``use`` of ``mean_px`` (4 or 3), and their RMS
    reprojection error (px)."""
    try:
        if use.all():
            result = solve_lm(mean_px, scene)
        else:
            result = solve_lm_from(mean_px, use, scene, np.eye(4))  # F^W = F^R docked
    except PoseError as exc:
        raise CalibrationError(f"calibration PnP failed: {exc}") from exc
    if not result.ok:
        raise CalibrationError("calibration PnP found no pose in front of the camera")
    T_cam_ugv0 = result.T_cam_ugv
    T_world_cam = world_from_initial_pose(T_cam_ugv0[:3, :3], T_cam_ugv0[:3, 3])
    proj, _ = scene.with_camera(T_world_cam).project_corners(np.eye(4))
    return T_world_cam, float(np.sqrt(np.mean(np.sum((proj[use] - mean_px[use]) ** 2, axis=1))))


def mount_offset(T_world_cam: ArrayLike, T_world_mount: ArrayLike) -> tuple[float, float]:
    """How far a camera pose lies from another (both 4x4, camera into F^W): the distance between
    the optical centres (m) and the angle of the rotation from one attitude to the other
    (degrees; from the sine and cosine of the relative rotation, exact near 0 and 180)."""
    a, b = np.asarray(T_world_cam, dtype=float), np.asarray(T_world_mount, dtype=float)
    shift = float(np.linalg.norm(a[:3, 3] - b[:3, 3]))
    R = a[:3, :3].T @ b[:3, :3]
    sin_turn = 0.5 * float(np.linalg.norm([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0],
                                           R[1, 0] - R[0, 1]]))
    cos_turn = 0.5 * (float(np.trace(R)) - 1.0)
    return shift, math.degrees(math.atan2(sin_turn, cos_turn))


class MountToleranceError(CalibrationError):
    """A calibration puts the camera beyond the mount tolerance from the configured mount."""


def check_against_mount(calibration: Calibration, scene: Scene, max_shift_m: float,
                        max_turn_deg: float) -> None:
    """Refuse a calibration that puts the camera farther than ``max_shift_m`` (m) or turned more
    than ``max_turn_deg`` (degrees) from the configured mount (``scene.T_cam_world``); a limit
    of 0 is not checked. A pose whose offset is not finite is refused by either limit.

    The mount is measured to a few centimetres and degrees, so a calibration far from it means
    doubtful detections of the docked UGV (e.g. two corners the network found badly: the 40 px
    gate bounds the corners' pixels, not the depth along the optical axis) or a camera that
    moved since the mount was measured; either way the vehicle must not drive on it.

    Raises:
        MountToleranceError: naming the offset, the limits and what to check.
        CalibrationError: a limit that is negative or not finite.
    """
    for name, limit in (("max_shift_m", max_shift_m), ("max_turn_deg", max_turn_deg)):
        if not (math.isfinite(limit) and limit >= 0):
            raise CalibrationError(f"{name} must be finite and >= 0, got {limit!r}")
    shift, turn = mount_offset(calibration.T_world_cam, invert_transform(scene.T_cam_world))
    if (max_shift_m and not shift <= max_shift_m) or (max_turn_deg and not turn <= max_turn_deg):
        limits = ", ".join(f"{v:g} {unit}" if v else f"no {unit} limit"
                           for v, unit in ((max_shift_m, "m"), (max_turn_deg, "deg")))
        raise MountToleranceError(
            f"calibration refused: it puts the camera {shift:.2f} m and {turn:.1f} deg from the "
            f"configured [mount] (limits {limits}; {calibration.n_corners} corners, fit "
            f"{calibration.reproj_px:.1f} px). The detections of the docked UGV are doubtful, "
            f"or the camera moved: if it did, measure the mount again and update [mount] "
            f"([supervisor] calibration_max_mount_shift_m = 0 skips the distance check, "
            f"calibration_max_mount_turn_deg = 0 the angle check)")
