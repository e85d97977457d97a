"""Closed-loop recovery runs in the simulated world, with nothing of the library mocked.

    rendered camera frame -> RecoverySystem (ONNX detector -> tracker -> supervisor + guidance)
    -> CommandLink on a python-can virtual bus -> simulated UGV ECU -> crawler plant -> world

The world owns the clock: physics, ECU and link are stepped every ``physics_dt`` seconds of
simulated time, the camera fires at ``camera_rate_hz`` and the system steps on each frame, so a
run is deterministic for its seed and runs faster or slower than real time as the CPU allows.

A run starts with the UGV on the frame (the CALIBRATE frames: the camera-to-world calibration is
computed from them, as the paper does), then places the UGV at its start pose, "coming back", and
ends when the UGV is docked and at rest, the supervisor aborts, or time runs out.

``perception="synthetic"`` replaces render + detector by the true corner pixels plus Gaussian
noise, outliers and dropouts (for fast Monte-Carlo sweeps); everything else is the same.

A latched UGV fault (WATCHDOG, E2E, RANGE, SECOND_SENDER) is re-armed by the library's carrier
policy (:class:`recovery.can.rearm.RearmPolicy`, ``[can] rearm_*``), ticked after every control
step with the mode the system commands, as a carrier would; its attempts are in
``ScenarioResult.rearms``.
"""

from __future__ import annotations

import logging
import math
import uuid
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from recovery.config import Config
from recovery.geometry import Scene, invert_transform
from recovery.supervisor import State

log = logging.getLogger(__name__)

#: The ECU reports HEARTBEAT until the link's first heartbeats reach it: a UGV fault in the
#: first this many seconds (s) is start-up, not a fault of the run.
ECU_STARTUP_S = 0.5
#: Docked means DOCKED with both tracks slower than DOCKED_REST_SPEED (m/s) for longer than
#: DOCKED_REST_S (s) ...
DOCKED_REST_SPEED = 0.01
DOCKED_REST_S = 0.3
#: ... and, for the score, the UGV's centre within this distance (m) of the frame along its axis.
DOCKED_AXIAL_TOL = 0.05
#: The run ends as "calibration failed" when the UGV has not been placed this long (s) after
#: the calibration time.
CALIBRATION_TIMEOUT_S = 10.0


def link_usable(health) -> bool:
    """Whether the system may drive on this link health: OK, or STARTING (running, no
    UGV_STATUS yet, within the status timeout of the start)."""
    from recovery.can.link import LinkState

    return health.state in (LinkState.OK, LinkState.STARTING)


@dataclass
class _Run:
    """The loop's state: simulated time (s), the frame log and the run's milestones."""

    t: float = 0.0
    frames: list[FrameLog] = field(default_factory=list)
    approach_t0: float | None = None   #: when the UGV was placed at its start pose (s)
    rest_since: float | None = None    #: DOCKED and at rest since (s)
    reason: str = "timeout"
    docked_state: bool = False         #: ended DOCKED and at rest

    @property
    def placed(self) -> bool:
        return self.approach_t0 is not None


