"""Configuration: one TOML file loaded into frozen dataclasses, validated at load.

A configuration file is complete: every section and key of ``recovery/data/default.toml`` must be
present (``ugv-recovery config`` prints the defaults to start from), except the few optional keys
that have a default in their dataclass (``camera.model``, ``detector.providers``,
``detector.sha256``, ``detector.zoom_*``, ``noise.calibration_bias_px``, ``tracker.max_gap_s``,
``tracker.max_future_s``, ``tracker.half_turn_by_motion``, ``guidance.controller``,
``guidance.solver_deadline_s``, ``supervisor.max_dropped_frames``,
``supervisor.acquire_max_misses``, ``supervisor.calibration_frames``,
``supervisor.calibration_gate_px``, ``supervisor.calibration_min_corners``,
``supervisor.calibration_max_residual_px``, ``supervisor.calibration_max_mount_shift_m``,
``supervisor.calibration_max_mount_turn_deg``, ``can.rearm_quiet_s``, ``can.rearm_max_per_min``), so
older files keep loading. An unknown key, a missing key, a value of the wrong type or a
physically impossible value raises :class:`ConfigError` with the dotted key in the message
(``camera.fx: must be > 0, got -1``).

Units are SI (metres, seconds) except where a key says otherwise (``_deg``, ``_px``, ``_hz``).
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import types
import typing
from dataclasses import dataclass, fields
from importlib import resources
from pathlib import Path
from typing import Any

DEFAULT_CONFIG_NAME = "default.toml"


class ConfigError(ValueError):
    """A configuration file or value is invalid; the message names the key."""


@dataclass(frozen=True)
class UgvConfig:
    """Body dimensions of the crawler UGV, metres (length along its Y, width along its X)."""

    length: float
    width: float
    height: float


@dataclass(frozen=True)
class FrameConfig:
    """The hanging frame at the world origin, metres (length along world Y, width along X)."""

    length: float
    width: float
    height: float


#: Lengths of OpenCV's pinhole distortion vector (k1 k2 p1 p2 [k3 [k4 k5 k6 [s1..s4 [tx ty]]]]).
PINHOLE_DISTORTION_LENGTHS = (4, 5, 8, 12, 14)
#: Camera models: "pinhole" (OpenCV's cv2 model) or "fisheye" (cv2.fisheye, k1..k4).
CAMERA_MODELS = ("pinhole", "fisheye")


@dataclass(frozen=True)
class CameraConfig:
    """Camera with OpenCV distortion, intrinsics in pixels at ``width`` x ``height``.

    ``model`` "pinhole" (default): OpenCV's model with 4, 5, 8, 12 or 14 coefficients;
    "fisheye": cv2.fisheye's equidistant model, 4 coefficients k1..k4. Optional key.
    """

    native_width: int
    native_height: int
    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    distortion: tuple[float, ...]
    model: str = "pinhole"


@dataclass(frozen=True)
class MountConfig:
    """Camera optical centre in F^W (m) and attitude (deg): yaw about Z from +Y, pitch down,
    roll."""

    x: float
    y: float
    z: float
    yaw_deg: float
    pitch_down_deg: float
    roll_deg: float


@dataclass(frozen=True)
class DetectorConfig:
    """Keypoint detector run time: model ("full" / "star" / a path; empty = shipped full),
    threads, input sizes (px); optional: onnxruntime execution providers in priority order
    (empty = CPU) and the model file's expected SHA-256 (empty = not checked, except the shipped
    models, which are always checked); the two-pass zoom of small UGVs in full-frame mode
    (``zoom_small_px``: sqrt-area threshold in original px, 0 = off; ``zoom_factor``: upsampling
    of the second pass, > 1; ``zoom_max_passes``: crops per frame; recovery.keypoints.zoom;
    on by default, 45 px x 1.25, see recovery/kpnet/MODELS.md "Two-pass zoom"); the zoom out
    for big, near UGVs (``zoom_out_scale``: a second full-frame pass at this share of the input
    scale, 0 = off; ``zoom_out_min_px``: its detections of at least this size are kept; on by
    default, x 0.5 and 60 px, MODELS.md "Zoom out")."""

    model: str
    threads: int
    input_width: int
    input_height: int
    roi_input_width: int
    roi_input_height: int
    providers: tuple[str, ...] = ()
    sha256: str = ""
    zoom_small_px: float = 45.0   # on: measured gains in the <20 and 20-45 px bands, MODELS.md
    zoom_factor: float = 1.25
    zoom_max_passes: int = 3
    zoom_out_scale: float = 0.5   # on: measured gains in the > 70 px band, MODELS.md
    zoom_out_min_px: float = 60.0


@dataclass(frozen=True)
class NoiseConfig:
    """Measurement and process noise the trackers assume."""

    corner_sigma_px: float
    accel_sigma: float
    yaw_accel_sigma: float
    slip_sigma: float
    gate_probability: float
    max_measurement_age_s: float
    #: the detector's systematic corner error (px) in the calibration's covariance; optional
    calibration_bias_px: float = 1.0


@dataclass(frozen=True)
class TrackerConfig:
    """Which tracker back end runs and its windows (s); optional: the gap after which a
    measurement restarts the track, how far ahead of the control clock a frame stamp may lie
    before it is dropped (issue 14, time discipline), and whether a track whose UGV moves
    against its track speeds is turned half a turn round (``estimators.base``; off only for a
    vehicle that can be pushed backwards against its tracks)."""

    kind: str
    lag_s: float
    command_timeout_s: float
    max_gap_s: float = 5.0
    max_future_s: float = 0.5
    half_turn_by_motion: bool = True


@dataclass(frozen=True)
class LimitsConfig:
    """Track speed (m/s) and acceleration (m/s^2) limits, cruise speed, effective track gauge
    (m)."""

    track_speed_max: float
    track_accel_max: float
    approach_speed: float
    track_gauge: float


#: Guidance controllers: the CasADi MPC, or the graceful baseline (guidance.factory.KINDS).
CONTROLLERS = ("mpc", "baseline")


@dataclass(frozen=True)
class GuidanceConfig:
    """Entry direction, staging distance (m), MPC horizon (steps of ``dt`` s), failure budget;
    optional: the controller ("mpc" or "baseline") and the MPC's solver deadline (s of wall
    clock; a slower solve counts as failed and the previous plan is used; 0 = no deadline, for
    simulations in simulated time)."""

    entry: str
    staging_distance: float
    horizon_steps: int
    dt: float
    max_solver_failures: int
    controller: str = "mpc"
    solver_deadline_s: float = 0.05


@dataclass(frozen=True)
class SupervisorConfig:
    """Thresholds of the recovery state machine."""

    acquire_frames: int
    lost_timeout_s: float
    max_position_std: float
    max_retries: int
    docked_lateral_tol: float
    docked_yaw_tol_deg: float
    #: camera frames dropped in a row (bad stamp, too old) that make it HOLD; optional
    max_dropped_frames: int = 5
    #: ACQUIRE -> APPROACH: frames without a detection allowed among the confirmation's window
    #: (``acquire_frames`` detections in the last ``acquire_frames + acquire_max_misses``
    #: frames; 0: in a row; at most ``acquire_frames``); optional
    acquire_max_misses: int = 3
    #: CALIBRATE: complete detections of the docked UGV averaged into the calibration; optional
    calibration_frames: int = 10
    #: CALIBRATE: a detection counts only with every corner this close (px, at the camera's
    #: working size) to where the configured mount puts the docked UGV's corner; optional
    calibration_gate_px: float = 40.0
    #: CALIBRATE: corners a detection must have found (3 or 4; 3: one corner may stay hidden
    #: in every frame, and the 3 seen determine the calibration exactly); optional
    calibration_min_corners: int = 3
    #: CALIBRATE: the 4 averaged corners must fit the UGV's rectangle to this RMS reprojection
    #: error (px); above it, with calibration_min_corners = 3, the corner with the lowest mean
    #: heatmap score is left out and the other 3 give the calibration; 0 = no check; optional
    calibration_max_residual_px: float = 3.0
    #: CALIBRATE: a calibration that puts the camera farther than this (m) from the configured
    #: [mount] is refused and CALIBRATE starts over (doubtful detections, or the camera moved);
    #: 0 = no check; optional
    calibration_max_mount_shift_m: float = 0.3
    #: CALIBRATE: ... or turned more than this (degrees) from it; 0 = no check; optional
    calibration_max_mount_turn_deg: float = 8.0

    @property
    def acquire_window(self) -> int:
        """Camera frames over which the confirmation counts detections (M-of-N's N)."""
        return self.acquire_frames + self.acquire_max_misses


@dataclass(frozen=True)
class CanConfig:
    """CAN bus (python-can interface, channel, bitrate), message ids, rates (Hz) and timeouts
    (s); optional: the carrier's re-arm policy after a latched UGV fault
    (:mod:`recovery.can.rearm`: quiet time in s, attempts per minute, 0 = never automatic)."""

    interface: str
    channel: str
    bitrate: int
    track_cmd_id: int
    heartbeat_id: int
    status_id: int
    command_rate_hz: float
    heartbeat_rate_hz: float
    command_stale_s: float
    watchdog_s: float
    rearm_quiet_s: float = 1.0
    rearm_max_per_min: int = 3


@dataclass(frozen=True)
class Config:
    """The whole configuration; one section per dataclass above."""

    ugv: UgvConfig
    frame: FrameConfig
    camera: CameraConfig
    mount: MountConfig
    detector: DetectorConfig
    noise: NoiseConfig
    tracker: TrackerConfig
    limits: LimitsConfig
    guidance: GuidanceConfig
    supervisor: SupervisorConfig
    can: CanConfig


def default_config_path() -> Path:
    """Path of the shipped default configuration inside the installed package."""
    return Path(str(resources.files("recovery") / "data" / DEFAULT_CONFIG_NAME))


def load_config(path: str | Path | None = None) -> Config:
    """Load and validate a configuration file; ``None`` loads the shipped defaults.

    Raises:
        ConfigError: unreadable file, TOML syntax error, or an invalid key or value (named).
    """
    path = default_config_path() if path is None else Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"cannot read config file {path}: {exc.strerror}") from exc
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from exc
    return config_from_dict(data, source=str(path))


