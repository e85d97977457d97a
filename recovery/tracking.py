"""The adapter between the recovery system and ``estimators/``: trackers from a Scene and Config.

``estimators`` knows nothing of ``recovery``; this is the one place that turns a calibrated
:class:`recovery.geometry.Scene` (its ``corner_camera``) and the configuration into a tracker.
"""

from __future__ import annotations

from typing import Any

from recovery.config import Config
from recovery.geometry import Scene


def tracker_kwargs(config: Config) -> dict[str, Any]:
    """Tracker constructor arguments from ``config`` (noise, tracker, limits sections)."""
    from estimators.base import HALF_TURN_SLIP
    from estimators.motion import MotionModel

    n = config.noise
    motion = MotionModel(accel_sigma=n.accel_sigma, yaw_accel_sigma=n.yaw_accel_sigma,
                         slip_sigma=n.slip_sigma, track_gauge=config.limits.track_gauge,
                         command_timeout_s=config.tracker.command_timeout_s)
    return dict(motion=motion, gate_probability=n.gate_probability,
                max_measurement_age_s=n.max_measurement_age_s,
                max_gap_s=config.tracker.max_gap_s,
                half_turn_slip=HALF_TURN_SLIP if config.tracker.half_turn_by_motion else None)


def make_tracker(kind: str, scene: Scene, config: Config) -> Any:
    """An EKF ("ekf") or GTSAM fixed-lag smoother ("smoother") for ``scene`` and ``config``."""
    from estimators import make_tracker as make

    return make(kind, scene.corner_camera, lag_s=config.tracker.lag_s,
                **tracker_kwargs(config))
