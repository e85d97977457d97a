"""The controller interface shared by the MPC and the baseline: commands, parameters, bookkeeping.

A controller is built from plain parameters, then driven by the loop::

    ctrl.reset()
    cmd = ctrl.step(t, state)       # state = (x, y, yaw, v, omega) in F^W (m, m, rad, m/s, rad/s)
    cmd.v_left, cmd.v_right         # track speed commands, m/s
    cmd.status                      # "ok" | "fallback" | "stop"
    ctrl.docked                     # latched once the UGV sits on the frame within tolerance
    ctrl.reference_path             # ReferencePath (arrays) or None
    ctrl.predicted_trajectory()     # (M, 3) x, y, yaw the controller expects, for plots

Kinematic conventions as in :mod:`guidance.kinematics` (forward axis ``(-sin yaw, cos yaw)``).
Time ``t`` comes from the caller (s); nothing here reads the wall clock except the solver's own
duration measurement.

Actuation delay: a command computed at ``t`` acts from ``t + delay``. The controllers therefore
predict the state forward over ``delay`` with the commands already sent (the track speed
commands, not the measured speeds) and plan from there.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from guidance.frame import FrameGeometry
from guidance.kinematics import TrackLimits, TrackParams, body_velocity, step_pose, track_speeds
from guidance.path import PathParams, ReferencePath, plan_path

STATUSES = ("ok", "fallback", "stop")


@dataclass(frozen=True)
class TrackCommand:
    """Left/right track speed command (m/s) computed at ``t`` (s).

    status: "ok" (a fresh plan), "fallback" (the shifted previous plan after a failed or late
    solve), "stop" (a controlled stop: failures exhausted, invalid state, or docked).
    solve_ms: solver time of this step (ms, 0 for the baseline). docked: the UGV is on the frame
    within tolerance (the command then brings it to rest).
    """

    t: float
    v_left: float
    v_right: float
    status: str = "ok"
    solve_ms: float = 0.0
    docked: bool = False

    def __post_init__(self) -> None:
        if self.status not in STATUSES:
            raise ValueError(f"TrackCommand.status must be one of {STATUSES}, got {self.status!r}")
        if not (math.isfinite(self.v_left) and math.isfinite(self.v_right)):
            raise ValueError(f"TrackCommand speeds must be finite, got ({self.v_left}, "
                             f"{self.v_right})")


@dataclass(frozen=True)
class ControllerParams:
    """Parameters shared by every controller.

    period: nominal control period (s; the rate limit per step is accel_max * period).
    delay: actuation delay to compensate (s). lateral_tol / longitudinal_tol (m), yaw_tol (rad):
    docking tolerances. settle_speed: track speed (m/s) under which the UGV counts as at rest.
    max_retries: re-plans from the frame back to staging when the UGV came to rest off tolerance.
    """

    period: float = 0.1
    delay: float = 0.0
    lateral_tol: float = 0.03
    longitudinal_tol: float = 0.05
    yaw_tol: float = math.radians(2.0)
    settle_speed: float = 0.02
    max_retries: int = 2

    def __post_init__(self) -> None:
        if not (math.isfinite(self.period) and self.period > 0):
            raise ValueError(f"ControllerParams.period must be > 0 s, got {self.period}")
        if not (math.isfinite(self.delay) and self.delay >= 0):
            raise ValueError(f"ControllerParams.delay must be >= 0 s, got {self.delay}")
        for name in ("lateral_tol", "longitudinal_tol", "yaw_tol", "settle_speed"):
            if not getattr(self, name) > 0:
                raise ValueError(f"ControllerParams.{name} must be > 0, got {getattr(self, name)}")
        if self.max_retries < 0:
            raise ValueError(f"ControllerParams.max_retries must be >= 0, got {self.max_retries}")


def parse_state(state) -> np.ndarray:
    """``(x, y, yaw, v, omega)`` as a float array; raises ValueError on a wrong shape."""
    s = np.asarray(state, dtype=float).ravel()
    if s.shape != (5,):
        raise ValueError(f"state must be (x, y, yaw, v, omega), got shape {np.shape(state)}")
    return s


class ControllerBase:
    """Bookkeeping shared by the controllers: path, delay compensation, docking, stop ramp."""

    def __init__(self, frame: FrameGeometry, track: TrackParams, limits: TrackLimits,
                 path_params: PathParams, params: ControllerParams) -> None:
        self.frame, self.track, self.limits = frame, track, limits
        self.path_params, self.params = path_params, params
        self.reset()

    # ------------------------------------------------------------ lifecycle
    def reset(self) -> None:
        """Forget the path, the sent commands, failure counts and the docked latch."""
        self._path: ReferencePath | None = None
        self._progress = 0.0
        self._sent: deque[tuple[float, np.ndarray]] = deque(maxlen=64)
        self._last_u: np.ndarray | None = None
        self._docked = False
        self._stopped = False
        self._retries = 0
        self._last_t: float | None = None

    @property
    def docked(self) -> bool:
        """Whether the UGV has been seen docked (latched until :meth:`reset`)."""
        return self._docked

    @property
    def reference_path(self) -> ReferencePath | None:
        """The current reference path (None before the first step)."""
        return self._path

    def is_docked(self, x: float, y: float, yaw: float) -> bool:
        """Whether a pose is within the docking tolerances of the docked pose."""
        p = self.params
        return self.frame.is_docked(x, y, yaw, p.lateral_tol, p.longitudinal_tol, p.yaw_tol)

    # --------------------------------------------------------------- helpers
    def _predict(self, t: float, s: np.ndarray) -> np.ndarray:
        """Pose (x, y, yaw) at ``t + delay`` under the commands already sent."""
        x, y, yaw = s[0], s[1], s[2]
        delay = self.params.delay
        if delay <= 0 or not self._sent:
            return np.array([x, y, yaw])
        # command i (sent at ti) acts over [ti + delay, t_{i+1} + delay)
        times = [ti + delay for ti, _ in self._sent]
        cmds = [u for _, u in self._sent]
        t_now, t_end = t, t + delay
        for i, (ta, u) in enumerate(zip(times, cmds)):
            tb = times[i + 1] if i + 1 < len(times) else math.inf
            lo, hi = max(ta, t_now), min(tb, t_end)
            if hi > lo:
                x, y, yaw = step_pose(x, y, yaw, u[0], u[1], hi - lo, self.track)
        return np.array([x, y, yaw])

    def _previous_input(self, s: np.ndarray) -> np.ndarray:
        """Track speeds in force when the new command starts: the last one sent, else measured."""
        if self._last_u is not None:
            return self._last_u.copy()
        ul, ur = track_speeds(s[3], s[4], self.track)
        return self.limits.clip_speed(np.array([ul, ur]))

    def _ensure_path(self, pose: np.ndarray, s: np.ndarray) -> bool:
        """Plan when there is no path or the pose has left it; returns True when it re-planned."""
        pp = self.path_params
        if self._path is not None:
            t_proj, dist, dyaw = self._path.project(pose[0], pose[1], pose[2], self._progress)
            self._progress = max(self._progress, t_proj) if dist < 0.05 else t_proj
            i = int(np.searchsorted(self._path.t, self._progress, side="right") - 1)
            turning = self._path.direction[min(i, len(self._path.t) - 1)] == 0
            off = dist > pp.replan_distance or (dyaw > pp.replan_yaw and not turning)
            finished = self._progress >= self._path.t[-1] - 1e-6
            at_rest = abs(s[3]) < self.params.settle_speed and abs(s[4]) < 0.05
            retry = (finished and at_rest and not self.is_docked(*pose)
                     and self._retries < self.params.max_retries and self._path.label != "docked")
            if retry:
                self._retries += 1
            if not (off or retry):
                return False
        v_sigma = abs(s[3]) + self.track.gauge / 2 * abs(s[4])
        self._path = plan_path(pose[0], pose[1], pose[2], self.frame, pp, start_speed=v_sigma)
        self._progress = 0.0
        return True

    def _stop_command(self, t: float, u_prev: np.ndarray) -> np.ndarray:
        """Ramp both tracks towards zero at the acceleration limit."""
        return self.limits.rate_limit(np.zeros(2), u_prev, self.params.period)

    def _emit(self, t: float, u: np.ndarray, status: str, solve_ms: float = 0.0) -> TrackCommand:
        u = np.asarray(u, dtype=float)
        if not np.all(np.isfinite(u)):  # never emit NaN: stop instead
            prev = self._last_u if self._last_u is not None else np.zeros(2)
            u, status = self._stop_command(t, prev), "stop"
        u = self.limits.clip_speed(u)
        self._last_u = u.copy()
        self._sent.append((float(t), u.copy()))
        self._last_t = float(t)
        return TrackCommand(float(t), float(u[0]), float(u[1]), status, float(solve_ms),
                            self._docked)

    def _check_docked(self, pose: np.ndarray, s: np.ndarray) -> bool:
        if self._docked:
            return True
        v_track = abs(s[3]) + self.track.gauge / 2 * abs(s[4])
        path_done = self._path is not None and self._progress >= self._path.t[-1] - 0.5
        if path_done and self.is_docked(*pose) and v_track < 0.1:
            self._docked = True
        return self._docked

    def _common_step(self, t: float, state) -> tuple[np.ndarray, np.ndarray, np.ndarray] | TrackCommand:
        """Validate, predict and handle docked / stopped; returns (s, pose_at_delay, u_prev) or a
        finished command."""
        s = parse_state(state)
        if not math.isfinite(float(t)):
            raise ValueError(f"step: t must be finite, got {t}")
        u_prev = self._previous_input(s)
        if not np.all(np.isfinite(s)):  # no usable estimate: stop (not latched)
            return self._emit(t, self._stop_command(t, u_prev), "stop")
        pose = self._predict(t, s)
        if self._check_docked(s[:3], s):
            return self._emit(t, self._stop_command(t, u_prev), "stop")
        if self._stopped:
            return self._emit(t, self._stop_command(t, u_prev), "stop")
        return s, pose, u_prev

    def measured_body_velocity(self, u: np.ndarray) -> tuple[float, float]:
        """Model body velocity (v m/s, omega rad/s) of track speeds ``u``."""
        return body_velocity(u[0], u[1], self.track)
