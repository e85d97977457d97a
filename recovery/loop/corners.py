"""A detection's corners into the tracker: the tightly coupled corner update and its outcome.

The measurement strings (what :meth:`recovery.system.RecoverySystem.observe` returns): "none"
(nothing seen), "too few corners" (under ``MIN_TRACKED_CORNERS`` visible), "corners" (accepted),
"restarted" (accepted, the track restarted after a gap), or the tracker's rejection reason
("too old", a gate, ...).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

#: visible corners a detection needs to update the track (two pixels fix position and yaw with
#: the ground-plane constraint)
MIN_TRACKED_CORNERS = 2


def update_tracker(tracker: Any, t: float, px: np.ndarray, visible: np.ndarray,
                   sigma_px: float) -> tuple[str, dict[str, float], bool]:
    """Update ``tracker`` at ``t`` (s) with the corner pixels ``px`` (4, 2) where ``visible``
    (per-axis noise ``sigma_px``): (measurement string, {"tracker": ms}, accepted)."""
    if visible.sum() < MIN_TRACKED_CORNERS:
        return "too few corners", {}, False
    start = time.perf_counter()
    outcome = tracker.update_corners(t, np.where(visible[:, None], px, np.nan), visible,
                                     sigma_px)
    latency = {"tracker": (time.perf_counter() - start) * 1e3}
    if not outcome.accepted:
        return outcome.reason, latency, False
    return ("restarted" if outcome.reason == "restarted" else "corners"), latency, True


def track_estimate(tracker: Any, t: float) -> Any:
    """The tracker's own estimate at ``t`` (predicted forward to it), None without a track."""
    if tracker is None or not tracker.initialised:
        return None
    if t > tracker.time:
        tracker.predict(t)
    return tracker.estimate()
