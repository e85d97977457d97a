"""Measurement models on the 7-D state of :mod:`estimators.motion`, their Jacobians and gating.

- Corner pixels (tightly coupled): each visible corner k1..k4 gives 2 rows, its pixel through the
  camera's intrinsics and distortion (:class:`estimators.camera.CornerCamera`); 1 to 4 corners.
- Pose (x, y, yaw) in F^W with a 3x3 covariance, e.g. from a PnP solve; the yaw residual is
  wrapped to (-pi, pi].

Gating is chi-square: each corner alone (2 degrees of freedom) against its own innovation
covariance, then the surviving corners together (2 per corner); a pose measurement as a whole (3).

A corner set that no ground-plane pose fits to its nominal noise (a far sliver whose short side
is a few pixels off, a camera calibrated a degree off) fails the whole-measurement gate at every
frame, however well it agrees with the track: the part of its NIS that no state can explain, its
own fit's squared residual over sigma^2, stays above the gate. A track started from such a set
would then reject every later frame of the same UGV (the start takes fits up to 4 sigma RMS).
So a set whose corners each pass alone but which fails together is gated once more with its
noise scaled by its own fit's variance factor (:func:`misfit_factor`): then its misfit part is
its residual degrees of freedom, and the gate tests what it is for, whether the track agrees
with the pose the corners show. A set that passes at the nominal noise is never rescaled (and
pays no extra solve), and single corners are always judged at the nominal noise (an outlier
corner is still dropped, not diluted).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.stats import chi2

from estimators.angles import wrap_angle
from estimators.camera import CornerCamera
from estimators.ground import NoGroundIntersection, solve_ground_pose, variance_factor
from estimators.motion import IYAW, STATE_DIM

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

#: The misfit rescale takes corner sets whose ground-plane fit is within this many sigmas (RMS
#: px over the largest sigma): the sets a track may start from (:class:`estimators.base.Tracker`).
MAX_MISFIT_RMS_SIGMAS = 4.0


def chi2_gates(probability: float, max_dof: int = 8) -> FloatArray:
    """Chi-square thresholds for 0..max_dof degrees of freedom at ``probability`` (index = dof)."""
    if not 0.0 < probability < 1.0:
        raise ValueError(f"gate_probability: must be in (0, 1), got {probability!r}")
    gates = np.full(max_dof + 1, np.inf)
    gates[1:] = chi2.ppf(probability, np.arange(1, max_dof + 1))
    return gates


# ------------------------------------------------------------------------------ input checks
def check_time(t: float, name: str = "t") -> float:
    """A finite time stamp in seconds, or ValueError."""
    try:
        tf = float(t)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected a time in seconds, got {t!r}") from None
    if not math.isfinite(tf):
        raise ValueError(f"{name}: must be finite, got {t!r}")
    return tf


def check_corners(pixels: ArrayLike, visible: ArrayLike, sigma_px: ArrayLike
                  ) -> tuple[FloatArray, BoolArray, FloatArray]:
    """Validate a corner measurement: pixels (4, 2), visible (4,) bool, sigma_px scalar or (4,).

    Pixels of invisible corners may be anything (NaN included); visible ones must be finite.
    Returns (pixels, visible, sigma (4,)).
    """
    px = np.asarray(pixels, dtype=float)
    if px.shape != (4, 2):
        raise ValueError(f"update_corners: pixels must have shape (4, 2), got {px.shape}")
    vis = np.asarray(visible)
    if vis.shape != (4,) or vis.dtype != np.bool_:
        raise ValueError(f"update_corners: visible must be a (4,) bool array, got {vis!r}")
    if not np.all(np.isfinite(px[vis])):
        raise ValueError(f"update_corners: visible corner pixels must be finite, got {px.tolist()}")
    sig = np.asarray(sigma_px, dtype=float)
    if sig.shape == ():
        sig = np.full(4, float(sig))
    elif sig.shape != (4,):
        raise ValueError(f"update_corners: sigma_px must be a scalar or (4,), got {sigma_px!r}")
    if not np.all(np.isfinite(sig)) or np.any(sig <= 0):
        raise ValueError(f"update_corners: sigma_px must be finite and > 0, got {sigma_px!r}")
    return px, vis.copy(), sig


def check_pose(pose_xy_yaw: ArrayLike, cov: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Validate a pose measurement (3,) and its 3x3 covariance (symmetric positive definite)."""
    z = np.asarray(pose_xy_yaw, dtype=float)
    if z.shape != (3,) or not np.all(np.isfinite(z)):
        raise ValueError(f"update_pose: pose_xy_yaw must be 3 finite numbers, got {pose_xy_yaw!r}")
    R = np.asarray(cov, dtype=float)
    if R.shape != (3, 3) or not np.all(np.isfinite(R)):
        raise ValueError(f"update_pose: cov must be a finite 3x3 matrix, got {cov!r}")
    if not np.allclose(R, R.T, rtol=1e-6, atol=1e-12):
        raise ValueError("update_pose: cov must be symmetric")
    R = 0.5 * (R + R.T)
    if np.linalg.eigvalsh(R)[0] <= 0:
        raise ValueError("update_pose: cov must be positive definite")
    return z, R