def config_from_dict(data: dict[str, Any], source: str = "<dict>") -> Config:
    """Build a validated :class:`Config` from nested dictionaries (the parsed TOML)."""
    try:
        config = _build(Config, data, prefix="")
        _check_physics(config)
    except ConfigError as exc:
        raise ConfigError(f"{source}: {exc}") from None
    return config


def replace(config: Config, **sections: Any) -> Config:
    """Return a copy of ``config`` with whole sections replaced, re-validated."""
    new = dataclasses.replace(config, **sections)
    _check_physics(new)
    return new


def _build(cls: type, data: Any, prefix: str) -> Any:
    if not isinstance(data, dict):
        raise ConfigError(f"{prefix.rstrip('.') or 'config'}: expected a table")
    hints = typing.get_type_hints(cls)
    known = {f.name for f in fields(cls)}
    for key in data:
        if key not in known:
            raise ConfigError(f"{prefix}{key}: unknown key")
    values = {}
    for f in fields(cls):
        key = prefix + f.name
        if f.name not in data:
            if f.default is not dataclasses.MISSING:  # an optional key
                continue
            raise ConfigError(f"{key}: missing")
        values[f.name] = _coerce(hints[f.name], data[f.name], key)
    return cls(**values)


def _coerce(kind: Any, value: Any, key: str) -> Any:
    if dataclasses.is_dataclass(kind):
        return _build(kind, value, key + ".")
    if kind is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{key}: expected true/false, got {value!r}")
        return value
    if kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{key}: expected an integer, got {value!r}")
        return value
    if kind is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{key}: expected a number, got {value!r}")
        if not math.isfinite(value):
            raise ConfigError(f"{key}: must be finite, got {value!r}")
        return float(value)
    if kind is str:
        if not isinstance(value, str):
            raise ConfigError(f"{key}: expected a string, got {value!r}")
        return value
    origin = typing.get_origin(kind)
    if origin is tuple or (isinstance(kind, types.GenericAlias) and origin is tuple):
        if not isinstance(value, list):
            raise ConfigError(f"{key}: expected a list, got {value!r}")
        item = typing.get_args(kind)[0]
        return tuple(_coerce(item, v, f"{key}[{i}]") for i, v in enumerate(value))
    raise TypeError(f"unsupported config field type {kind!r} for {key}")


