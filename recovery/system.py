"""RecoverySystem: the embedding API that the carrier's autonomy loop calls once per camera frame.

    system = RecoverySystem(load_config())
    result = system.step(image_bgr, t)              # t: seconds on the caller's clock
    link.set_command(result.command.v_left, result.command.v_right, result.command.mode)

One step is two halves, usable apart (the threaded runner and replay do):

- :meth:`RecoverySystem.perceive`: ONNX keypoint detection (in the ROI predicted by the tracker
  when there is a track, full frame otherwise) and the tracker's corner update (tightly coupled:
  the corner pixels themselves, 2-4 of them).
- :meth:`RecoverySystem.control`: the estimate at ``t``, the supervisor's state, and the track
  command: the guidance controller's while the state lets the vehicle move, a STOP otherwise.

Before the first UGV track the system calibrates (state CALIBRATE): the UGV stands on the frame,
and ``calibration_frames`` complete detections give the camera-to-world transform (the paper's
definition, :mod:`recovery.calibration`); a saved calibration skips that. The configured mount
says where the docked UGV's corners must appear: CALIBRATE searches that region (ROI mode) and
keeps only detections whose four corners all lie within ``calibration_gate_px`` of where the
mount puts them (a stray detection elsewhere never enters the calibration).

Frames: the estimate and all poses are in F^W (m, rad); pixels are those of the image given.
Nothing here reads the wall clock except to time its own stages (``latency_ms``).

Time discipline. Two clocks meet here, and they must share one timebase (seconds):
- the *control clock*: the times given to :meth:`control` (the threaded runner's clock, or the
  caller's ``now`` in :meth:`step`). It is the caller's to keep sane: a non-finite time, or one
  before the previous control time, raises ValueError.
- *frame stamps* (:meth:`perceive`, :meth:`observe`, :meth:`step`): they come from a camera, so
  a bad one is a sensor fault, not a programming error: the frame is dropped and counted
  (:attr:`dropped_frames`, by reason; the measurement string says why) and never raises:
  "stamp not finite"; "stamp not increasing" (not after the previous accepted frame: a camera
  clock that stepped back, a repeated frame); "stamp in the future" (more than ``max_future_s``
  after the control clock). A tracker's own "too old" (older than ``max_measurement_age_s``)
  counts as a drop too. ``max_dropped_frames`` drops in a row make the supervisor HOLD (the
  reason names the last cause) until a frame is accepted again; a control clock that goes back
  behind the supervisor's last tick or detection holds as well (negative age).
- :meth:`step` without ``now`` has only the frame stamp as its clock: an accepted stamp is also
  the control time, a dropped one leaves the control time where it was (the supervisor still
  holds after ``max_dropped_frames``). A forward jump then cannot be told from a real pause: it
  restarts the track (``max_gap_s`` of the tracker, no integration of the gap) and later frames
  of the old timebase are dropped as "not increasing", so the vehicle holds. Give ``now`` (a
  monotonic clock of your own) to have far-future stamps dropped instead.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from recovery.calibration import Calibration, calibrate
from recovery.config import Config
from recovery.geometry import Scene
from recovery.supervisor import State, Supervisor, SupervisorInput

if TYPE_CHECKING:
    from estimators.types import Estimate
    from recovery.keypoints.types import DetectionResult, UgvDetection

log = logging.getLogger(__name__)

#: Why a frame's stamp made it unusable (the measurement string of a dropped frame).
STAMP_DROPS = ("stamp not a number", "stamp not finite", "stamp not increasing",
               "stamp in the future")

#: Track-speed command modes (values of the CAN protocol's TrackMode).
MODE_DRIVE = "drive"
MODE_STOP = "stop"


@dataclass(frozen=True)
class Command:
    """Left/right track speeds (m/s) and mode ("drive" or "stop") decided at ``t`` (s)."""

    t: float
    v_left: float
    v_right: float
    mode: str
    status: str = "ok"

    @classmethod
    def stop(cls, t: float, status: str = "stop") -> Command:
        return cls(t, 0.0, 0.0, MODE_STOP, status)


@dataclass(frozen=True)
class StepResult:
    """Everything one step decided (times in s, poses in F^W, latencies in ms).

    ``roi``: the crop (x0, y0, x1, y1) of the image, pixels, that the detector searched (ROI mode
    around the tracker's prediction), or None when it searched the whole image (or there was no
    image: :meth:`RecoverySystem.step_detection`).
    """

    t: float
    state: State
    detection: UgvDetection | None
    measurement: str
    estimate: Estimate | None
    command: Command
    reference_path: np.ndarray | None
    predicted: np.ndarray | None
    latency_ms: dict[str, float] = field(default_factory=dict)
    roi: tuple[int, int, int, int] | None = None


class RecoverySystem:
    """The whole per-frame pipeline, built from one :class:`~recovery.config.Config`.

    Args:
        config: the configuration.
        calibration: a saved camera-to-world calibration; None starts in CALIBRATE.
        calibration_cov: the 6x6 covariance of that calibration
            (:func:`recovery.calibration_cov.calibration_covariance`); None: not known, the
            estimates then carry no calibration term. CALIBRATE computes its own.
        tracker: "ekf" or "smoother" (default: ``config.tracker.kind``).
        controller: "mpc" or "baseline".
        detector: a :class:`~recovery.keypoints.detector.KeypointDetector`; None builds one
            from ``config.detector`` lazily on the first image (replay needs none).
        calibration_frames: complete detections averaged for the calibration.
        use_roi: run the detector on the region the tracker predicts.
        control_period: the rate :meth:`control` is called at (s), for the controller's rate
            limits.
        actuation_delay: command-to-motion delay to compensate (s).
        solver_deadline_s: an MPC solve slower than this (wall clock) counts as failed; None
            for none (simulations in simulated time, where wall-clock time means nothing).
        calibration_gate_px: a calibration detection counts only when each corner lies this
            close (px) to where the configured mount projects the docked UGV's corner.
        max_future_s: a frame stamped more than this after the control clock is dropped (s);
            default ``tracker.max_future_s``.
        max_dropped_frames: this many frames in a row dropped for their stamp (or as too old)
            make the supervisor HOLD; default ``supervisor.max_dropped_frames``.
        calibration_bias_px: the detector's systematic corner error (px, per coordinate) that
            averaging the static CALIBRATE frames does not remove; it enters the calibration's
            covariance. Default ``noise.calibration_bias_px`` (1.0 px: measured on rendered runs
            with the shipped detector, from the calibration error's Mahalanobis distance and
            replay NEES); 0 for unbiased corners (the simulation's synthetic perception).
    """

    def __init__(self, config: Config, calibration: Calibration | None = None, *,
                 calibration_cov: np.ndarray | None = None,
                 tracker: str | None = None, controller: str = "mpc", detector: Any = None,
                 calibration_frames: int = 10, use_roi: bool = True,
                 control_period: float = 0.1, actuation_delay: float = 0.0,
                 solver_deadline_s: float | None = 0.05,
                 calibration_gate_px: float = 40.0, max_future_s: float | None = None,
                 max_dropped_frames: int | None = None,
                 calibration_bias_px: float | None = None) -> None:
        from guidance.factory import make_controller

        self.config = config
        self.tracker_kind = tracker or config.tracker.kind
        if self.tracker_kind not in ("ekf", "smoother"):
            raise ValueError(f"tracker must be 'ekf' or 'smoother', got {self.tracker_kind!r}")
        if controller not in ("mpc", "baseline"):
            raise ValueError(f"controller must be 'mpc' or 'baseline', got {controller!r}")
        if calibration_frames < 1:
            raise ValueError(f"calibration_frames must be >= 1, got {calibration_frames}")
        if not calibration_gate_px > 0:
            raise ValueError(f"calibration_gate_px must be > 0, got {calibration_gate_px}")
        self.calibration_gate_px = float(calibration_gate_px)
        if max_future_s is None:
            max_future_s = config.tracker.max_future_s
        if max_dropped_frames is None:
            max_dropped_frames = config.supervisor.max_dropped_frames
        if calibration_bias_px is None:
            calibration_bias_px = config.noise.calibration_bias_px
        if not (math.isfinite(max_future_s) and max_future_s > 0):
            raise ValueError(f"max_future_s must be finite and > 0, got {max_future_s}")
        if int(max_dropped_frames) < 1:
            raise ValueError(f"max_dropped_frames must be >= 1, got {max_dropped_frames}")
        self.max_future_s = float(max_future_s)
        self.max_dropped_frames = int(max_dropped_frames)
        if not (math.isfinite(calibration_bias_px) and calibration_bias_px >= 0):
            raise ValueError(f"calibration_bias_px must be finite and >= 0, got "
                             f"{calibration_bias_px}")
        self.calibration_bias_px = float(calibration_bias_px)
        self.controller_kind = controller
        self.calibration_frames = calibration_frames
        self.use_roi = use_roi
        self._detector = detector
        g, lim, s = config.guidance, config.limits, config.supervisor
        self.controller = make_controller(
            controller, frame_length=config.frame.length, frame_width=config.frame.width,
            ugv_length=config.ugv.length, ugv_width=config.ugv.width,
            track_speed_max=lim.track_speed_max, track_accel_max=lim.track_accel_max,
            approach_speed=lim.approach_speed, track_gauge=lim.track_gauge, entry=g.entry,
            staging_distance=g.staging_distance, horizon_steps=g.horizon_steps, dt=g.dt,
            max_solver_failures=g.max_solver_failures, period=control_period,
            delay=actuation_delay, deadline_s=solver_deadline_s,
            lateral_tol=s.docked_lateral_tol,
            yaw_tol=math.radians(s.docked_yaw_tol_deg), max_retries=s.max_retries)
        self.supervisor = Supervisor(config.supervisor)
        self._lock = threading.RLock()
        self._calibration_px: list[np.ndarray] = []
        self._gate_warned = False
        self._last_detected = False    # a detection accepted since the last control tick
        self._consecutive = 0          # frames in a row with an accepted detection
        self._now = -math.inf          # the control clock: the latest control time
        self._t_frame = -math.inf      # stamp of the latest accepted frame
        self._dropped_run = 0          # frames dropped in a row (stamp or too old)
        self._drop_reason = ""
        #: frames dropped since the start, by reason ("stamp not finite", "stamp not
        #: increasing", "stamp in the future", "too old")
        self.dropped_frames: dict[str, int] = {}
        self._guidance_ok = True
        self._last_command: Command | None = None
        self.calibration: Calibration | None = None
        self.scene = Scene.from_config(config)
        self.tracker: Any = None
        #: 6x6 covariance of the calibration's camera pose, or None (see world_estimate)
        self.calibration_cov: np.ndarray | None = None
        if calibration is not None:
            self.set_calibration(calibration, calibration_cov)

    # ------------------------------------------------------------------ set-up
    @property
    def detector(self) -> Any:
        if self._detector is None:
            from recovery.keypoints.detector import KeypointDetector
            self._detector = KeypointDetector.from_config(self.config.detector)
        return self._detector

    def set_calibration(self, calibration: Calibration, cov: np.ndarray | None = None) -> None:
        """Use a camera-to-world calibration (and its 6x6 covariance, if known): builds the
        tracker and leaves CALIBRATE."""
        from recovery.tracking import make_tracker

        if cov is not None:
            cov = np.asarray(cov, float)
            if cov.shape != (6, 6) or not np.all(np.isfinite(cov)):
                raise ValueError(f"calibration covariance must be a finite 6x6, got {cov.shape}")
        with self._lock:
            self.calibration = calibration
            self.calibration_cov = cov
            self.scene = Scene.from_config(self.config, T_world_cam=calibration.T_world_cam)
            self.tracker = make_tracker(self.tracker_kind, self.scene, self.config)
            log.info("calibrated: camera at %s m in F^W (%.2f px over %d frames)",
                     np.round(calibration.T_world_cam[:3, 3], 3), calibration.reproj_px,
                     calibration.n_frames)

    # ------------------------------------------------------------------ perception
    def predicted_corners(self, t: float) -> np.ndarray | None:
        """Pixels (4, 2) where the tracker expects k1..k4 at ``t``, or None without a track."""
        with self._lock:
            if self.tracker is None or not self.tracker.initialised:
                return None
            est = self.tracker.estimate(max(t, self.tracker.time))  # the motion model's
            T = self.scene.ugv_pose(est.x, est.y, est.yaw)
        px, front = self.scene.project_corners(T)
        return px if front.all() else None

    def expected_docked_corners(self) -> np.ndarray:
        """Pixels (4, 2) of k1..k4 of the UGV docked on the frame, seen from the configured
        mount (where CALIBRATE looks for them)."""
        px, _ = self.scene.project_corners(np.eye(4))  # F^W is F^R of the docked UGV
        return px

    def detection_roi(self, t: float, width: int, height: int,
                      state: State | None = None) -> np.ndarray | None:
        """The region (4, 2) px of a ``width`` x ``height`` image where :meth:`perceive` looks
        for the UGV at ``t``, or None (the whole image): in CALIBRATE where the configured mount
        puts the docked UGV; with ``use_roi``, unless ``state`` (default: the supervisor's) is
        DOCKED, around the tracker's predicted corners. Replay's re-detection uses it too."""
        state = self.supervisor.state if state is None else state
        scale = np.array([width / self.scene.camera.width, height / self.scene.camera.height])
        if self.calibration is None:
            return (self.expected_docked_corners() + 0.5) * scale - 0.5
        if self.use_roi and state is not State.DOCKED:
            predicted = self.predicted_corners(t)
            if predicted is not None:
                return (predicted + 0.5) * scale - 0.5
        return None

    def perceive(self, image: np.ndarray, t: float) -> tuple[DetectionResult, str, dict]:
        """Detect in ``image`` (BGR uint8, any size of the camera's aspect ratio) and update the
        tracker. Returns the detection result, what the tracker did, and stage latencies (ms).

        A frame whose stamp ``t`` is dropped (see the module docstring) is not run through the
        detector: the result is empty and the measurement names the cause."""
        return self._perceive(image, t, self._now)

    def _perceive(self, image: np.ndarray, t: float, future_ref: float | None
                  ) -> tuple[DetectionResult, str, dict]:
        from recovery.keypoints.preprocess import check_image
        from recovery.keypoints.types import DetectionResult

        image = check_image(image)  # a clear ImageError for a malformed frame
        h, w = image.shape[:2]
        with self._lock:
            bad = self._stamp_fault(t, future_ref)
            if bad is not None:
                self._drop(bad)
                return DetectionResult(ugvs=(), image_size=(w, h)), bad, {}
        roi = self.detection_roi(t, w, h)
        start = time.perf_counter()
        result = self.detector.detect(image, roi=roi)
        detect_ms = (time.perf_counter() - start) * 1e3
        measurement, latency = self._observe(result.best, t, result.image_size, future_ref)
        latency = {"detect": detect_ms, **{f"detect_{k}": v for k, v in
                                           result.timings_ms.items()}, **latency}
        return result, measurement, latency

    # ------------------------------------------------------------------ time discipline
    def _stamp_fault(self, t: Any, future_ref: float | None) -> str | None:
        """Why the frame stamp ``t`` is unusable, or None (see the module docstring)."""
        try:
            tf = float(t)
        except (TypeError, ValueError):
            return "stamp not a number"
        if not math.isfinite(tf):
            return "stamp not finite"
        if tf <= self._t_frame:
            return "stamp not increasing"
        if future_ref is not None and math.isfinite(future_ref) \
                and tf > future_ref + self.max_future_s:
            return "stamp in the future"
        return None

    def _drop(self, reason: str) -> None:
        self.dropped_frames[reason] = self.dropped_frames.get(reason, 0) + 1
        self._dropped_run += 1
        self._drop_reason = reason
        self._consecutive = 0
        if self._dropped_run == self.max_dropped_frames:
            log.warning("%d camera frames in a row dropped (%s): HOLD until a frame is accepted",
                        self._dropped_run, reason)

    def _clock_fault(self) -> str | None:
        if self._dropped_run >= self.max_dropped_frames:
            return f"{self._dropped_run} camera frames in a row dropped ({self._drop_reason})"
        return None

    def observe(self, detection: UgvDetection | None, t: float,
                image_size: tuple[int, int] | None = None) -> tuple[str, dict]:
        """Feed one detection (or None: nothing seen) taken at ``t`` to calibration or tracker.

        ``image_size`` (width, height) of the image the corners are in; default: the camera's.
        Returns what happened ("calibrating", "corners", "restarted", a tracker rejection reason,
        "none", or why the stamp was dropped) and the tracker latency (ms).
        """
        return self._observe(detection, t, image_size, self._now)

    def _observe(self, detection: UgvDetection | None, t: float,
                 image_size: tuple[int, int] | None, future_ref: float | None
                 ) -> tuple[str, dict]:
        from recovery.keypoints.posing import to_camera_pixels

        with self._lock:
            bad = self._stamp_fault(t, future_ref)
            if bad is not None:
                self._drop(bad)
                return bad, {}
            t = float(t)
            self._t_frame = t
            self._dropped_run = 0
            measurement, latency, accepted = self._observe_locked(detection, t, image_size,
                                                                  to_camera_pixels)
            if measurement == "too old":
                self._drop("too old")
            self._consecutive = self._consecutive + 1 if accepted else 0
            self._last_detected = self._last_detected or accepted
        return measurement, latency

    def _observe_locked(self, detection, t, image_size, to_camera_pixels
                        ) -> tuple[str, dict, bool]:
        if detection is None:
            return "none", {}, False
        size = image_size or (self.scene.camera.width, self.scene.camera.height)
        px = to_camera_pixels(detection.corners, size, self.scene)
        visible = detection.visible_mask()
        if self.calibration is None:
            gap = np.linalg.norm(px - self.expected_docked_corners(), axis=1)
            if visible.all() and bool(np.all(gap <= self.calibration_gate_px)):
                self._calibration_px.append(px)
            elif visible.all() and not self._gate_warned:
                self._gate_warned = True
                log.warning("CALIBRATE: a complete detection lies %.0f px from where the "
                            "configured [mount] puts the docked UGV (gate %.0f px); it is "
                            "not used. Check the mount if calibration does not complete.",
                            float(gap.max()), self.calibration_gate_px)
            if len(self._calibration_px) >= self.calibration_frames:
                from recovery.calibration_cov import calibration_covariance

                frames = np.stack(self._calibration_px)
                self.set_calibration(calibrate(frames, self.scene))
                self.calibration_cov = calibration_covariance(
                    frames, self.scene, bias_px=self.calibration_bias_px)
            return "calibrating", {}, False
        if visible.sum() < 2:
            return "too few corners", {}, False
        start = time.perf_counter()
        outcome = self.tracker.update_corners(t, np.where(visible[:, None], px, np.nan),
                                              visible, self.config.noise.corner_sigma_px)
        tracker_ms = (time.perf_counter() - start) * 1e3
        accepted = bool(outcome.accepted)
        if not accepted:
            measurement = outcome.reason
        else:
            measurement = "restarted" if outcome.reason == "restarted" else "corners"
        return measurement, {"tracker": tracker_ms}, accepted

    def observe_tracks(self, t: float, v_left: float, v_right: float) -> None:
        """Measured track speeds (m/s, e.g. from UGV_STATUS) at ``t``: they drive the motion
        model between frames."""
        with self._lock:
            if self.tracker is not None and self.tracker.initialised:
                self.tracker.update_control(t, v_left, v_right)

    def world_estimate(self, estimate: Estimate) -> Estimate:
        """The tracker's estimate with the calibration's uncertainty added to its (x, y, yaw)
        covariance (:func:`recovery.calibration_cov.world_pose_covariance`): the trackers work
        in the F^W the calibration defines, so their covariance leaves out how far that F^W
        may lie from the real one. Unchanged when the calibration's covariance is unknown."""
        import dataclasses

        from recovery.calibration_cov import world_pose_covariance

        if self.calibration_cov is None:
            return estimate
        cov = np.array(estimate.cov, float)
        cov[:3, :3] += world_pose_covariance(self.scene, self.calibration_cov, estimate.x,
                                             estimate.y, estimate.yaw)
        cov.setflags(write=False)
        return dataclasses.replace(estimate, cov=cov)

    # ------------------------------------------------------------------ control
    def control(self, t: float, link_ok: bool = True, ugv_fault: bool = False
                ) -> tuple[State, Command, Estimate | None, dict]:
        """Supervisor and guidance at ``t``: the state, the command, the estimate, latencies.

        ``t`` is the control clock: finite and never before the previous call's (ValueError).
        Whether a detection was accepted is consumed here: the supervisor sees each accepted
        detection once, so a camera that stops loses the track after ``lost_timeout_s``."""
        start = time.perf_counter()
        try:
            t = float(t)
        except (TypeError, ValueError):
            raise ValueError(f"control: t must be a time in seconds, got {t!r}") from None
        if not math.isfinite(t):
            raise ValueError(f"control: t must be finite, got {t!r}")
        estimate = track_std = None
        with self._lock:
            if t < self._now:
                raise ValueError(f"control: t={t} is before the previous control time "
                                 f"{self._now}; the control clock must be monotonic")
            self._now = t
            detected, self._last_detected = self._last_detected, False
            consecutive, clock_fault = self._consecutive, self._clock_fault()
            if self.tracker is not None and self.tracker.initialised:
                if t > self.tracker.time:
                    self.tracker.predict(t)
                own = self.tracker.estimate()
                track_std = float(own.position_std)
                estimate = self.world_estimate(own)
        frame = self.controller.frame
        at_staging = docked = entry_fault = False
        position_std = None
        if estimate is not None:
            # The HOLD on position std: during ENTER (and the docked check) the whole, honest
            # std, calibration included: that is where centimetres matter and where the
            # calibration's part is small (it vanishes at the docked pose that defines F^W).
            # Elsewhere the tracker's own std, the measure of a track going stale: the
            # calibration's part is a fixed offset, metres away tens of cm that shrink as the
            # UGV comes in, and no reason to stop out there.
            entering = self.supervisor.state in (State.ENTER, State.DOCKED)
            position_std = float(estimate.position_std) if entering else track_std
            x, y, yaw = estimate.x, estimate.y, estimate.yaw
            lateral, along, yaw_err = frame.dock_errors(x, y, yaw)
            docked = bool(self.controller.docked)
            at_staging = bool(abs(x) < 0.10 and abs(yaw_err) < math.radians(10.0)
                              and frame.in_corridor_span(y))
            entry_fault = bool(self.supervisor.state is State.ENTER
                               and frame.in_corridor_span(y)
                               and frame.rail_violation(x, y, yaw))
        previous = self.supervisor.state
        state = self.supervisor.update(SupervisorInput(
            t=t, calibrated=self.calibration is not None, detected=detected,
            position_std=position_std, link_ok=link_ok, ugv_fault=ugv_fault,
            at_staging=at_staging, docked=docked, entry_fault=entry_fault,
            guidance_ok=self._guidance_ok, consecutive_detections=consecutive,
            clock_fault=clock_fault))
        self._guidance_ok = True
        if state is State.RETRY and previous is not State.RETRY:
            self.controller.reset()  # re-plan from here: back to staging, then in again
        if state.moving and estimate is not None:
            cmd = self.controller.step(t, estimate.state5)
            if cmd.docked and state is not State.DOCKED:
                state = self.supervisor.update(SupervisorInput(
                    t=t, calibrated=True, detected=detected,
                    position_std=position_std, link_ok=link_ok, ugv_fault=ugv_fault,
                    docked=True, consecutive_detections=consecutive,
                    clock_fault=clock_fault))
            mode = MODE_STOP if cmd.status == "stop" else MODE_DRIVE
            self._guidance_ok = cmd.status != "stop" or cmd.docked
            command = Command(t, float(cmd.v_left), float(cmd.v_right), mode, cmd.status)
            if state is State.DOCKED:
                command = Command.stop(t, "docked")
        else:
            if previous.moving and not state.moving:
                self.controller.reset()
            command = Command.stop(t, state.value.lower())
        self._last_command = command
        return state, command, estimate, {"control": (time.perf_counter() - start) * 1e3}

    # ------------------------------------------------------------------ one step
    def step(self, image: np.ndarray, t: float, link_ok: bool = True,
             ugv_fault: bool = False, now: float | None = None) -> StepResult:
        """Perceive then control: one camera frame taken at ``t`` (s).

        ``now``: the control clock (s) if the caller has one (then a frame stamped more than
        ``max_future_s`` after it is dropped); None: the frame stamp is the clock (see the
        module docstring)."""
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
                roi=None) -> StepResult:
        if now is None:  # the frame stamp is the clock; a dropped one does not move it
            now = self._now if measurement in STAMP_DROPS else max(float(t), self._now)
        if not math.isfinite(now):  # no usable time yet: nothing to decide, stop
            command = Command.stop(math.nan, "no time yet")
            return self._result(math.nan, self.supervisor.state, detection, measurement, None,
                                command, latency, roi)
        state, command, estimate, control_latency = self.control(now, link_ok, ugv_fault)
        latency.update(control_latency)
        latency["step"] = (time.perf_counter() - start) * 1e3
        return self._result(now, state, detection, measurement, estimate, command, latency,
                            roi)

    def _result(self, t, state, detection, measurement, estimate, command, latency,
                roi=None) -> StepResult:
        path = self.controller.reference_path
        ref = None if path is None else np.column_stack([path.x, path.y])
        predicted = self.controller.predicted_trajectory() if state.moving else None
        return StepResult(t, state, detection, measurement, estimate, command, ref, predicted,
                          latency, roi)
