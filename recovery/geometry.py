"""Geometry and frames: rotations, SE(3) transforms, the UGV's corner model, the camera model.

Frames (see docs/architecture.md):
- F^R, robot: origin at the UGV's centre, X starboard, Y forward, Z up.
- F^W, world: F^R while the UGV stands on the hanging frame before it leaves.
- F^C, camera: OpenCV convention, X right, Y down, Z along the optical axis.

Transforms are 4x4 homogeneous matrices named ``T_a_b``: they map points expressed in frame b into
frame a (``p_a = T_a_b @ p_b``). Lengths in metres, angles in radians, image points in pixels.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from estimators.camera import CameraModel, CornerCamera
from recovery.config import CameraConfig, Config, FrameConfig, MountConfig, UgvConfig

FloatArray = NDArray[np.float64]

#: Names of the 4 top-surface corners, in the paper's order.
CORNER_NAMES = ("k1", "k2", "k3", "k4")
#: The 4 edges k1->k2, k2->k3, k3->k4, k4->k1 as index pairs (one PAF of 2 channels each).
EDGES = ((0, 1), (1, 2), (2, 3), (3, 0))


def rot_x(angle: float) -> FloatArray:
    """Rotation by ``angle`` (rad) about X."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(angle: float) -> FloatArray:
    """Rotation by ``angle`` (rad) about Y."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(angle: float) -> FloatArray:
    """Rotation by ``angle`` (rad) about Z."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def euler_zxy_to_matrix(yaw: float, pitch: float, roll: float) -> FloatArray:
    """The paper's attitude: R = Rz(yaw) Rx(pitch) Ry(roll), angles in radians."""
    return rot_z(yaw) @ rot_x(pitch) @ rot_y(roll)


#: cos(pitch) below which :func:`matrix_to_euler_zxy` treats the rotation as gimbal-locked.
GIMBAL_LOCK_COS = math.sqrt(np.finfo(float).eps)


def matrix_to_euler_zxy(R: ArrayLike) -> tuple[float, float, float]:
    """Invert :func:`euler_zxy_to_matrix`: (yaw, pitch, roll) in radians, pitch in [-pi/2, pi/2].

    Expanding Rz(y) Rx(p) Ry(r) gives R[2,1] = sin p, R[2,0] = -cos p sin r, R[2,2] = cos p cos r,
    R[0,1] = -sin y cos p and R[1,1] = cos y cos p, which these atan2 forms invert for cos p > 0.
    The paper prints extraction formulas whose element indices belong to a different product order;
    applied to a Z-X-Y matrix they do not return the angles that built it, so they are not used.
    At pitch = +-pi/2 (gimbal lock) yaw and roll are not separable: roll is set to 0. Near it,
    yaw and roll come from elements of size cos p, so their rounding error grows as eps / cos p,
    while setting roll to 0 errs by about cos p: the switch at cos p = sqrt(eps) (1.5e-8) keeps
    the round trip within ~1e-8 either way.
    """
    m = np.asarray(R, dtype=float)
    pitch = math.atan2(m[2, 1], math.hypot(m[2, 0], m[2, 2]))
    if math.hypot(m[0, 1], m[1, 1]) < GIMBAL_LOCK_COS:
        return math.atan2(m[1, 0], m[0, 0]), pitch, 0.0
    yaw = math.atan2(-m[0, 1], m[1, 1])
    roll = math.atan2(-m[2, 0], m[2, 2])
    return yaw, pitch, roll


def make_transform(R: ArrayLike, t: ArrayLike) -> FloatArray:
    """4x4 transform from a 3x3 rotation and a translation (m)."""
    T = np.eye(4)
    T[:3, :3] = np.asarray(R, dtype=float)
    T[:3, 3] = np.asarray(t, dtype=float).reshape(3)
    return T


def invert_transform(T: ArrayLike) -> FloatArray:
    """Inverse of a rigid 4x4 transform (``T_b_a`` from ``T_a_b``)."""
    m = np.asarray(T, dtype=float)
    R, t = m[:3, :3], m[:3, 3]
    return make_transform(R.T, -R.T @ t)


def transform_points(T: ArrayLike, points: ArrayLike) -> FloatArray:
    """Apply a 4x4 transform to (N, 3) points."""
    m = np.asarray(T, dtype=float)
    p = np.asarray(points, dtype=float).reshape(-1, 3)
    return p @ m[:3, :3].T + m[:3, 3]


def planar_pose(x: float, y: float, yaw: float, z: float) -> FloatArray:
    """``T_world_ugv`` of a UGV standing level at (x, y, z) m with heading ``yaw`` rad about Z."""
    return make_transform(rot_z(yaw), (x, y, z))


def ugv_corners(ugv: UgvConfig) -> FloatArray:
    """The 4 top-surface corners k1..k4 in F^R, (4, 3) metres, in the paper's order."""
    w, half_len, h = ugv.width / 2, ugv.length / 2, ugv.height / 2
    return np.array([[-w, half_len, h], [-w, -half_len, h], [w, -half_len, h], [w, half_len, h]])


def ground_z(ugv: UgvConfig, frame: FrameConfig) -> float:
    """World z of the ground around the hanging frame: -(H/2 + frame height), metres."""
    return -(ugv.height / 2 + frame.height)


