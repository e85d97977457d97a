"""State estimation on the ground plane: motion and measurement models, EKF, fixed-lag smoother.

Imports numpy, scipy, filterpy and gtsam only (never ``recovery`` or ``hil``). The GTSAM smoother
is imported lazily: ``from estimators.smoother import FixedLagSmootherTracker``.
"""

from estimators.base import Tracker
from estimators.camera import CornerCamera
from estimators.ekf import EkfTracker
from estimators.motion import MotionModel
from estimators.types import Estimate, NotInitialisedError, TrackerStats, UpdateOutcome

__all__ = ["CornerCamera", "EkfTracker", "Estimate", "MotionModel", "NotInitialisedError",
           "Tracker", "TrackerStats", "UpdateOutcome", "make_tracker"]


def make_tracker(kind: str, camera: CornerCamera, **kwargs) -> Tracker:
    """``kind`` "ekf" -> :class:`EkfTracker`, "smoother" -> FixedLagSmootherTracker (GTSAM)."""
    if kind == "ekf":
        kwargs.pop("lag_s", None)
        return EkfTracker(camera, **kwargs)
    if kind == "smoother":
        from estimators.smoother import FixedLagSmootherTracker
        return FixedLagSmootherTracker(camera, **kwargs)
    raise ValueError(f"tracker kind: expected 'ekf' or 'smoother', got {kind!r}")
