"""A detection's corners into the tracker: the tightly coupled corner update and its outcome.

The measurement strings (what :meth:`recovery.system.RecoverySystem.observe` returns): "none"
(nothing seen), "too few corners" (under ``MIN_TRACKED_CORNERS`` visible), "corners" (accepted),
"restarted" (accepted, the track restarted after a gap), or the tracker's rejection reason
("too old", a gate, ...).

Half a turn: the UGV's top is a rectangle, so a network that reads the front from the wrong end
(an end-on view, a front and rear that look alike) labels k1..k4 as k3, k4, k1, k2: the same
four pixels, the heading off by 180 deg. Every corner then lies a diagonal away from where the
track expects it and the tracker's gates reject them all, until the covariance has grown wide
enough to take them at a pose tens of degrees off. While the track knows its heading
(:data:`HALF_TURN_MAX_YAW_STD`), :func:`resolve_half_turn` takes the labelling that lies nearer
the predicted corners, when it is clearly nearer (:data:`HALF_TURN_RATIO`). A track that
*started* from a half-turned reading holds the wrong heading and agrees with every later one;
the tracker turns it round itself once the UGV drives against its track speeds (the motion rule
of :mod:`estimators.base`), and from then on this rule relabels the reading.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

#: visible corners a detection needs to update the track (two pixels fix position and yaw with
#: the ground-plane constraint)
MIN_TRACKED_CORNERS = 2
#: corner i of a UGV labelled half a turn round is really corner HALF_TURN[i] (an involution)
HALF_TURN = np.array([2, 3, 0, 1])
#: the half-turned labelling is taken when its mean distance to the predicted corners is below
#: this share of the given labelling's (px / px)
HALF_TURN_RATIO = 0.5
#: ... and only while the track's heading standard deviation is below this (rad): a track that
#: does not know its heading must not overrule the network's reading of the front
HALF_TURN_MAX_YAW_STD = np.radians(20.0)


def labelling_gaps(px: np.ndarray, visible: np.ndarray, reference: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Distances (px) of the found corners of ``px`` (4, 2; ``visible`` (4,)) from the
    ``reference`` corners (4, 2; same pixels): as labelled, and labelled half a turn round
    (:data:`HALF_TURN`)."""
    given = np.linalg.norm(px - reference, axis=1)[visible]
    turned = np.linalg.norm(px[HALF_TURN] - reference, axis=1)[visible[HALF_TURN]]
    return given, turned


def resolve_half_turn(px: np.ndarray, visible: np.ndarray, predicted: np.ndarray | None,
                      yaw_std: float) -> tuple[np.ndarray, np.ndarray, bool]:
    """The corners ``px`` (4, 2) with their ``visible`` mask (4,) relabelled half a turn round
    when that puts them clearly nearer the track's ``predicted`` corners (4, 2; same pixels) and
    the track's heading is known to ``yaw_std`` (rad) below :data:`HALF_TURN_MAX_YAW_STD`;
    returns (corners, visible, relabelled). ``predicted`` None: unchanged."""
    if predicted is None or not yaw_std < HALF_TURN_MAX_YAW_STD or not visible.any():
        return px, visible, False
    given, turned = labelling_gaps(px, visible, predicted)
    if turned.mean() < HALF_TURN_RATIO * given.mean():
        return px[HALF_TURN], visible[HALF_TURN], True
    return px, visible, False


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