@dataclass(frozen=True)
class ScenarioParams:
    """One closed-loop run.

    Attributes:
        seed: drives the start pose, scene, camera mount error, noise and faults.
        start: (x m, y m, yaw rad) in F^W where the UGV comes back from; None: random (seeded).
        kind: ground kind of the rendered scene; None: random.
        perception: "rendered" (renderer + ONNX detector) or "synthetic" (noisy true corners).
        tracker, controller: back ends of the system.
        camera_rate_hz: camera frames per simulated second (the system steps on each).
        physics_dt: world step (s); ECU and CAN link are serviced at this rate.
        max_time_s: give up after this much simulated time after calibration.
        calibration_s: time the UGV stands on the frame at the start (CALIBRATE; none with
            ``calibration="mount"``).
        corner_noise_px, outlier_rate, dropout_rate: synthetic perception only.
        slip: the plant's nominal longitudinal slip; terrain_slip_sigma its terrain noise.
        mount_error: perturb the true camera pose from the configured mount (calibration fixes
            it).
        can_faults: a ``hil.ecu_faults.FaultPlan`` on the ECU's receive path, or None.
        calibration: "detect" (the paper's CALIBRATE from detections of the UGV on the frame) or
            "mount" (the configured mount as a saved calibration: the true camera then differs
            from it by the mount error, if any).
    """

    seed: int = 0
    start: tuple[float, float, float] | None = None
    kind: str | None = None
    perception: str = "rendered"
    tracker: str = "ekf"
    controller: str = "mpc"
    camera_rate_hz: float = 10.0
    physics_dt: float = 0.01
    max_time_s: float = 60.0
    calibration_s: float = 1.0
    corner_noise_px: float = 1.5
    outlier_rate: float = 0.02
    dropout_rate: float = 0.05
    slip: float = 0.03
    terrain_slip_sigma: float = 0.0
    mount_error: bool = True
    can_faults: Any = None
    calibration: str = "detect"

    def __post_init__(self) -> None:
        if self.calibration not in ("detect", "mount"):
            raise ValueError(f"calibration must be 'detect' or 'mount', got {self.calibration!r}")
        if self.perception not in ("rendered", "synthetic"):
            raise ValueError(f"perception must be 'rendered' or 'synthetic', got "
                             f"{self.perception!r}")
        for name in ("camera_rate_hz", "physics_dt", "max_time_s", "calibration_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)!r}")


@dataclass
class FrameLog:
    """What happened at one camera frame (s, m, rad, m/s)."""

    t: float
    state: str
    true_pose: tuple[float, float, float]
    estimate: tuple[float, float, float] | None
    cov_xy: list[list[float]] | None
    command: tuple[float, float, str]
    detected: bool
    measurement: str
    latency_ms: dict[str, float]


@dataclass
class ScenarioResult:
    """Outcome and per-frame log of one run."""

    params: ScenarioParams
    docked: bool
    reason: str
    lateral_err_cm: float
    yaw_err_deg: float
    time_s: float
    detection_rate: float
    frames: list[FrameLog] = field(default_factory=list)
    transitions: list[tuple[float, str, str, str]] = field(default_factory=list)
    reference_path: np.ndarray | None = None
    calibration_error_cm: float = float("nan")
    #: the re-arm policy's attempts (t, number, faults, reason, outcome)
    rearms: list[dict[str, Any]] = field(default_factory=list)

    def summary(self) -> dict[str, Any]:
        """JSON-friendly figures (the demo's summary.json)."""
        steps = [f.latency_ms.get("step") for f in self.frames if "step" in f.latency_ms]
        stages: dict[str, list[float]] = {}
        for f in self.frames:
            for k, v in f.latency_ms.items():
                stages.setdefault(k, []).append(v)
        return {
            "docked": self.docked, "reason": self.reason,
            "lateral_err_cm": round(self.lateral_err_cm, 2),
            "yaw_err_deg": round(self.yaw_err_deg, 2), "time_s": round(self.time_s, 2),
            "detection_rate": round(self.detection_rate, 3),
            "step_ms_median": round(float(np.median(steps)), 2) if steps else None,
            "stage_ms_median": {k: round(float(np.median(v)), 2) for k, v in stages.items()},
            "frames": len(self.frames), "seed": self.params.seed,
            "tracker": self.params.tracker, "controller": self.params.controller,
            "perception": self.params.perception,
            "calibration_error_cm": round(self.calibration_error_cm, 2),
            "transitions": [{"t": round(t, 2), "from": a, "to": b, "reason": r}
                            for t, a, b, r in self.transitions],
            "rearms": self.rearms,
        }


def random_start(rng: np.random.Generator, scene: Scene) -> tuple[float, float, float]:
    """A start pose 2.5-7 m in front of the frame, in view, any heading."""
    for _ in range(1000):
        y = rng.uniform(2.5, 7.0)
        x = rng.uniform(-1, 1) * min(0.35 * (y + 2.0), 2.5)
        yaw = rng.uniform(-math.pi, math.pi)
        px, front = scene.project_corners(scene.ugv_pose(x, y, yaw))
        if front.all() and scene.camera.in_image(px, margin=10).all():
            return float(x), float(y), float(yaw)
    raise RuntimeError("no start pose in view")