def _require(condition: bool, key: str, message: str, value: Any) -> None:
    if not condition:
        raise ConfigError(f"{key}: {message}, got {value!r}")


def _check_physics(c: Config) -> None:
    """Refuse physically impossible values; each message names the key."""
    for section in ("ugv", "frame"):
        for name in ("length", "width", "height"):
            v = getattr(getattr(c, section), name)
            _require(v > 0, f"{section}.{name}", "must be > 0", v)
    _require(c.ugv.width < c.frame.width, "ugv.width", f"must be < frame.width ({c.frame.width})",
             c.ugv.width)
    cam = c.camera
    for name in ("native_width", "native_height", "width", "height", "fx", "fy"):
        _require(getattr(cam, name) > 0, f"camera.{name}", "must be > 0", getattr(cam, name))
    _require(0 <= cam.cx < cam.width, "camera.cx", f"must lie in [0, {cam.width})", cam.cx)
    _require(0 <= cam.cy < cam.height, "camera.cy", f"must lie in [0, {cam.height})", cam.cy)
    _require(cam.model in CAMERA_MODELS, "camera.model", "must be 'pinhole' or 'fisheye'",
             cam.model)
    if cam.model == "fisheye":
        _require(len(cam.distortion) == 4, "camera.distortion",
                 "needs 4 coefficients (k1 k2 k3 k4) for camera.model = 'fisheye'", cam.distortion)
    else:
        _require(len(cam.distortion) in PINHOLE_DISTORTION_LENGTHS, "camera.distortion",
                 "needs 4, 5, 8, 12 or 14 coefficients (OpenCV's order)", cam.distortion)
    ground_z = -(c.ugv.height / 2 + c.frame.height)
    _require(c.mount.z > ground_z, "mount.z", f"must be above the ground (z = {ground_z:.3f})",
             c.mount.z)
    _require(0 < c.mount.pitch_down_deg < 90, "mount.pitch_down_deg", "must lie in (0, 90)",
             c.mount.pitch_down_deg)
    d = c.detector
    for name in ("threads", "input_width", "input_height", "roi_input_width", "roi_input_height"):
        _require(getattr(d, name) > 0, f"detector.{name}", "must be > 0", getattr(d, name))
    _require(d.sha256 == "" or (len(d.sha256) == 64
                                and all(ch in "0123456789abcdefABCDEF" for ch in d.sha256)),
             "detector.sha256", "must be empty or 64 hex digits", d.sha256)
    _require(d.zoom_small_px >= 0, "detector.zoom_small_px", "must be >= 0 (0 = off)",
             d.zoom_small_px)
    _require(1 < d.zoom_factor <= 8, "detector.zoom_factor", "must lie in (1, 8]", d.zoom_factor)
    _require(d.zoom_max_passes >= 1, "detector.zoom_max_passes", "must be >= 1",
             d.zoom_max_passes)
    _require(d.zoom_out_scale == 0 or 0.1 <= d.zoom_out_scale < 1, "detector.zoom_out_scale",
             "must lie in [0.1, 1) or be 0 (off)", d.zoom_out_scale)
    _require(d.zoom_out_min_px >= 0, "detector.zoom_out_min_px", "must be >= 0",
             d.zoom_out_min_px)
    n = c.noise
    for name in ("corner_sigma_px", "accel_sigma", "yaw_accel_sigma", "slip_sigma",
                 "max_measurement_age_s"):
        _require(getattr(n, name) > 0, f"noise.{name}", "must be > 0", getattr(n, name))
    _require(0 < n.gate_probability < 1, "noise.gate_probability", "must lie in (0, 1)",
             n.gate_probability)
    _require(c.tracker.kind in ("ekf", "smoother"), "tracker.kind", "must be 'ekf' or 'smoother'",
             c.tracker.kind)
    _require(c.tracker.lag_s > 0, "tracker.lag_s", "must be > 0", c.tracker.lag_s)
    _require(c.tracker.command_timeout_s > 0, "tracker.command_timeout_s", "must be > 0",
             c.tracker.command_timeout_s)
    lim = c.limits
    for name in ("track_speed_max", "track_accel_max", "approach_speed", "track_gauge"):
        _require(getattr(lim, name) > 0, f"limits.{name}", "must be > 0", getattr(lim, name))
    _require(lim.approach_speed <= lim.track_speed_max, "limits.approach_speed",
             f"must be <= limits.track_speed_max ({lim.track_speed_max})", lim.approach_speed)
    g = c.guidance
    _require(g.entry in ("reverse", "forward"), "guidance.entry", "must be 'reverse' or 'forward'",
             g.entry)
    _require(g.staging_distance > c.frame.length / 2, "guidance.staging_distance",
             "must lie beyond the frame's edge", g.staging_distance)
    _require(g.horizon_steps >= 2, "guidance.horizon_steps", "must be >= 2", g.horizon_steps)
    _require(g.dt > 0, "guidance.dt", "must be > 0", g.dt)
    _require(g.max_solver_failures >= 1, "guidance.max_solver_failures", "must be >= 1",
             g.max_solver_failures)
    _require(g.controller in CONTROLLERS, "guidance.controller", "must be 'mpc' or 'baseline'",
             g.controller)
    _require(0 <= g.solver_deadline_s <= MAX_SOLVER_DEADLINE_S, "guidance.solver_deadline_s",
             f"must lie in [0, {MAX_SOLVER_DEADLINE_S:g}] s (0: no deadline)",
             g.solver_deadline_s)
    s = c.supervisor
    _require(s.acquire_frames >= 1, "supervisor.acquire_frames", "must be >= 1", s.acquire_frames)
    _require(0 <= s.acquire_max_misses <= s.acquire_frames, "supervisor.acquire_max_misses",
             f"must lie in [0, acquire_frames = {s.acquire_frames}] (a confirmation needs "
             "detections in at least half of its frames)", s.acquire_max_misses)
    for name in ("lost_timeout_s", "max_position_std", "docked_lateral_tol", "docked_yaw_tol_deg"):
        _require(getattr(s, name) > 0, f"supervisor.{name}", "must be > 0", getattr(s, name))
    _require(s.max_retries >= 0, "supervisor.max_retries", "must be >= 0", s.max_retries)
    _check_time_discipline(c)
    can = c.can
    for name in ("track_cmd_id", "heartbeat_id", "status_id"):
        v = getattr(can, name)
        _require(0 <= v <= 0x7FF, f"can.{name}", "must be an 11-bit id (0..0x7FF)", v)
    ids = [can.track_cmd_id, can.heartbeat_id, can.status_id]
    _require(len(set(ids)) == 3, "can", "message ids must differ", ids)
    for name in ("bitrate", "command_rate_hz", "heartbeat_rate_hz", "command_stale_s",
                 "watchdog_s"):
        _require(getattr(can, name) > 0, f"can.{name}", "must be > 0", getattr(can, name))
    _check_safety_bounds(c)


