"""The camera model (:class:`CameraModel`, the one lens of the project) and the corner camera
(:class:`CornerCamera`): projection of the UGV's top corners from a ground-plane state, with
Jacobians.

Frames (as in docs/architecture.md): F^W world (X starboard, Y forward, Z up), F^R robot (origin at
the UGV's centre), F^C camera (OpenCV: X right, Y down, Z along the optical axis). ``T_cam_world``
maps world points into the camera frame. The UGV stands level: its centre is at world z = 0 when
the centre is on the hanging frame's footprint (|x| <= frame_half_width, |y| <= frame_half_length)
and at z = -frame_height elsewhere; roll and pitch are zero. That is the ground-plane and height
constraint, built into the model, so a state (x, y, yaw) fixes all 6 degrees of freedom.

Distortion is OpenCV's: ``model="pinhole"`` takes 4, 5, 8, 12 or 14 coefficients in OpenCV's order
(k1, k2, p1, p2[, k3[, k4, k5, k6[, s1, s2, s3, s4[, tau_x, tau_y]]]]: radial, rational,
tangential, thin prism and tilted sensor), exactly as ``cv2.projectPoints``; ``model="fisheye"``
takes cv2.fisheye's 4 (k1..k4, equidistant). Jacobians are analytic; the step of the height at the
frame's edge has zero derivative almost everywhere and is ignored there.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

#: Points closer to the image plane than this (m, camera z) are treated as not projectable.
MIN_DEPTH = 1e-3
#: Accepted lengths of the pinhole distortion vector (OpenCV's).
PINHOLE_DIST_LENGTHS = (4, 5, 8, 12, 14)
CAMERA_MODELS = ("pinhole", "fisheye")


def _tilt_matrix(tau_x: float, tau_y: float) -> FloatArray:
    """OpenCV's computeTiltProjectionMatrix (the 14-coefficient model's tilted sensor)."""
    cx, sx = math.cos(tau_x), math.sin(tau_x)
    cy, sy = math.cos(tau_y), math.sin(tau_y)
    rot_x = np.array([[1.0, 0.0, 0.0], [0.0, cx, sx], [0.0, -sx, cx]])
    rot_y = np.array([[cy, 0.0, -sy], [0.0, 1.0, 0.0], [sy, 0.0, cy]])
    rxy = rot_y @ rot_x
    proj_z = np.array([[rxy[2, 2], 0.0, -rxy[0, 2]], [0.0, rxy[2, 2], -rxy[1, 2]],
                       [0.0, 0.0, 1.0]])
    return proj_z @ rxy


def distort_points(ab: FloatArray, dist: FloatArray, model: str = "pinhole"
                   ) -> tuple[FloatArray, FloatArray]:
    """OpenCV's lens model: normalised coords (N, 2) -> distorted normalised coords (N, 2) and
    the Jacobian d(out)/d(in) (N, 2, 2). ``dist`` as in :class:`CornerCamera`."""
    ab = np.asarray(ab, dtype=float).reshape(-1, 2)
    a, b = ab[:, 0], ab[:, 1]
    J = np.empty((len(ab), 2, 2))
    if model == "fisheye":
        k1, k2, k3, k4 = (float(v) for v in dist)
        r = np.hypot(a, b)
        th = np.arctan(r)
        t2 = th * th
        thd = th * (1.0 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4))))
        dthd = 1.0 + t2 * (3.0 * k1 + t2 * (5.0 * k2 + t2 * (7.0 * k3 + t2 * 9.0 * k4)))
        small = r < 1e-8
        rs = np.where(small, 1.0, r)
        scale = np.where(small, 1.0, thd / rs)
        # d scale / d r, divided by r (finite at r -> 0: 2 (k1 - 1/3))
        dscale_r = np.where(small, 2.0 * (k1 - 1.0 / 3.0),
                            (dthd / (1.0 + rs * rs) * rs - thd) / (rs * rs * rs))
        out = ab * scale[:, None]
        J[:, 0, 0] = scale + dscale_r * a * a
        J[:, 0, 1] = dscale_r * a * b
        J[:, 1, 0] = J[:, 0, 1]
        J[:, 1, 1] = scale + dscale_r * b * b
        return out, J
    d = np.zeros(14)
    d[:len(dist)] = dist
    k1, k2, p1, p2, k3, k4, k5, k6, s1, s2, s3, s4, tx, ty = d
    r2 = a * a + b * b
    num = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    den = 1.0 + r2 * (k4 + r2 * (k5 + r2 * k6))
    radial = num / den
    dradial = ((k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2)) * den
               - num * (k4 + r2 * (2.0 * k5 + 3.0 * k6 * r2))) / (den * den)  # d radial / d r2
    px_ = s1 + 2.0 * s2 * r2  # d(thin prism x) / d r2
    py_ = s3 + 2.0 * s4 * r2
    xd = a * radial + 2.0 * p1 * a * b + p2 * (r2 + 2.0 * a * a) + r2 * (s1 + s2 * r2)
    yd = b * radial + p1 * (r2 + 2.0 * b * b) + 2.0 * p2 * a * b + r2 * (s3 + s4 * r2)
    J[:, 0, 0] = radial + 2.0 * a * a * dradial + 2.0 * p1 * b + 6.0 * p2 * a + 2.0 * a * px_
    J[:, 0, 1] = 2.0 * a * b * dradial + 2.0 * p1 * a + 2.0 * p2 * b + 2.0 * b * px_
    J[:, 1, 0] = 2.0 * a * b * dradial + 2.0 * p1 * a + 2.0 * p2 * b + 2.0 * a * py_
    J[:, 1, 1] = radial + 2.0 * b * b * dradial + 6.0 * p1 * b + 2.0 * p2 * a + 2.0 * b * py_
    out = np.column_stack((xd, yd))
    if tx != 0.0 or ty != 0.0:
        M = _tilt_matrix(tx, ty)
        v = out @ M[:, :2].T + M[:, 2]
        w = v[:, 2]
        out = v[:, :2] / w[:, None]
        # d(v01 / v2) / d(xd, yd) = (M[:2, :2] - out (x) M[2, :2]) / v2
        Jt = (M[None, :2, :2] - out[:, :, None] * M[None, None, 2, :2]) / w[:, None, None]
        J = Jt @ J
    return out, J


def _frozen(a: ArrayLike, shape: tuple[int, ...], name: str, owner: str) -> FloatArray:
    arr = np.array(a, dtype=float)
    if arr.shape != shape:
        raise ValueError(f"{owner}.{name}: expected shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{owner}.{name}: must be finite, got {arr.tolist()}")
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True)
class CameraModel:
    """The one camera model: intrinsics and OpenCV distortion at ``width`` x ``height`` pixels.

    Every projection of the project goes through it: the renderer's ground truth, the
    detector's expected corners, PnP, the calibration and the trackers (through
    :class:`CornerCamera`). ``model`` "pinhole": ``distortion`` of 4, 5, 8, 12 or 14
    coefficients in OpenCV's order (k1 k2 p1 p2 [k3 [k4 k5 k6 [s1 s2 s3 s4 [tau_x tau_y]]]]),
    exactly ``cv2.projectPoints``; "fisheye": cv2.fisheye's equidistant model, k1..k4. Points
    are in F^C (OpenCV: X right, Y down, Z along the optical axis), metres; pixels use the
    pixel-centre convention of OpenCV.
    """

    K: FloatArray
    distortion: FloatArray
    width: int
    height: int
    model: str = "pinhole"
    _dl: tuple | None = field(init=False, repr=False, compare=False)
    _dfull: tuple = field(init=False, repr=False, compare=False)
    _tilt: tuple | None = field(init=False, repr=False, compare=False)
    _kl: tuple = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        K = _frozen(self.K, (3, 3), "K", "CameraModel")
        if K[0, 0] <= 0 or K[1, 1] <= 0 or K[2, 2] != 1.0 or K[1, 0] != 0 or K[2, 0] != 0 \
                or K[2, 1] != 0:
            raise ValueError(f"CameraModel.K: not an intrinsics matrix: {K.tolist()}")
        if self.model not in CAMERA_MODELS:
            raise ValueError(f"CameraModel.model must be 'pinhole' or 'fisheye', "
                             f"got {self.model!r}")
        n = int(np.size(self.distortion))
        if self.model == "fisheye" and n != 4:
            raise ValueError(f"CameraModel: a fisheye camera needs 4 distortion coefficients "
                             f"(k1..k4), got {n}")
        if self.model == "pinhole" and n not in PINHOLE_DIST_LENGTHS:
            raise ValueError(f"CameraModel: OpenCV's pinhole model takes 4, 5, 8, 12 or 14 "
                             f"distortion coefficients, got {n}")
        if int(self.width) <= 0 or int(self.height) <= 0:
            raise ValueError(f"CameraModel: image size must be > 0, "
                             f"got {self.width}x{self.height}")
        object.__setattr__(self, "K", K)
        object.__setattr__(self, "distortion",
                           _frozen(np.ravel(self.distortion), (n,), "distortion", "CameraModel"))
        object.__setattr__(self, "width", int(self.width))
        object.__setattr__(self, "height", int(self.height))
        # plain-float copies for the scalar path (distort_one)
        simple = self.model == "pinhole" and n <= 5
        object.__setattr__(self, "_dl", tuple(float(v) for v in
                                              np.pad(self.distortion, (0, 5 - n)))
                           if simple else None)
        full = np.zeros(14)
        full[:n] = self.distortion
        object.__setattr__(self, "_dfull", tuple(float(v) for v in full))
        tilted = self.model == "pinhole" and (full[12] != 0.0 or full[13] != 0.0)
        object.__setattr__(self, "_tilt", tuple(float(v) for v in
                                                _tilt_matrix(full[12], full[13]).reshape(-1))
                           if tilted else None)
        object.__setattr__(self, "_kl", (float(K[0, 0]), float(K[0, 1]), float(K[0, 2]),
                                         float(K[1, 1]), float(K[1, 2])))

    @property
    def is_fisheye(self) -> bool:
        return self.model == "fisheye"

    def scaled(self, width: int, height: int) -> CameraModel:
        """The same camera at another image size: fx, cx scale by the width ratio, fy, cy by the
        height ratio (pixel-centre convention: c' = (c + 0.5) s - 0.5); the distortion is
        unchanged (it acts on normalised coordinates)."""
        sx, sy = width / self.width, height / self.height
        K = np.array(self.K)
        K[0, 0] *= sx
        K[0, 1] *= sx
        K[1, 1] *= sy
        K[0, 2] = (K[0, 2] + 0.5) * sx - 0.5
        K[1, 2] = (K[1, 2] + 0.5) * sy - 0.5
        return CameraModel(K=K, distortion=np.array(self.distortion), width=int(width),
                           height=int(height), model=self.model)

    # ------------------------------------------------------------------------------- the lens
    def distort(self, ab: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Normalised coords (N, 2) -> distorted normalised (N, 2) and d(out)/d(in) (N, 2, 2)."""
        return distort_points(np.asarray(ab, dtype=float), self.distortion, self.model)

    def distort_one(self, a: float, b: float
                    ) -> tuple[float, float, float, float, float, float]:
        """Scalar :meth:`distort` of one point: (xd, yd, j00, j01, j10, j11)."""
        if self._dl is not None:  # the 5-coefficient pinhole model, inlined
            k1, k2, p1, p2, k3 = self._dl
            r2 = a * a + b * b
            radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
            dradial = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2)
            j01 = 2.0 * a * b * dradial + 2.0 * p1 * a + 2.0 * p2 * b
            return (a * radial + 2.0 * p1 * a * b + p2 * (r2 + 2.0 * a * a),
                    b * radial + p1 * (r2 + 2.0 * b * b) + 2.0 * p2 * a * b,
                    radial + 2.0 * a * a * dradial + 2.0 * p1 * b + 6.0 * p2 * a, j01, j01,
                    radial + 2.0 * b * b * dradial + 6.0 * p1 * b + 2.0 * p2 * a)
        d = self._dfull
        if self.model == "fisheye":
            k1, k2, k3, k4 = d[:4]
            r = math.hypot(a, b)
            if r < 1e-8:
                return a, b, 1.0, 0.0, 0.0, 1.0
            th = math.atan(r)
            t2 = th * th
            thd = th * (1.0 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4))))
            dthd = 1.0 + t2 * (3.0 * k1 + t2 * (5.0 * k2 + t2 * (7.0 * k3 + t2 * 9.0 * k4)))
            scale = thd / r
            ds = (dthd / (1.0 + r * r) * r - thd) / (r * r * r)
            return (a * scale, b * scale, scale + ds * a * a, ds * a * b, ds * a * b,
                    scale + ds * b * b)
        k1, k2, p1, p2, k3, k4, k5, k6, s1, s2, s3, s4, tx, ty = d
        r2 = a * a + b * b
        num = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        den = 1.0 + r2 * (k4 + r2 * (k5 + r2 * k6))
        radial = num / den
        dradial = ((k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2)) * den
                   - num * (k4 + r2 * (2.0 * k5 + 3.0 * k6 * r2))) / (den * den)
        px_ = s1 + 2.0 * s2 * r2
        py_ = s3 + 2.0 * s4 * r2
        xd = a * radial + 2.0 * p1 * a * b + p2 * (r2 + 2.0 * a * a) + r2 * (s1 + s2 * r2)
        yd = b * radial + p1 * (r2 + 2.0 * b * b) + 2.0 * p2 * a * b + r2 * (s3 + s4 * r2)
        j00 = radial + 2.0 * a * a * dradial + 2.0 * p1 * b + 6.0 * p2 * a + 2.0 * a * px_
        j01 = 2.0 * a * b * dradial + 2.0 * p1 * a + 2.0 * p2 * b + 2.0 * b * px_
        j10 = 2.0 * a * b * dradial + 2.0 * p1 * a + 2.0 * p2 * b + 2.0 * a * py_
        j11 = radial + 2.0 * b * b * dradial + 6.0 * p1 * b + 2.0 * p2 * a + 2.0 * b * py_
        if self._tilt is None:
            return xd, yd, j00, j01, j10, j11
        m00, m01, m02, m10, m11, m12, m20, m21, m22 = self._tilt
        v0 = m00 * xd + m01 * yd + m02
        v1 = m10 * xd + m11 * yd + m12
        w = m20 * xd + m21 * yd + m22
        ox, oy = v0 / w, v1 / w
        t00, t01 = (m00 - ox * m20) / w, (m01 - ox * m21) / w
        t10, t11 = (m10 - oy * m20) / w, (m11 - oy * m21) / w
        return (ox, oy, t00 * j00 + t01 * j10, t00 * j01 + t01 * j11,
                t10 * j00 + t11 * j10, t10 * j01 + t11 * j11)

    def pixel_one(self, a: float, b: float, derivatives: tuple[tuple[float, float], ...]
                  ) -> tuple[float, float, list[tuple[float, float]]]:
        """Scalar projection of one normalised point (a, b) = (X/Z, Y/Z): its pixel (u, v) and,
        for each given derivative (da, db) of (a, b) w.r.t. some parameter, that of (u, v)."""
        xd, yd, j00, j01, j10, j11 = self.distort_one(a, b)
        fx, sk, u0, fy, v0 = self._kl
        out = []
        for da, db in derivatives:
            dxd = j00 * da + j01 * db
            dyd = j10 * da + j11 * db
            out.append((fx * dxd + sk * dyd, fy * dyd))
        return fx * xd + sk * yd + u0, fy * yd + v0, out

    # ----------------------------------------------------------------------------- projection
    def project_with_jacobian(self, points_cam: ArrayLike
                              ) -> tuple[FloatArray, FloatArray, BoolArray]:
        """Project (N, 3) points in F^C (m): pixels (N, 2), d(pixel)/d(point) (N, 2, 3), and
        which lie in front. Points with depth below :data:`MIN_DEPTH` get NaN pixels and zero
        Jacobians, never a mirrored position."""
        p = np.asarray(points_cam, dtype=float).reshape(-1, 3)
        front = p[:, 2] > MIN_DEPTH
        Z = np.where(front, p[:, 2], 1.0)
        ab = p[:, :2] / Z[:, None]
        d, Jd = self.distort(ab)
        K = self.K
        px = np.column_stack((K[0, 0] * d[:, 0] + K[0, 1] * d[:, 1] + K[0, 2],
                              K[1, 1] * d[:, 1] + K[1, 2]))
        # d(ab)/d(p): [[1/Z, 0, -a/Z], [0, 1/Z, -b/Z]]
        Jab = np.zeros((len(p), 2, 3))
        Jab[:, 0, 0] = 1.0 / Z
        Jab[:, 1, 1] = 1.0 / Z
        Jab[:, 0, 2] = -ab[:, 0] / Z
        Jab[:, 1, 2] = -ab[:, 1] / Z
        J = np.einsum("ij,njk,nkl->nil", K[:2, :2], Jd, Jab)
        px[~front] = np.nan
        J[~front] = 0.0
        return px, J, front

    def project(self, points_cam: ArrayLike) -> tuple[FloatArray, BoolArray]:
        """Project (N, 3) points in F^C (m) to (N, 2) pixels; also ``in_front`` (depth above
        :data:`MIN_DEPTH`). Points behind the camera get NaN pixels."""
        px, _, front = self.project_with_jacobian(points_cam)
        return px, front

    def unproject(self, pixels: ArrayLike, iterations: int = 20) -> FloatArray:
        """Undistort (N, 2) pixels to (N, 3) rays in F^C with z = 1 (normalised coordinates),
        by Newton iteration on the distortion (its analytic Jacobian), at most ``iterations``
        steps."""
        px = np.asarray(pixels, dtype=float).reshape(-1, 2)
        K = self.K
        yd = (px[:, 1] - K[1, 2]) / K[1, 1]
        xd = (px[:, 0] - K[0, 2] - K[0, 1] * yd) / K[0, 0]
        target = np.column_stack((xd, yd))
        ab = target.copy()
        for _ in range(iterations):
            d, J = self.distort(ab)
            err = target - d
            det = J[:, 0, 0] * J[:, 1, 1] - J[:, 0, 1] * J[:, 1, 0]
            ok = np.abs(det) > 1e-12
            det = np.where(ok, det, 1.0)
            step = np.column_stack((J[:, 1, 1] * err[:, 0] - J[:, 0, 1] * err[:, 1],
                                    -J[:, 1, 0] * err[:, 0] + J[:, 0, 0] * err[:, 1]))
            step /= det[:, None]
            ab = ab + np.where(ok[:, None], step, err)
            if np.max(np.abs(err), initial=0.0) < 1e-14:
                break
        return np.column_stack((ab, np.ones(len(ab))))

    def pnp_inputs(self, pixels: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        """``(image_points (N, 1, 2), K, distortion)`` for cv2.solvePnP* (pinhole-only OpenCV
        functions): the pixels and the camera as they are for a pinhole camera; for a fisheye
        camera the pixels undistorted to the ideal pinhole image of the same K, and no
        distortion."""
        px = np.asarray(pixels, dtype=float).reshape(-1, 2)
        if not self.is_fisheye:
            return px.reshape(-1, 1, 2), np.array(self.K), np.array(self.distortion)
        rays = self.unproject(px)
        ideal = rays[:, :2] @ self.K[:2, :2].T + self.K[:2, 2]
        return ideal.reshape(-1, 1, 2), np.array(self.K), np.zeros(5)

    def in_image(self, pixels: ArrayLike, margin: float = 0.0) -> BoolArray:
        """Whether (N, 2) pixels lie inside the image, at least ``margin`` px from its border."""
        px = np.asarray(pixels, dtype=float).reshape(-1, 2)
        with np.errstate(invalid="ignore"):
            return ((px[:, 0] >= margin) & (px[:, 0] <= self.width - 1 - margin)
                    & (px[:, 1] >= margin) & (px[:, 1] <= self.height - 1 - margin))


@dataclass(frozen=True)
class CornerCamera:
    """A fixed camera looking at the UGV's 4 top-surface corners, for ground-plane states.

    Attributes:
        camera: the lens and image (:class:`CameraModel`); all projection goes through it.
        T_cam_world: 4x4 rigid transform mapping world points (m) into the camera frame.
        corners_ugv: (4, 3) corners k1..k4 in F^R, metres.
        frame_half_width: half the hanging frame's extent along world X, m.
        frame_half_length: half its extent along world Y, m.
        frame_height: how much higher the UGV's centre stands on the frame than on the ground, m.
    """

    camera: CameraModel
    T_cam_world: FloatArray
    corners_ugv: FloatArray
    frame_half_width: float
    frame_half_length: float
    frame_height: float
    _R: FloatArray = field(init=False, repr=False, compare=False)
    _t: FloatArray = field(init=False, repr=False, compare=False)
    _Rl: tuple = field(init=False, repr=False, compare=False)
    _tl: tuple = field(init=False, repr=False, compare=False)
    _cl: tuple = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not isinstance(self.camera, CameraModel):
            raise TypeError(f"CornerCamera.camera: a CameraModel, got {type(self.camera)!r}")
        T = _frozen(self.T_cam_world, (4, 4), "T_cam_world", "CornerCamera")
        R = T[:3, :3]
        if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0 \
                or not np.allclose(T[3], (0, 0, 0, 1)):
            raise ValueError("CornerCamera.T_cam_world: not a rigid transform")
        for name in ("frame_half_width", "frame_half_length", "frame_height"):
            value = getattr(self, name)
            if not math.isfinite(value) or value < 0:
                raise ValueError(f"CornerCamera.{name}: must be finite and >= 0, got {value!r}")
        object.__setattr__(self, "T_cam_world", T)
        object.__setattr__(self, "corners_ugv",
                           _frozen(self.corners_ugv, (4, 3), "corners_ugv", "CornerCamera"))
        object.__setattr__(self, "_R", R)
        object.__setattr__(self, "_t", T[:3, 3])
        object.__setattr__(self, "_Rl", tuple(float(v) for v in R.reshape(-1)))
        object.__setattr__(self, "_tl", tuple(float(v) for v in T[:3, 3]))
        object.__setattr__(self, "_cl", tuple(tuple(float(v) for v in row)
                                              for row in self.corners_ugv))

    # ----------------------------------------------------------------------------------- heights
    def centre_z(self, x: float, y: float) -> float:
        """World z of the UGV's centre at (x, y), m: 0 on the frame's footprint, else
        -frame_height."""
        if abs(x) <= self.frame_half_width and abs(y) <= self.frame_half_length:
            return 0.0
        return -self.frame_height

    def T_world_ugv(self, x: float, y: float, yaw: float) -> FloatArray:
        """4x4 pose of the level UGV at (x, y) m, heading yaw rad, at the height rule's z."""
        c, s = math.cos(yaw), math.sin(yaw)
        T = np.eye(4)
        T[:2, :2] = ((c, -s), (s, c))
        T[:3, 3] = (x, y, self.centre_z(x, y))
        return T

    # -------------------------------------------------------------------------------- projection
    def corners_cam(self, x: float, y: float, yaw: float) -> tuple[FloatArray, FloatArray]:
        """Corners in F^C (4, 3) m, and their derivative w.r.t. yaw (4, 3)."""
        c, s = math.cos(yaw), math.sin(yaw)
        cu = self.corners_ugv
        rx = c * cu[:, 0] - s * cu[:, 1]
        ry = s * cu[:, 0] + c * cu[:, 1]
        pw = np.column_stack((x + rx, y + ry, self.centre_z(x, y) + cu[:, 2]))
        dpw = np.column_stack((-ry, rx, np.zeros(4)))
        return pw @ self._R.T + self._t, dpw @ self._R.T

    def project(self, x: float, y: float, yaw: float) -> tuple[FloatArray, FloatArray, BoolArray]:
        """Pixels of k1..k4 for the state (x, y, yaw), the Jacobian (4, 2, 3) w.r.t. (x, y, yaw),
        and which corners lie in front of the camera (others: NaN pixels, zero Jacobian)."""
        pc, dpc = self.corners_cam(x, y, yaw)
        px, Jp, front = self.camera.project_with_jacobian(pc)
        # d p_cam / d(x, y, yaw): columns R[:, 0], R[:, 1], dpc
        Jstate = np.empty((4, 2, 3))
        Jstate[:, :, 0] = Jp @ self._R[:, 0]
        Jstate[:, :, 1] = Jp @ self._R[:, 1]
        Jstate[:, :, 2] = np.einsum("nij,nj->ni", Jp, dpc)
        return px, Jstate, front

    def project_one(self, j: int, x: float, y: float, yaw: float
                    ) -> tuple[float, float, tuple[float, ...]] | None:
        """Pixel (u, v) of corner j and its Jacobian w.r.t. (x, y, yaw) as a flat 6-tuple
        (du/dx, du/dy, du/dyaw, dv/dx, dv/dy, dv/dyaw); None if behind the camera.

        Scalar code path of :meth:`project` for one corner (the smoother's factors call it
        often); the two agree to rounding.
        """
        R = self._Rl
        t = self._tl
        cx_, cy_, cz_ = self._cl[j]
        c, s = math.cos(yaw), math.sin(yaw)
        rx = c * cx_ - s * cy_
        ry = s * cx_ + c * cy_
        wx, wy, wz = x + rx, y + ry, self.centre_z(x, y) + cz_
        X = R[0] * wx + R[1] * wy + R[2] * wz + t[0]
        Y = R[3] * wx + R[4] * wy + R[5] * wz + t[1]
        Z = R[6] * wx + R[7] * wy + R[8] * wz + t[2]
        if Z <= MIN_DEPTH:
            return None
        # derivative of the camera point w.r.t. x, y, yaw (world derivative: (1,0,0), (0,1,0),
        # (-ry, rx, 0))
        dX = (R[0], R[1], -R[0] * ry + R[1] * rx)
        dY = (R[3], R[4], -R[3] * ry + R[4] * rx)
        dZ = (R[6], R[7], -R[6] * ry + R[7] * rx)
        iz = 1.0 / Z
        a, b = X * iz, Y * iz
        u, v, out = self.camera.pixel_one(a, b, tuple(
            ((dX[i] - a * dZ[i]) * iz, (dY[i] - b * dZ[i]) * iz) for i in range(3)))
        return u, v, (out[0][0], out[1][0], out[2][0], out[0][1], out[1][1], out[2][1])

    def camera_centre_world(self) -> FloatArray:
        """The optical centre in F^W, metres."""
        return -self._R.T @ self._t

    def rays_world(self, pixels: ArrayLike) -> FloatArray:
        """Unit-free ray directions (N, 3) in F^W through the given pixels."""
        return self.camera.unproject(pixels) @ self._R

    def in_image(self, pixels: ArrayLike, margin: float = 0.0) -> BoolArray:
        """Whether (N, 2) pixels lie inside the image, at least ``margin`` px from its border."""
        return self.camera.in_image(pixels, margin)

    def project_pose(self, T_world_ugv: ArrayLike) -> tuple[FloatArray, BoolArray]:
        """Pixels (4, 2) of k1..k4 for any 6-DoF UGV pose in F^W, and which lie in front."""
        T = np.asarray(T_world_ugv, dtype=float)
        pw = self.corners_ugv @ T[:3, :3].T + T[:3, 3]
        return self.camera.project(pw @ self._R.T + self._t)
