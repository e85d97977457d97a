"""Config -> components: the one module that turns a :class:`~recovery.config.Config` into the
recovery loop's parts. The system, the CLI, the benchmarks and the HIL scenario all build them
here, so each configuration key is read in one place::

    detector   = make_detector(config)                     # KeypointDetector ([detector])
    tracker    = make_tracker("ekf", scene, config)        # EKF / smoother (recovery.tracking)
    controller = make_controller(config, period=0.1)       # [guidance] controller: MPC / baseline
    frame      = frame_geometry(config)                    # the hanging frame and its corridor
    supervisor = make_supervisor(config)                   # the state machine ([supervisor])
    link       = make_link(bus, config)                    # CommandLink ([can], [limits])
    rearm      = make_rearm(link, config)                  # RearmPolicy ([can] rearm_*)

The command from guidance to CAN is one type, :class:`guidance.controller.TrackCommand`;
:func:`recovery.loop.commands.send_command` hands it to the link.

Heavy dependencies (onnxruntime, casadi, gtsam, python-can) are imported inside the functions.
Units SI (m, s, rad) as in the configuration, whose ``_deg`` keys are converted here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from recovery.config import CONTROLLERS, Config


class _FromConfig:
    def __repr__(self) -> str:
        return "FROM_CONFIG"


#: a keyword's default meaning "the configuration's value" where None means something else
#: (``deadline_s=None``: no solver deadline)
FROM_CONFIG: Any = _FromConfig()


def solver_deadline(config: Config) -> float | None:
    """``[guidance] solver_deadline_s`` in s, None for 0 (no deadline)."""
    return config.guidance.solver_deadline_s or None


def controller_kwargs(config: Config) -> dict[str, Any]:
    """:func:`guidance.factory.make_controller`'s arguments that the configuration holds:
    frame and UGV sizes, track limits and gauge, entry and staging, the MPC's horizon and
    failure budget, and the docking tolerances of ``[supervisor]`` (yaw in rad)."""
    g, lim, s = config.guidance, config.limits, config.supervisor
    return dict(frame_length=config.frame.length, frame_width=config.frame.width,
                ugv_length=config.ugv.length, ugv_width=config.ugv.width,
                track_speed_max=lim.track_speed_max, track_accel_max=lim.track_accel_max,
                approach_speed=lim.approach_speed, track_gauge=lim.track_gauge, entry=g.entry,
                staging_distance=g.staging_distance, horizon_steps=g.horizon_steps, dt=g.dt,
                max_solver_failures=g.max_solver_failures, lateral_tol=s.docked_lateral_tol,
                yaw_tol=math.radians(s.docked_yaw_tol_deg), max_retries=s.max_retries)


def make_controller(config: Config, kind: str | None = None, *, period: float = 0.1,
                    delay: float = 0.0, deadline_s: Any = FROM_CONFIG, **overrides: Any) -> Any:
    """The docking controller of ``config``: ``kind`` "mpc" or "baseline" (default
    ``[guidance] controller``), stepped every ``period`` s, compensating ``delay`` s of
    actuation delay; ``deadline_s`` (s, None: none; default ``[guidance] solver_deadline_s``);
    ``overrides``: further :func:`guidance.factory.make_controller` arguments (the benchmarks'
    horizon, solver, measurement blend). Raises ValueError naming a bad argument."""
    from guidance.factory import make_controller as make

    kind = config.guidance.controller if kind is None else kind
    deadline = solver_deadline(config) if deadline_s is FROM_CONFIG else deadline_s
    kwargs = {**controller_kwargs(config), "period": period, "delay": delay,
              "deadline_s": deadline, **overrides}
    return make(kind, **kwargs)


def frame_geometry(config: Config) -> Any:
    """The hanging frame, its entry corridor and staging pose (guidance.frame.FrameGeometry)."""
    from guidance.frame import FrameGeometry

    return FrameGeometry(frame_length=config.frame.length, frame_width=config.frame.width,
                         ugv_length=config.ugv.length, ugv_width=config.ugv.width,
                         staging_distance=config.guidance.staging_distance,
                         entry=config.guidance.entry)


def track_model(config: Config) -> tuple[Any, Any]:
    """The crawler's nominal tracks and their limits: (guidance.kinematics.TrackParams with
    ``[limits] track_gauge``, TrackLimits with the speed and acceleration limits)."""
    from guidance.kinematics import TrackLimits, TrackParams

    lim = config.limits
    return (TrackParams(gauge=lim.track_gauge),
            TrackLimits(speed_max=lim.track_speed_max, accel_max=lim.track_accel_max))


def make_tracker(kind: str | None, scene: Any, config: Config) -> Any:
    """The tracker ("ekf" or "smoother"; default ``[tracker] kind``) for a calibrated
    :class:`~recovery.geometry.Scene` (recovery.tracking, the adapter to estimators/)."""
    from recovery.tracking import make_tracker as make

    return make(kind or config.tracker.kind, scene, config)


def make_detector(config: Config) -> Any:
    """The keypoint detector of ``[detector]`` (loads the ONNX model; onnxruntime)."""
    from recovery.keypoints.detector import KeypointDetector

    return KeypointDetector.from_config(config.detector)


def make_supervisor(config: Config) -> Any:
    """The recovery state machine with the ``[supervisor]`` thresholds."""
    from recovery.supervisor import Supervisor

    return Supervisor(config.supervisor)


def make_link(bus: Any, config: Config, **kwargs: Any) -> Any:
    """A :class:`~recovery.can.link.CommandLink` on ``bus`` with the ``[can]`` ids, rates and
    stale age and the ``[limits]`` speed limit; ``kwargs`` go to the link."""
    from recovery.can.link import CommandLink

    return CommandLink.from_config(bus, config.can, config.limits, **kwargs)


def make_rearm(link: Any, config: Config) -> Any:
    """The carrier's re-arm policy on ``link`` with ``[can] rearm_*``."""
    from recovery.can.rearm import RearmParams, RearmPolicy

    return RearmPolicy(link, RearmParams.from_config(config.can))