#: Hard bounds of the system's knobs (recovery.system): an MPC solve may take at most this long
#: before it counts as failed (s; the control period is 0.1 s, a deadline beyond 1 s means
#: none); CALIBRATE averages at most this many frames; its gate is at most this wide (px: more
#: than a third of the 640 px working width would let a stray detection in).
MAX_SOLVER_DEADLINE_S = 1.0
MAX_CALIBRATION_FRAMES = 1000
MAX_CALIBRATION_GATE_PX = 200.0
MAX_MOUNT_SHIFT_M = 5.0
MAX_MOUNT_TURN_DEG = 90.0


def _check_time_discipline(c: Config) -> None:
    """The time-discipline keys (issue 14, finding 1; :mod:`recovery.system`)."""
    tr, s = c.tracker, c.supervisor
    age = c.noise.max_measurement_age_s
    _require(math.isfinite(tr.max_gap_s) and age < tr.max_gap_s <= 60.0, "tracker.max_gap_s",
             f"must lie in (noise.max_measurement_age_s = {age:g}, 60] s", tr.max_gap_s)
    _require(math.isfinite(tr.max_future_s) and 0 < tr.max_future_s <= 2.0,
             "tracker.max_future_s", "must lie in (0, 2] s", tr.max_future_s)
    _require(1 <= s.max_dropped_frames <= 100, "supervisor.max_dropped_frames",
             "must lie in [1, 100]", s.max_dropped_frames)
    _require(1 <= s.calibration_frames <= MAX_CALIBRATION_FRAMES, "supervisor.calibration_frames",
             f"must lie in [1, {MAX_CALIBRATION_FRAMES}]", s.calibration_frames)
    _require(0 < s.calibration_gate_px <= MAX_CALIBRATION_GATE_PX,
             "supervisor.calibration_gate_px", f"must lie in (0, {MAX_CALIBRATION_GATE_PX:g}] px",
             s.calibration_gate_px)
    _require(s.calibration_min_corners in (3, 4), "supervisor.calibration_min_corners",
             "must be 3 or 4", s.calibration_min_corners)
    _require(math.isfinite(s.calibration_max_residual_px)
             and 0 <= s.calibration_max_residual_px <= MAX_CALIBRATION_GATE_PX,
             "supervisor.calibration_max_residual_px",
             f"must lie in [0, {MAX_CALIBRATION_GATE_PX:g}] px (0: no check)",
             s.calibration_max_residual_px)
    _require(math.isfinite(s.calibration_max_mount_shift_m)
             and 0 <= s.calibration_max_mount_shift_m <= MAX_MOUNT_SHIFT_M,
             "supervisor.calibration_max_mount_shift_m",
             f"must lie in [0, {MAX_MOUNT_SHIFT_M:g}] m (0: no check)",
             s.calibration_max_mount_shift_m)
    _require(math.isfinite(s.calibration_max_mount_turn_deg)
             and 0 <= s.calibration_max_mount_turn_deg <= MAX_MOUNT_TURN_DEG,
             "supervisor.calibration_max_mount_turn_deg",
             f"must lie in [0, {MAX_MOUNT_TURN_DEG:g}] deg (0: no check)",
             s.calibration_max_mount_turn_deg)
    bias = c.noise.calibration_bias_px
    _require(math.isfinite(bias) and 0 <= bias <= 20.0, "noise.calibration_bias_px",
             "must lie in [0, 20] px", bias)