def check_track_speeds(v_left: float, v_right: float) -> tuple[float, float]:
    """Finite track speeds (m/s), or ValueError."""
    out = []
    for name, v in (("v_left", v_left), ("v_right", v_right)):
        try:
            f = float(v)
        except (TypeError, ValueError):
            raise ValueError(f"update_control: {name} must be a number, got {v!r}") from None
        if not math.isfinite(f):
            raise ValueError(f"update_control: {name} must be finite, got {v!r}")
        out.append(f)
    return out[0], out[1]


# ------------------------------------------------------------------------------ corner model
def corner_model(camera: CornerCamera, x: FloatArray) -> tuple[FloatArray, FloatArray, BoolArray]:
    """Predicted pixels (4, 2), Jacobians (4, 2, STATE_DIM) and in-front flags at state x.

    Corners behind the camera get NaN pixels and zero Jacobians.
    """
    px = np.full((4, 2), np.nan)
    H = np.zeros((4, 2, STATE_DIM))
    front = np.zeros(4, dtype=bool)
    xs, ys, yaw = float(x[0]), float(x[1]), float(x[IYAW])
    for j in range(4):
        res = camera.project_one(j, xs, ys, yaw)
        if res is None:
            continue
        u, v, J = res
        px[j] = u, v
        H[j, 0, :3] = J[:3]
        H[j, 1, :3] = J[3:]
        front[j] = True
    return px, H, front


@dataclass(frozen=True)
class CornerGate:
    """Result of gating a corner measurement against a prior (x, P).

    Attributes:
        used: (4,) corners that pass the single-corner gate (and were visible and in front).
        corner_nis: (4,) each visible corner's NIS alone (NaN where not visible).
        rejected: visible corners rejected by the single-corner gate (or behind the camera).
        nis: NIS of the used corners together (NaN if none).
        dof: 2 * number of used corners.
        accepted: the whole measurement passed its gate (and at least one corner was used).
        innovation, H, R: stacked residual (2m,), Jacobian (2m, 7), noise (2m, 2m) of the used.
        noise_scale: the factor on the given per-axis sigma that R and the gates used (1, or
            the square root of :func:`misfit_factor` where the set passed only so).
    """

    used: BoolArray
    corner_nis: FloatArray
    rejected: int
    nis: float
    dof: int
    accepted: bool
    innovation: FloatArray
    H: FloatArray
    R: FloatArray
    noise_scale: float = 1.0


def gate_corners(camera: CornerCamera, x: FloatArray, P: FloatArray, pixels: FloatArray,
                 visible: BoolArray, sigma: FloatArray, gates: FloatArray,
                 rescale_misfit: bool = True) -> CornerGate:
    """Chi-square gate each visible corner, then the survivors together (see module docstring).

    With ``rescale_misfit``, a set of at least 3 corners that each pass alone but fail together
    is gated again with its sigma scaled by the square root of its own ground-plane fit's
    variance factor (:func:`estimators.ground.variance_factor`, the fit within
    :data:`MAX_MISFIT_RMS_SIGMAS` of the largest sigma), and that result kept if it passes.

    The per-corner part is scalar Python (4 corners of 2x2 algebra are cheaper so than numpy's
    per-call overhead); only x, y, yaw enter the corner model.
    """
    g = _gate_corners(camera, x, P, pixels, visible, sigma, gates)
    if g.accepted or g.dof == 0 or g.rejected or not rescale_misfit or visible.sum() < 3:
        return g   # single corners are judged at the nominal noise: only a set is rescaled
    k = misfit_factor(camera, pixels, visible, float(sigma[visible].max()))
    if not k > 1.0:
        return g
    scale = math.sqrt(k)
    wide = _gate_corners(camera, x, P, pixels, visible, sigma * scale, gates)
    return replace(wide, noise_scale=scale) if wide.accepted else g