@dataclass(frozen=True)
class SystemSettings:
    """The recovery system's own knobs, resolved: back ends, CALIBRATE, time discipline.

    tracker: "ekf" | "smoother"; controller: "mpc" | "baseline"; calibration_frames (count),
    calibration_gate_px (px), calibration_bias_px (px), calibration_min_corners (3 or 4),
    calibration_max_residual_px (px, 0: no check), calibration_max_mount_shift_m (m) and
    calibration_max_mount_turn_deg (degrees; 0: no check);
    max_future_s (s), max_dropped_frames
    (count); solver_deadline_s (s, None: no deadline).
    """

    tracker: str
    controller: str
    calibration_frames: int
    calibration_gate_px: float
    calibration_bias_px: float
    calibration_min_corners: int
    calibration_max_residual_px: float
    calibration_max_mount_shift_m: float
    calibration_max_mount_turn_deg: float
    max_future_s: float
    max_dropped_frames: int
    solver_deadline_s: float | None


def system_settings(config: Config, *, solver_deadline_s: Any = FROM_CONFIG,
                    **overrides: Any) -> SystemSettings:
    """:class:`SystemSettings` from ``config``; an override that is not None replaces the
    configuration's value (``solver_deadline_s``: FROM_CONFIG for the config's, None for no
    deadline). Raises ValueError for an unknown back end (the keywords' values are checked by
    the parts that use them)."""
    s = config.supervisor
    values = dict(tracker=config.tracker.kind, controller=config.guidance.controller,
                  calibration_frames=s.calibration_frames,
                  calibration_gate_px=s.calibration_gate_px,
                  calibration_bias_px=config.noise.calibration_bias_px,
                  calibration_min_corners=s.calibration_min_corners,
                  calibration_max_residual_px=s.calibration_max_residual_px,
                  calibration_max_mount_shift_m=s.calibration_max_mount_shift_m,
                  calibration_max_mount_turn_deg=s.calibration_max_mount_turn_deg,
                  max_future_s=config.tracker.max_future_s,
                  max_dropped_frames=s.max_dropped_frames)
    unknown = set(overrides) - set(values)
    if unknown:
        raise TypeError(f"system_settings: unknown settings {sorted(unknown)}")
    values.update({k: v for k, v in overrides.items() if v is not None})
    if values["tracker"] not in ("ekf", "smoother"):
        raise ValueError(f"tracker must be 'ekf' or 'smoother', got {values['tracker']!r}")
    if values["controller"] not in CONTROLLERS:
        raise ValueError(f"controller must be 'mpc' or 'baseline', got {values['controller']!r}")
    deadline = (solver_deadline(config) if solver_deadline_s is FROM_CONFIG
                else solver_deadline_s)
    return SystemSettings(**values, solver_deadline_s=deadline)


def make_intake(config: Config, settings: SystemSettings) -> Any:
    """The frame intake (recovery.loop.intake) with its clock (time discipline) and CALIBRATE
    step, from the resolved settings and ``[noise] corner_sigma_px``."""
    from recovery.loop.calibration_step import CalibrationStep
    from recovery.loop.clock import FrameClock
    from recovery.loop.intake import FrameIntake

    return FrameIntake(FrameClock(settings.max_future_s, settings.max_dropped_frames),
                       CalibrationStep(settings.calibration_frames, settings.calibration_gate_px,
                                       settings.calibration_bias_px,
                                       settings.calibration_min_corners,
                                       settings.calibration_max_residual_px,
                                       settings.calibration_max_mount_shift_m,
                                       settings.calibration_max_mount_turn_deg),
                       config.noise.corner_sigma_px, config.supervisor.acquire_window)