#: Hard limits of the safety-relevant keys (issue 14): a value outside is a load-time error that
#: names the key and the limit. (key, lowest, highest); None = no bound on that side.
SAFETY_BOUNDS: dict[str, tuple[float | None, float | None]] = {
    "can.watchdog_s": (None, 0.5),
    "can.command_stale_s": (None, 0.5),
    "can.command_rate_hz": (20.0, 500.0),
    "can.heartbeat_rate_hz": (4.0, 100.0),
    "supervisor.lost_timeout_s": (None, 5.0),
    "limits.track_accel_max": (None, 5.0),
}


def _dbc_track_speed_limit() -> float:
    """Largest |TRACK_CMD speed| the shipped DBC can carry (m/s)."""
    from recovery.can.protocol import TRACK_CMD, signal_range  # lazy: cantools

    lo_l, hi_l = signal_range(TRACK_CMD, "LeftSpeed")
    lo_r, hi_r = signal_range(TRACK_CMD, "RightSpeed")
    return min(-lo_l, hi_l, -lo_r, hi_r)


def _check_safety_bounds(c: Config) -> None:
    """Upper limits and cross-checks of the CAN/vehicle keys; each message names key and limit."""
    for key, (lo, hi) in SAFETY_BOUNDS.items():
        section, name = key.split(".")
        v = getattr(getattr(c, section), name)
        if lo is not None:
            _require(v >= lo, key, f"must be >= {lo:g}", v)
        if hi is not None:
            _require(v <= hi, key, f"must be <= {hi:g} (hard limit)", v)
    can = c.can
    min_watchdog = 2.0 / can.command_rate_hz
    _require(can.watchdog_s >= min_watchdog - 1e-12, "can.watchdog_s",
             f"must span at least two TRACK_CMD periods (>= {min_watchdog:g} s at "
             f"can.command_rate_hz = {can.command_rate_hz:g})", can.watchdog_s)
    _require(can.command_stale_s >= 1.0 / can.command_rate_hz, "can.command_stale_s",
             f"must be >= one TRACK_CMD period ({1.0 / can.command_rate_hz:g} s)",
             can.command_stale_s)
    _require(0.5 <= can.rearm_quiet_s <= 60.0, "can.rearm_quiet_s",
             "must lie in [0.5, 60] s (the UGV needs 0.5 s of clean STOP before a re-arm)",
             can.rearm_quiet_s)
    _require(0 <= can.rearm_max_per_min <= 10, "can.rearm_max_per_min",
             "must lie in [0, 10] (0: never re-arm automatically)", can.rearm_max_per_min)
    speed_limit = _dbc_track_speed_limit()
    _require(c.limits.track_speed_max <= speed_limit, "limits.track_speed_max",
             f"must be <= {speed_limit:g} m/s (the DBC's TRACK_CMD speed range)",
             c.limits.track_speed_max)
