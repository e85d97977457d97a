"""The adapter between the recovery system and ``estimators/``: trackers from a Scene and Config.

``estimators`` knows nothing of ``recovery``; this is the one place that turns a calibrated
:class:`recovery.geometry.Scene` and the configuration into its camera description and tracker.
"""

from __future__ import annotations

from typing import Any

from recovery.config import Config
from recovery.geometry import Scene


def corner_camera_from_scene(scene: Scene) -> Any:
    """The estimators' :class:`estimators.camera.CornerCamera` for a (calibrated) ``Scene``."""
    from estimators.camera import CornerCamera

    return CornerCamera(K=scene.camera.K, dist=scene.camera.distortion,
                        T_cam_world=scene.T_cam_world, corners_ugv=scene.corners_ugv,
                        frame_half_width=scene.frame.width / 2,
                        frame_half_length=scene.frame.length / 2,
                        frame_height=scene.frame.height,
                        width=scene.camera.width, height=scene.camera.height,
                        model=scene.camera.model)


def tracker_kwargs(config: Config) -> dict[str, Any]:
    """Tracker constructor arguments from ``config`` (noise, tracker, limits sections)."""
    from estimators.motion import MotionModel

    n = config.noise
    motion = MotionModel(accel_sigma=n.accel_sigma, yaw_accel_sigma=n.yaw_accel_sigma,
                         slip_sigma=n.slip_sigma, track_gauge=config.limits.track_gauge,
                         command_timeout_s=config.tracker.command_timeout_s)
    return dict(motion=motion, gate_probability=n.gate_probability,
                max_measurement_age_s=n.max_measurement_age_s,
                max_gap_s=config.tracker.max_gap_s)


def make_tracker(kind: str, scene: Scene, config: Config) -> Any:
    """An EKF ("ekf") or GTSAM fixed-lag smoother ("smoother") for ``scene`` and ``config``."""
    from estimators import make_tracker as make

    return make(kind, corner_camera_from_scene(scene), lag_s=config.tracker.lag_s,
                **tracker_kwargs(config))
