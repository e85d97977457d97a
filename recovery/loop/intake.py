"""Frame intake: a camera frame's stamp check, then its detection to CALIBRATE or the tracker.

Per frame (under the system's lock): a bad stamp is a counted drop (:mod:`recovery.loop.clock`);
an accepted one goes, with its detection's corners converted to the camera's working pixels,
to the calibration step while there is no calibration, to the tracker afterwards
(:mod:`recovery.loop.corners`; a detection labelled half a turn round against a track that
knows its heading is relabelled first, counted in ``half_turns``). The intake also keeps the
detection record the supervisor sees: whether a detection was accepted since the last control
tick (each is seen once, so a camera that stops loses the track) and how many of the last
``window`` frames had one (a dropped frame counts as one without), for the supervisor's
M-of-N confirmation of a new track, counting only the frames since the supervisor last stood in
WAIT or CALIBRATE (``take`` is told its state), so that an acquisition broken off starts again
from nothing.
"""

from __future__ import annotations

from collections import deque
from typing import Any

import numpy as np

from recovery.loop.calibration_step import CalibrationStep
from recovery.loop.clock import TOO_OLD, FrameClock
from recovery.loop.corners import resolve_half_turn, update_tracker
from recovery.loop.roi import predicted_corners
from recovery.supervisor import COUNT_RESTART_STATES, State


class FrameIntake:
    """Stamps, CALIBRATE frames and tracker updates of the camera frames (see the module
    docstring); ``corner_sigma_px``: per-axis noise of a detected corner (px); ``window``:
    the frames over which the supervisor counts detections (its ``acquire_window``)."""

    def __init__(self, clock: FrameClock, calibration: CalibrationStep,
                 corner_sigma_px: float, window: int) -> None:
        if window < 1:
            raise ValueError(f"FrameIntake: window must be >= 1 frame, got {window}")
        self.clock, self.calibration, self.corner_sigma_px = clock, calibration, corner_sigma_px
        self.pending = False     # a detection accepted since the last control tick
        self._recent: deque[bool] = deque(maxlen=window)   # the last frames: accepted or not
        self._since_take = 0     # frames recorded since the last control tick
        self.half_turns = 0      # detections relabelled half a turn round (loop.corners)

    def check(self, t: Any, future_ref: float | None) -> str | None:
        """Why the frame stamp ``t`` is dropped (counted), or None to go on."""
        bad = self.clock.stamp_fault(t, future_ref)
        if bad is not None:
            self._drop(bad)
        return bad

    def observe(self, detection: Any, t: Any, image_size: tuple[int, int] | None,
                future_ref: float | None, scene: Any, tracker: Any
                ) -> tuple[str, dict[str, float], np.ndarray | None]:
        """One frame's detection (None: nothing seen) taken at ``t``; ``tracker`` None while
        calibrating. Returns (measurement string, latencies in ms, the CALIBRATE frames
        (n, 4, 2) once there are enough, else None)."""
        from recovery.keypoints.posing import to_camera_pixels

        bad = self.check(t, future_ref)
        if bad is not None:
            return bad, {}, None
        t = self.clock.accept(t)
        measurement, latency, accepted, frames = "none", {}, False, None
        if detection is not None:
            size = image_size or (scene.camera.width, scene.camera.height)
            px = to_camera_pixels(detection.corners, size, scene)
            if tracker is None:
                measurement = "calibrating"
                frames = self.calibration.offer(px, detection.visible_mask(), scene,
                                                detection.scores)
            else:
                px, visible = self._as_tracked(px, detection.visible_mask(), scene, tracker, t)
                measurement, latency, accepted = update_tracker(
                    tracker, t, px, visible, self.corner_sigma_px)
        elif tracker is None:
            self.calibration.missed()
        if measurement == TOO_OLD:
            self.clock.drop(TOO_OLD)
        self._record(accepted)
        self.pending = self.pending or accepted
        return measurement, latency, frames

    def _as_tracked(self, px: np.ndarray, visible: np.ndarray, scene: Any, tracker: Any,
                    t: float) -> tuple[np.ndarray, np.ndarray]:
        """The corners labelled as the track sees the UGV (recovery.loop.corners, half a
        turn); counts the relabelled detections in ``half_turns``."""
        if not tracker.initialised:
            return px, visible
        yaw_std = float(np.sqrt(tracker.estimate(max(t, tracker.time)).cov[2, 2]))
        px, visible, turned = resolve_half_turn(px, visible, predicted_corners(tracker, scene, t),
                                                yaw_std)
        self.half_turns += int(turned)
        return px, visible

    @property
    def recent_detections(self) -> int:
        """Frames with an accepted detection among those kept (the last ``window``; ``take``
        first drops those before the previous tick when the supervisor stands in WAIT or
        CALIBRATE)."""
        return sum(self._recent)

    def take(self, state: State) -> tuple[bool, int]:
        """For a control tick, the supervisor in ``state`` before it: (a detection accepted
        since the last tick, frames with one among the last ``window``); in one of
        :data:`recovery.supervisor.COUNT_RESTART_STATES` only the frames since the last tick
        count."""
        if state in COUNT_RESTART_STATES:
            while len(self._recent) > self._since_take:
                self._recent.popleft()
        self._since_take = 0
        detected, self.pending = self.pending, False
        return detected, self.recent_detections

    def _record(self, accepted: bool) -> None:
        self._recent.append(accepted)
        self._since_take += 1

    def _drop(self, reason: str) -> None:
        self.clock.drop(reason)
        self._record(False)
