"""RecoverySystem: the embedding API that the carrier's autonomy loop calls once per camera frame.

    system = RecoverySystem(load_config())
    result = system.step(image_bgr, t)              # t: seconds on the caller's clock
    send_command(link, result.command)              # recovery.loop.commands: TrackCommand -> CAN

Two halves, usable apart (runner, replay): :meth:`perceive` (detect in the ROI, update the
tracker) and :meth:`control` (estimate, supervisor, command); a thin adapter over the parts in
:mod:`recovery.loop`. Poses in F^W (m, rad); the wall clock only times stages (latency_ms).
"""

from __future__ import annotations

import math
import threading
import time
from typing import TYPE_CHECKING, Any

import numpy as np

from recovery import components
from recovery.calibration import Calibration
from recovery.config import Config
from recovery.geometry import Scene
from recovery.loop import calibration_step, commands, corners, roi, supervisor_input
from recovery.loop.commands import TrackCommand
from recovery.loop.result import StepResult, step_result
from recovery.supervisor import State

if TYPE_CHECKING:
    from estimators.types import Estimate
    from recovery.keypoints.types import DetectionResult, UgvDetection

__all__ = ["RecoverySystem", "StepResult"]


class RecoverySystem:
    """The whole per-frame pipeline, built from one :class:`~recovery.config.Config`.

    ``calibration`` (its 6x6 ``calibration_cov``, None: unknown) skips CALIBRATE (CalibrationError
    beyond the mount tolerance); keywords named as SystemSettings fields override the config.
    ``detector``: None builds one on the first image; ``use_roi``: search around the track;
    ``control_period`` / ``actuation_delay`` (s): the controller's rate and delay compensation.
    """

    def __init__(self, config: Config, calibration: Calibration | None = None, *,
                 calibration_cov: np.ndarray | None = None, detector: Any = None,
                 use_roi: bool = True, control_period: float = 0.1,
                 actuation_delay: float = 0.0, solver_deadline_s: Any = components.FROM_CONFIG,
                 **overrides: Any) -> None:
        self.config = config
        self.settings = st = components.system_settings(
            config, solver_deadline_s=solver_deadline_s, **overrides)
        self.intake = components.make_intake(config, st)
        self.clock, self.calibration_step = self.intake.clock, self.intake.calibration
        self.use_roi, self._detector = use_roi, detector
        self.controller = components.make_controller(
            config, st.controller, period=control_period, delay=actuation_delay,
            deadline_s=st.solver_deadline_s)
        self.supervisor = components.make_supervisor(config)
        self._lock, self._guidance_ok = threading.RLock(), True
        self.scene, self.tracker, self.calibration = Scene.from_config(config), None, None
        self.calibration_cov: np.ndarray | None = None  # 6x6, of the calibration's camera pose
        if calibration is not None:
            self.set_calibration(calibration, calibration_cov)

    calibration_bias_px = property(lambda self: self.calibration_step.bias_px)
    max_future_s = property(lambda self: self.clock.max_future_s)
    max_dropped_frames = property(lambda self: self.clock.max_dropped_frames)
    dropped_frames = property(lambda self: self.clock.dropped_frames)  # by reason

    @property
    def detector(self) -> Any:
        if self._detector is None:
            self._detector = components.make_detector(self.config)
        return self._detector

    def set_calibration(self, calibration: Calibration, cov: np.ndarray | None = None) -> None:
        """Use a camera-to-world calibration (and its finite 6x6 covariance, if known): builds
        the tracker and leaves CALIBRATE; CalibrationError if beyond the mount tolerance."""
        cov = self.calibration_step.admit(calibration, cov, Scene.from_config(self.config))
        with self._lock:
            self.calibration, self.calibration_cov = calibration, cov
            self.scene = Scene.from_config(self.config, T_world_cam=calibration.T_world_cam)
            self.tracker = components.make_tracker(self.settings.tracker, self.scene, self.config)
            calibration_step.log_calibration(calibration)

    def predicted_corners(self, t: float) -> np.ndarray | None:
        """Pixels (4, 2) where the tracker expects k1..k4 at ``t``, or None without a track."""
        with self._lock:
            return roi.predicted_corners(self.tracker, self.scene, t)

    def expected_docked_corners(self) -> np.ndarray:
        """Pixels (4, 2) of the docked UGV's k1..k4 from the configured mount (CALIBRATE)."""
        return calibration_step.expected_docked_corners(self.scene)

    def detection_roi(self, t: float, width: int, height: int,
                      state: State | None = None) -> np.ndarray | None:
        """The region (4, 2) px of a ``width`` x ``height`` image searched at ``t`` in ``state``
        (default: the supervisor's), None for the whole image (:mod:`recovery.loop.roi`)."""
        return roi.detection_roi(self.supervisor.state if state is None else state,
                                 self.calibration is not None, self.use_roi, self.scene, width,
                                 height, self.expected_docked_corners,
                                 lambda: self.predicted_corners(t))

    def perceive(self, image: np.ndarray, t: float) -> tuple[DetectionResult, str, dict]:
        """Detect in ``image`` (BGR uint8) and update the tracker: (detection result, what the
        tracker did, stage latencies in ms); a dropped stamp never reaches the detector."""
        return self._perceive(image, t, self.clock.now)

    def _perceive(self, image, t, future_ref) -> tuple[DetectionResult, str, dict]:
        from recovery.keypoints.preprocess import check_image
        from recovery.keypoints.types import DetectionResult

        image = check_image(image)  # a clear ImageError for a malformed frame
        size = image.shape[1::-1]  # (width, height)
        with self._lock:
            bad = self.intake.check(t, future_ref)
        if bad is not None:
            return DetectionResult(ugvs=(), image_size=size), bad, {}
        if self.calibration is None:
            self.calibration_step.note_image(image)
        result, latency = roi.detect(self.detector, image, self.detection_roi(t, *size))
        measurement, more = self._observe(result.best, t, result.image_size, future_ref)
        return result, measurement, {**latency, **more}

    def observe(self, detection: UgvDetection | None, t: float,
                image_size: tuple[int, int] | None = None) -> tuple[str, dict]:
        """Feed one detection (None: nothing seen) at ``t`` in an image of ``image_size`` (w, h;
        default the camera's) to CALIBRATE or the tracker: what happened (recovery.loop.intake)
        and the tracker latency (ms)."""
        return self._observe(detection, t, image_size, self.clock.now)

    def _observe(self, detection, t, image_size, future_ref) -> tuple[str, dict]:
        with self._lock:
            measurement, latency, frames = self.intake.observe(
                detection, t, image_size, future_ref, self.scene, self.tracker)
            if frames is not None:  # CALIBRATE has its frames
                done = self.calibration_step.finish(frames, self.scene)
                if done is not None:  # else refused, and CALIBRATE starts over
                    self.set_calibration(*done)
        return measurement, latency

    def observe_tracks(self, t: float, v_left: float, v_right: float) -> None:
        """Measured track speeds (m/s, e.g. from UGV_STATUS) at ``t``: the motion model's."""
        with self._lock:
            if self.tracker is not None and self.tracker.initialised:
                self.tracker.update_control(t, v_left, v_right)

    def world_estimate(self, estimate: Estimate) -> Estimate:
        """The tracker's estimate with the calibration's uncertainty in its covariance."""
        return calibration_step.with_calibration_cov(estimate, self.scene, self.calibration_cov)

    def control(self, t: float, link_ok: bool = True, ugv_fault: bool = False
                ) -> tuple[State, TrackCommand, Estimate | None, dict]:
        """Supervisor and guidance at ``t`` (the control clock: finite, monotonic, else
        ValueError): the state, the command, the estimate, latencies (ms)."""
        start = time.perf_counter()
        with self._lock:
            t, clock_fault = self.clock.tick(t), self.clock.fault
            detected, recent = self.intake.take(self.supervisor.state)
            own = corners.track_estimate(self.tracker, t)
            estimate = None if own is None else self.world_estimate(own)
        inp = supervisor_input.supervisor_input(
            t, calibrated=self.calibration is not None, detected=detected, recent=recent,
            link_ok=link_ok, ugv_fault=ugv_fault, clock_fault=clock_fault,
            guidance_ok=self._guidance_ok, estimate=estimate,
            tracked=own, state=self.supervisor.state, controller=self.controller)
        state, command, self._guidance_ok = commands.decide(
            self.supervisor, self.controller, inp, None if estimate is None else estimate.state5)
        return state, command, estimate, {"control": (time.perf_counter() - start) * 1e3}

    def step(self, image: np.ndarray, t: float, link_ok: bool = True,
             ugv_fault: bool = False, now: float | None = None) -> StepResult:
        """Perceive then control one camera frame taken at ``t`` (s); ``now``: the control clock
        (s) if the caller has one, else the frame stamp is the clock (recovery.loop.clock)."""
        start = time.perf_counter()
        result, measurement, latency = self._perceive(image, t, now)
        return self._finish(t, now, measurement, result.best, latency, link_ok, ugv_fault,
                            start, result.roi)

    def step_detection(self, detection: UgvDetection | None, t: float,
                       image_size: tuple[int, int] | None = None, link_ok: bool = True,
                       ugv_fault: bool = False, now: float | None = None) -> StepResult:
        """:meth:`step` without an image: a detection from a recording (replay)."""
        start = time.perf_counter()
        measurement, latency = self._observe(detection, t, image_size, now)
        return self._finish(t, now, measurement, detection, latency, link_ok, ugv_fault, start)

    def _finish(self, t, now, measurement, detection, latency, link_ok, ugv_fault, start,
                region=None) -> StepResult:
        now = self.clock.step_time(t, measurement) if now is None else now
        if not math.isfinite(now):  # no usable time yet: nothing to decide, stop
            state, estimate, now = self.supervisor.state, None, math.nan
            command = TrackCommand.stop(now, "no time yet")
        else:
            state, command, estimate, control_latency = self.control(now, link_ok, ugv_fault)
            latency.update(control_latency, step=(time.perf_counter() - start) * 1e3)
        return step_result(self.controller, now, state, detection, measurement, estimate,
                           command, latency, region)
