"""The ROI policy: where in an image the detector searches for the UGV.

- CALIBRATE (no calibration yet): around where the configured mount puts the docked UGV;
- with a track (and ``use_roi``), unless DOCKED: around the corners the tracker predicts;
- otherwise (no track, DOCKED, ``use_roi`` off): the whole image (None).

Regions are the 4 corner pixels (4, 2) the detector crops around; they are computed at the
camera's working size and scaled to the image's with the pixel-centre convention of
docs/architecture.md (u -> (u + 0.5) s - 0.5).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from recovery.supervisor import State


def to_image_pixels(px: np.ndarray, scene: Any, width: int, height: int) -> np.ndarray:
    """Pixels at the camera's working size -> pixels of a ``width`` x ``height`` image."""
    scale = np.array([width / scene.camera.width, height / scene.camera.height])
    return (px + 0.5) * scale - 0.5


def predicted_corners(tracker: Any, scene: Any, t: float) -> np.ndarray | None:
    """Pixels (4, 2) where ``tracker`` expects k1..k4 at ``t``, or None without a track or with a
    corner behind the camera (the motion model predicts; never before the tracker's time)."""
    if tracker is None or not tracker.initialised:
        return None
    est = tracker.estimate(max(t, tracker.time))
    px, front = scene.project_corners(scene.ugv_pose(est.x, est.y, est.yaw))
    return px if front.all() else None


def detection_roi(state: State, calibrated: bool, use_roi: bool, scene: Any, width: int,
                  height: int, docked_corners: Callable[[], np.ndarray],
                  predicted: Callable[[], np.ndarray | None]) -> np.ndarray | None:
    """The region (4, 2) px of a ``width`` x ``height`` image to search in ``state``, or None
    for the whole image; ``docked_corners`` and ``predicted`` give the candidate corners at the
    working size (called only when needed)."""
    if not calibrated:
        return to_image_pixels(docked_corners(), scene, width, height)
    if use_roi and state is not State.DOCKED:
        px = predicted()
        if px is not None:
            return to_image_pixels(px, scene, width, height)
    return None


def detect(detector: Any, image: np.ndarray, region: np.ndarray | None) -> tuple[Any, dict]:
    """Run ``detector`` on ``image`` in ``region`` (None: whole image): (DetectionResult,
    latencies in ms: "detect" for the whole call, "detect_<stage>" for the detector's own)."""
    start = time.perf_counter()
    result = detector.detect(image, roi=region)
    latency = {"detect": (time.perf_counter() - start) * 1e3,
               **{f"detect_{k}": v for k, v in result.timings_ms.items()}}
    return result, latency