def on_frame(x: ArrayLike, y: ArrayLike, frame: FrameConfig) -> NDArray[np.bool_] | bool:
    """Whether a UGV centre at world (x, y) stands on the hanging frame (inside its footprint)."""
    inside = (np.abs(np.asarray(x)) <= frame.width / 2) \
        & (np.abs(np.asarray(y)) <= frame.length / 2)
    return bool(inside) if np.ndim(inside) == 0 else inside


def ugv_centre_z(x: ArrayLike, y: ArrayLike, frame: FrameConfig) -> FloatArray | float:
    """World z of the UGV's centre at (x, y): 0 on the frame, -frame.height on the ground (m).

    F^W is calibrated with the UGV standing on the frame, so its centre is at z = 0 there. The
    climb onto the 5 cm frame is modelled as a step at the frame's edge.
    """
    z = np.where(on_frame(x, y, frame), 0.0, -frame.height)
    return float(z) if np.ndim(z) == 0 else z


def camera_pose_from_mount(mount: MountConfig) -> FloatArray:
    """``T_world_cam`` of a camera mounted as configured.

    With yaw = pitch = roll = 0 the optical axis looks along world +Y, image right is world +X and
    image down is world -Z. Pitch tilts the axis down, yaw turns it about world Z (to port, +),
    roll turns the image about the optical axis.
    """
    # Camera axes (x right, y down, z forward) in world coordinates at zero attitude.
    base = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
    R = (rot_z(math.radians(mount.yaw_deg)) @ rot_x(-math.radians(mount.pitch_down_deg)) @ base
         @ rot_z(math.radians(mount.roll_deg)))
    return make_transform(R, (mount.x, mount.y, mount.z))


def world_from_initial_pose(R0: ArrayLike, T0: ArrayLike) -> FloatArray:
    """The paper's calibration: ``T_world_cam`` from the UGV's initial pose in F^C.

    (R0, T0) is the PnP pose of F^R in F^C while the UGV stands on the frame; F^W is that F^R, so
    R_c = R0^T and T_c = -R0^T T0 place the camera in the world.
    """
    R0 = np.asarray(R0, dtype=float)
    T0 = np.asarray(T0, dtype=float).reshape(3)
    return make_transform(R0.T, -R0.T @ T0)


def ugv_pose_in_world(T_world_cam: ArrayLike, R: ArrayLike, T: ArrayLike) -> FloatArray:
    """The paper's R_w = R_c R, T_w = T_c + R_c T: a PnP pose (R, T) of F^R in F^C, in F^W."""
    Tw = np.asarray(T_world_cam, dtype=float)
    Rc, Tc = Tw[:3, :3], Tw[:3, 3]
    return make_transform(Rc @ np.asarray(R, dtype=float),
                          Tc + Rc @ np.asarray(T, dtype=float).reshape(3))


def camera_model(camera: CameraConfig) -> CameraModel:
    """The configured camera (``[camera]``: intrinsics in pixels at ``width`` x ``height``, the
    OpenCV distortion and its model) as the project's one :class:`estimators.camera.CameraModel`."""
    K = np.array([[camera.fx, 0.0, camera.cx], [0.0, camera.fy, camera.cy], [0.0, 0.0, 1.0]])
    return CameraModel(K=K, distortion=np.asarray(camera.distortion, dtype=float),
                       width=camera.width, height=camera.height, model=camera.model)


@dataclass(frozen=True)
class Scene:
    """The fixed geometry of one setup: UGV corner model, camera model and ``T_cam_world``.

    ``corner_camera`` is the same setup as the trackers' :class:`estimators.camera.CornerCamera`
    (the UGV level on the ground or on the hanging frame); every projection goes through it.
    """

    corners_ugv: FloatArray
    camera: CameraModel
    T_cam_world: FloatArray
    ugv: UgvConfig
    frame: FrameConfig
    corner_camera: CornerCamera = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "corner_camera", CornerCamera(
            camera=self.camera, T_cam_world=np.asarray(self.T_cam_world, dtype=float),
            corners_ugv=self.corners_ugv, frame_half_width=self.frame.width / 2,
            frame_half_length=self.frame.length / 2, frame_height=self.frame.height))

    @classmethod
    def from_config(cls, config: Config, T_world_cam: ArrayLike | None = None) -> Scene:
        """From the configured mount, or from a calibrated ``T_world_cam``."""
        Twc = camera_pose_from_mount(config.mount) if T_world_cam is None else np.asarray(
            T_world_cam, dtype=float)
        return cls(corners_ugv=ugv_corners(config.ugv), camera=camera_model(config.camera),
                   T_cam_world=invert_transform(Twc), ugv=config.ugv, frame=config.frame)

    def with_camera(self, T_world_cam: ArrayLike) -> Scene:
        """The same setup with the camera at ``T_world_cam`` (4x4, camera into F^W; e.g. a
        calibration's)."""
        return replace(self, T_cam_world=invert_transform(np.asarray(T_world_cam, dtype=float)))

    def ugv_pose(self, x: float, y: float, yaw: float) -> FloatArray:
        """``T_world_ugv`` on the ground or the frame at (x, y) m, heading ``yaw`` rad."""
        return planar_pose(x, y, yaw, ugv_centre_z(x, y, self.frame))

    def project_corners(self, T_world_ugv: ArrayLike) -> tuple[FloatArray, NDArray[np.bool_]]:
        """Pixels (4, 2) of k1..k4 for a UGV pose in F^W, and which of them lie in front."""
        return self.corner_camera.project_pose(T_world_ugv)
