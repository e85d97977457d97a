"""The default test camera and UGV, from explicit numbers (no dependency on ``recovery``).

Camera: fx = fy = 480, cx = 320, cy = 180, 640 x 360, distortion (-0.05, 0.01, 0, 0, 0); optical
centre at world (0, -2.0, 1.435) looking along +Y, pitched 24 deg down. UGV 0.72 L x 0.48 W x
0.23 H, corners k1..k4 in the paper's order; hanging frame 0.90 x 0.65 x 0.05 m.
"""

from __future__ import annotations

import math

import numpy as np

from estimators.camera import CameraModel, CornerCamera

L, W, H = 0.72, 0.48, 0.23


def default_camera(dist: tuple[float, ...] = (-0.05, 0.01, 0.0, 0.0, 0.0)) -> CornerCamera:
    K = np.array([[480.0, 0.0, 320.0], [0.0, 480.0, 180.0], [0.0, 0.0, 1.0]])
    pitch = math.radians(24.0)
    base = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])  # cam axes in world
    c, s = math.cos(-pitch), math.sin(-pitch)
    rx = np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])
    R_wc = rx @ base
    T_wc = np.eye(4)
    T_wc[:3, :3] = R_wc
    T_wc[:3, 3] = (0.0, -2.0, 1.435)
    T_cw = np.eye(4)
    T_cw[:3, :3] = R_wc.T
    T_cw[:3, 3] = -R_wc.T @ T_wc[:3, 3]
    corners = np.array([[-W / 2, L / 2, H / 2], [-W / 2, -L / 2, H / 2],
                        [W / 2, -L / 2, H / 2], [W / 2, L / 2, H / 2]])
    lens = CameraModel(K=K, distortion=np.array(dist), width=640, height=360)
    return CornerCamera(camera=lens, T_cam_world=T_cw, corners_ugv=corners,
                        frame_half_width=0.65 / 2, frame_half_length=0.90 / 2, frame_height=0.05)


def straight_drive(n: int = 90, rate_hz: float = 30.0, x0: float = 0.3, y0: float = 4.0,
                   v: float = 0.4, w: float = 0.2):
    """Times (n,) and 7-states of a noise-free arc drive towards the camera (yaw ~ pi)."""
    from estimators.motion import MotionModel
    m = MotionModel()
    times = np.arange(n) / rate_hz
    states = np.empty((n, 7))
    states[0] = (x0, y0, math.pi - 0.2, v, w, 1.0, 1.0)
    for k in range(1, n):
        states[k] = m.step(states[k - 1], times[k] - times[k - 1], None)[0]
    return times, states


def noisy_corners(cam: CornerCamera, state, rng, sigma: float = 2.2):
    """Pixels (4, 2) with Gaussian noise, and the visible mask (in front and in the image)."""
    px, _, front = cam.project(float(state[0]), float(state[1]), float(state[2]))
    vis = front & cam.in_image(px, 2.0)
    return px + sigma * rng.standard_normal((4, 2)), vis