def misfit_factor(camera: CornerCamera, pixels: FloatArray, visible: BoolArray,
                  sigma_px: float) -> float:
    """The variance factor (>= 1) of the corners' best ground-plane fit at ``sigma_px``; 1 when
    there is no fit or it is worse than :data:`MAX_MISFIT_RMS_SIGMAS` (a set no track could
    start from, left to the nominal gate)."""
    try:
        fit = solve_ground_pose(camera, pixels, visible, sigma_px)
    except NoGroundIntersection:
        return 1.0
    if fit is None or fit.rms_px > MAX_MISFIT_RMS_SIGMAS * sigma_px:
        return 1.0
    return variance_factor(fit.rms_px, fit.n_corners, 3, sigma_px)


def _gate_corners(camera: CornerCamera, x: FloatArray, P: FloatArray, pixels: FloatArray,
                  visible: BoolArray, sigma: FloatArray, gates: FloatArray) -> CornerGate:
    xs, ys, yaw = float(x[0]), float(x[1]), float(x[IYAW])
    p = P[:3, :3].tolist()
    gate2 = float(gates[2])
    corner_nis = [math.nan] * 4
    used = [False] * 4
    rows: list[tuple[float, ...]] = []
    resid: list[float] = []
    var: list[float] = []
    n_vis = 0
    for j in range(4):
        if not visible[j]:
            continue
        n_vis += 1
        res = camera.project_one(j, xs, ys, yaw)
        if res is None:
            continue
        u, v, J = res
        a0, a1, a2, b0, b1, b2 = J
        # H P H^T for the 2x3 Jacobian rows a and b
        pa = [p[i][0] * a0 + p[i][1] * a1 + p[i][2] * a2 for i in range(3)]
        pb = [p[i][0] * b0 + p[i][1] * b1 + p[i][2] * b2 for i in range(3)]
        s2 = float(sigma[j]) ** 2
        saa = a0 * pa[0] + a1 * pa[1] + a2 * pa[2] + s2
        sab = b0 * pa[0] + b1 * pa[1] + b2 * pa[2]
        sbb = b0 * pb[0] + b1 * pb[1] + b2 * pb[2] + s2
        r0 = float(pixels[j, 0]) - u
        r1 = float(pixels[j, 1]) - v
        d = (sbb * r0 * r0 - 2.0 * sab * r0 * r1 + saa * r1 * r1) / (saa * sbb - sab * sab)
        corner_nis[j] = d
        if d <= gate2:
            used[j] = True
            rows.append((a0, a1, a2))
            rows.append((b0, b1, b2))
            resid.extend((r0, r1))
            var.extend((s2, s2))
    used_arr = np.array(used)
    m = len(resid) // 2
    rejected = n_vis - m
    if m == 0:
        return CornerGate(used_arr, np.array(corner_nis), rejected, math.nan, 0, False,
                          np.zeros(0), np.zeros((0, STATE_DIM)), np.zeros((0, 0)))
    H = np.zeros((2 * m, STATE_DIM))
    H[:, :3] = rows
    y = np.array(resid)
    R = np.diag(var)
    H3 = H[:, :3]
    S = H3 @ P[:3, :3] @ H3.T + R
    nis = float(y @ np.linalg.solve(S, y))
    return CornerGate(used_arr, np.array(corner_nis), rejected, nis, 2 * m,
                      nis <= gates[2 * m], y, H, R)


# -------------------------------------------------------------------------------- pose model
POSE_H = np.zeros((3, STATE_DIM))
POSE_H[0, 0] = POSE_H[1, 1] = POSE_H[2, IYAW] = 1.0
POSE_H.setflags(write=False)


def pose_residual(z: FloatArray, hx: FloatArray) -> FloatArray:
    """Pose residual z - h(x) with the yaw difference wrapped to (-pi, pi]."""
    r = np.asarray(z, dtype=float) - np.asarray(hx, dtype=float)
    r[2] = wrap_angle(float(r[2]))
    return r


def pose_nis(x: FloatArray, P: FloatArray, z: FloatArray, R: FloatArray) -> float:
    """NIS of a pose measurement against the prior (x, P)."""
    y = pose_residual(z, POSE_H @ x)
    S = POSE_H @ P @ POSE_H.T + R
    return float(y @ np.linalg.solve(S, y))