def _synthetic_detection(rng: np.random.Generator, truth_px: np.ndarray, in_view: np.ndarray,
                         p: ScenarioParams):
    from recovery.keypoints.types import UgvDetection

    if rng.random() < p.dropout_rate or in_view.sum() < 2:
        return None
    px = truth_px + rng.normal(0.0, p.corner_noise_px, truth_px.shape)
    outlier = rng.random(4) < p.outlier_rate
    px[outlier] += rng.uniform(-25, 25, (int(outlier.sum()), 2))
    px[~in_view] = np.nan
    return UgvDetection(corners=px, present=in_view.copy(), inferred=np.zeros(4, bool),
                        scores=np.where(in_view, 0.9, 0.0), score=0.9)


class Scenario:
    """One closed-loop run; :meth:`run` returns a :class:`ScenarioResult`.

    Args:
        config: the library configuration (the same file the carrier would use).
        params: the run.
        recording: optional ``recovery.offline.recording.RecordingWriter``.
        can_log: optional path of a CAN log of all traffic (.log / .asc / .blf).
        on_frame: called with (frame log, image or None, StepResult) after every camera frame.
        detector: a shared KeypointDetector (rendered perception); None builds the shipped one.
    """

    def __init__(self, config: Config, params: ScenarioParams, *, recording: Any = None,
                 can_log: str | Path | None = None,
                 on_frame: Callable[[FrameLog, np.ndarray | None, Any], None] | None = None,
                 detector: Any = None) -> None:
        self.config, self.params = config, params
        self.recording, self.can_log, self.on_frame = recording, can_log, on_frame
        self.detector = detector

    def run(self) -> ScenarioResult:
        from hil.bus import open_bus
        from hil.ecu import EcuParams, UgvEcu
        from hil.ecu_faults import FaultInjector
        from hil.plant import CrawlerPlant, PlantParams
        from hil.render import SimulatedCamera, jitter_camera
        from recovery import components
        from recovery.calibration import Calibration
        from recovery.can.protocol import Protocol
        from recovery.offline.canlog import CanRecorder
        from recovery.system import RecoverySystem

        c, p = self.config, self.params
        rng = np.random.default_rng([p.seed, 0x5CE])
        mount_scene = Scene.from_config(c)
        T_world_cam = invert_transform(mount_scene.T_cam_world)
        if p.mount_error:
            T_world_cam = jitter_camera(T_world_cam, rng, 1.0, 0.5, 0.5, 0.02)
        true_scene = Scene.from_config(c, T_world_cam=T_world_cam)
        start = p.start or random_start(rng, true_scene)

        channel = f"scenario-{uuid.uuid4().hex[:10]}"
        carrier_bus, ugv_bus = open_bus("virtual", channel), open_bus("virtual", channel)
        recorder, buses = None, [carrier_bus, ugv_bus]
        if self.can_log is not None:
            buses.append(open_bus("virtual", channel))
            recorder = CanRecorder(buses[-1], self.can_log).start()
        protocol = Protocol.from_config(c.can)
        self._can_tap = None
        if self.recording is not None:  # the recording's own listener on the bus (decoded CAN)
            buses.append(open_bus("virtual", channel))
            self._can_tap = (buses[-1], protocol)
        plant = CrawlerPlant(PlantParams.from_config(c, slip=p.slip,
                                                     terrain_slip_sigma=p.terrain_slip_sigma),
                             x=0.0, y=0.0, yaw=0.0, seed=p.seed)
        faults = None if p.can_faults is None else FaultInjector(p.can_faults)
        ecu = UgvEcu(ugv_bus, plant, EcuParams.from_config(c), protocol, step_plant=False,
                     faults=faults)
        link = components.make_link(carrier_bus, c)
        self.rearm = components.make_rearm(link, c)
        camera = None
        if p.perception == "rendered":
            camera = SimulatedCamera(true_scene, seed=p.seed, kind=p.kind)
        # synthetic corners carry no systematic error: the calibration's covariance has none
        bias = {"calibration_bias_px": 0.0} if p.perception == "synthetic" else {}
        system = RecoverySystem(c, tracker=p.tracker, controller=p.controller,
                                detector=self.detector, control_period=1.0 / p.camera_rate_hz,
                                actuation_delay=0.05, solver_deadline_s=None, **bias)
        if p.calibration == "mount":
            system.set_calibration(Calibration(invert_transform(mount_scene.T_cam_world), 0.0, 0))
        self.system = system
        try:
            result = self._loop(system, plant, ecu, link, camera, true_scene, start, rng)
            result.rearms = [a.as_dict() for a in self.rearm.attempts]
            if system.calibration is not None:
                result.calibration_error_cm = 100 * float(np.linalg.norm(
                    system.calibration.T_world_cam[:3, 3] - T_world_cam[:3, 3]))
            return result
        finally:
            link.close()
            ecu.step(plant.t)
            if recorder is not None:
                recorder.stop()
            for bus in buses:
                bus.shutdown()

    def _loop(self, system, plant, ecu, link, camera, scene: Scene, start, rng
              ) -> ScenarioResult:
        p = self.params
        frame_dt = 1.0 / p.camera_rate_hz
        steps_per_frame = max(1, int(round(frame_dt / p.physics_dt)))
        dt = frame_dt / steps_per_frame
        run = _Run()
        self._record_truth(scene)
        while True:
            self._place_when_calibrated(system, plant, start, run)
            pose = plant.pose
            step, image = self._perceive_and_step(system, plant, link, camera, scene, rng,
                                                  run.t, pose)
            self._command(link, step, run.t)
            self._log_frame(run, step, image, pose)
            reason = self._stop_reason(step, plant, run)
            if reason is not None:
                run.reason = reason
                break
            for _ in range(steps_per_frame):
                link.service(run.t)
                ecu.step(run.t)
                self._record_can(run.t)
                plant.step(dt)
                run.t += dt
        return self._score(system, plant, run)

    def _record_truth(self, scene: Scene) -> None:
        """The true camera pose, once at the start of a recording."""
        if self.recording is None:
            return
        T_world_cam = invert_transform(scene.T_cam_world)
        self.recording.write("/calibration", 0.0, {"T_world_cam_true": T_world_cam})
        self.recording.write_transform(0.0, T_world_cam, "world", "camera_true")

    def _place_when_calibrated(self, system, plant, start, run: _Run) -> None:
        """Put the UGV at its start pose once the system has its calibration and the CALIBRATE
        frames are over. A saved calibration ("mount") needs no CALIBRATE frames: the UGV starts
        coming back at once (on the frame it would be seen docked before it ever left)."""
        calibrating = self.params.calibration == "detect" and run.t < self.params.calibration_s
        if run.placed or system.calibration is None or calibrating:
            return
        plant.set_pose(*start)
        run.approach_t0 = run.t
        log.info("%.2f s calibrated; the UGV comes back from (%.2f, %.2f) m, yaw %.0f deg",
                 run.t, start[0], start[1], math.degrees(start[2]))

    def _perceive_and_step(self, system, plant, link, camera, scene: Scene, rng, t: float,
                           pose) -> tuple[Any, np.ndarray | None]:
        """One camera frame at ``t``: render it (or draw the synthetic corners), feed the UGV's
        track speeds and the link's health, and step the system; returns (StepResult, image)."""
        x, y, yaw = pose
        T_true = scene.ugv_pose(x, y, yaw)
        image = None
        if camera is not None:
            v = plant.state().v_forward
            image = camera.capture(T_true, velocity=(-v * math.sin(yaw), v * math.cos(yaw),
                                                     0.0)).image
        health = link.health(t)
        status = health.ugv_status
        if status is not None and self.recording is not None:
            self.recording.write("/tracks", t, {"left": status.left, "right": status.right})
        if status is not None and system.tracker is not None:
            system.observe_tracks(t, status.left, status.right)
        link_ok = link_usable(health)
        ugv_fault = bool(status is not None and status.stopped_by_fault and t > ECU_STARTUP_S)
        if image is not None:
            return system.step(image, t, link_ok=link_ok, ugv_fault=ugv_fault), image
        truth_px, front = scene.project_corners(T_true)
        in_view = front & scene.camera.in_image(np.nan_to_num(truth_px, nan=-1e6))
        det = _synthetic_detection(rng, truth_px, in_view, self.params)
        return system.step_detection(det, t, link_ok=link_ok, ugv_fault=ugv_fault), None

    def _command(self, link, step, t: float) -> None:
        """Send the step's command on the link and tick the re-arm policy with its mode."""
        from recovery.loop.commands import send_command, track_mode

        send_command(link, step.command, stamp=t)
        self.rearm.tick(track_mode(step.command), link.health(t))

    def _log_frame(self, run: _Run, step, image, pose) -> None:
        """The frame's log entry, its recording and the ``on_frame`` callback."""
        est, cmd = step.estimate, step.command
        frame = FrameLog(
            t=run.t, state=step.state.value, true_pose=tuple(pose),
            estimate=None if est is None else (est.x, est.y, est.yaw),
            cov_xy=None if est is None else np.asarray(est.cov)[:2, :2].tolist(),
            command=(cmd.v_left, cmd.v_right, cmd.mode),
            detected=step.measurement == "corners",
            measurement=step.measurement, latency_ms=step.latency_ms)
        run.frames.append(frame)
        self._record(run.t, image, step, tuple(pose))
        if self.on_frame is not None:
            self.on_frame(frame, image, step)

    def _stop_reason(self, step, plant, run: _Run) -> str | None:
        """Why the run ends after this frame, or None: docked and at rest, abort, timeout of
        the approach, or no calibration."""
        t, p = run.t, self.params
        if step.state is State.DOCKED:
            moving = max(abs(v) for v in plant.track_speeds) > DOCKED_REST_SPEED
            if moving:
                run.rest_since = None
            elif run.rest_since is None:
                run.rest_since = t
            if run.rest_since is not None and t - run.rest_since > DOCKED_REST_S:
                run.docked_state = True
                return "docked"
        if step.state is State.ABORT:
            return "abort"
        if run.placed and t - run.approach_t0 > p.max_time_s:
            return f"timeout in {step.state.value}"
        if not run.placed and t > p.calibration_s + CALIBRATION_TIMEOUT_S:
            return "calibration failed"
        return None

    def _score(self, system, plant, run: _Run) -> ScenarioResult:
        """The result: docked within the supervisor's tolerances, errors, detection rate over
        the approach, the transitions and the last reference path."""
        x, y, yaw = plant.pose
        lateral, _, yaw_err = system.controller.frame.dock_errors(x, y, yaw)
        tol = self.config.supervisor
        docked = bool(run.docked_state and abs(lateral) <= tol.docked_lateral_tol
                      and abs(math.degrees(yaw_err)) <= tol.docked_yaw_tol_deg
                      and abs(y) <= DOCKED_AXIAL_TOL)
        reason = run.reason
        if run.docked_state and not docked:
            reason = "docked off tolerance"
        moving_frames = [f for f in run.frames if f.t >= (run.approach_t0 or 0.0)]
        rate = (sum(f.detected for f in moving_frames) / len(moving_frames)) if moving_frames \
            else 0.0
        ref = system.controller.reference_path
        return ScenarioResult(
            params=self.params, docked=docked, reason=reason, lateral_err_cm=100 * lateral,
            yaw_err_deg=math.degrees(yaw_err),
            time_s=run.t - (run.approach_t0 if run.placed else run.t), detection_rate=rate,
            frames=run.frames,
            transitions=[(tr.t, tr.source.value, tr.target.value, tr.reason)
                         for tr in system.supervisor.transitions],
            reference_path=None if ref is None else np.column_stack([ref.x, ref.y]))

    def _record(self, t: float, image, step, true_pose) -> None:
        rec = self.recording
        if rec is None:
            return
        calibration = self.system.calibration
        if calibration is not None and not getattr(self, "_calibration_recorded", False):
            self._calibration_recorded = True
            rec.write("/calibration", t, {"T_world_cam": calibration.T_world_cam,
                                          "reproj_px": calibration.reproj_px,
                                          "n_frames": calibration.n_frames,
                                          "n_corners": calibration.n_corners,
                                          "cov": self.system.calibration_cov,
                                          "bias_px": self.system.calibration_bias_px})
            rec.write_transform(t, calibration.T_world_cam, "world", "camera")
        scene = self.system.scene
        if image is not None:
            size = [int(image.shape[1]), int(image.shape[0])]
        else:
            size = [int(scene.camera.width), int(scene.camera.height)]
        camera = scene.camera if size == [scene.camera.width, scene.camera.height] \
            else scene.camera.scaled(*size)
        key = (tuple(size), camera.model, camera.K.tobytes(), camera.distortion.tobytes())
        if key != getattr(self, "_camera_recorded", None):  # at the start, and on a change
            self._camera_recorded = key
            rec.write_camera_calibration(t, camera)
        if image is not None:
            rec.write_image(t, image)
        det = step.detection
        roi = None if step.roi is None else [float(v) for v in step.roi]
        if det is not None:
            rec.write("/detection", t, {"corners": det.corners, "present": det.present,
                                        "inferred": det.inferred, "scores": det.scores,
                                        "score": det.score, "image_size": size, "roi": roi})
        else:
            rec.write("/detection", t, {"corners": None, "image_size": size, "roi": roi})
        rec.write_annotations(t, det, roi)
        if step.estimate is not None:
            e = step.estimate
            rec.write("/estimate", t, {"x": e.x, "y": e.y, "yaw": e.yaw, "v": e.v,
                                       "omega": e.omega, "cov": np.asarray(e.cov)})
            T_est = scene.ugv_pose(e.x, e.y, e.yaw)
            rec.write_transform(t, T_est, "world", "ugv")
            u = self.config.ugv
            rec.write_estimate_scene(t, T_est, np.asarray(e.cov), (u.width, u.length, u.height))
        path = self.system.controller.reference_path
        if path is not getattr(self, "_path_recorded", None):  # a new plan (or none any more)
            self._path_recorded = path
            rec.write_reference_path(t, [] if path is None else [
                scene.ugv_pose(float(x), float(y), float(a))
                for x, y, a in zip(path.x, path.y, path.yaw, strict=True)])
        rec.write("/command", t, {"v_left": step.command.v_left, "v_right": step.command.v_right,
                                  "mode": step.command.mode,
                                  "status": step.command.reason or step.command.status,
                                  "state": step.state.value})
        transitions = self.system.supervisor.transitions
        done = getattr(self, "_transitions_recorded", 0)
        rec.write("/supervisor", t, {
            "state": step.state.value, "measurement": str(step.measurement),
            "transitions": [{"t": tr.t, "from": tr.source.value, "to": tr.target.value,
                             "reason": tr.reason} for tr in transitions[done:]]})
        self._transitions_recorded = len(transitions)
        rec.write("/ground_truth", t, {"x": true_pose[0], "y": true_pose[1],
                                       "yaw": true_pose[2]})
        rec.write_transform(t, scene.ugv_pose(*true_pose), "world", "ugv_true")

    def _record_can(self, t: float) -> None:
        """Every CAN frame the recording's listener has received, decoded, at time ``t``."""
        tap = getattr(self, "_can_tap", None)
        if tap is None or self.recording is None:
            return
        bus, protocol = tap
        while (msg := bus.recv(0.0)) is not None:
            self.recording.write_can(t, msg, protocol)
