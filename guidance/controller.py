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
#: Progress (s) within this of the path's end counts as the end (float round-off of the times).
PATH_END_TOL_S = 1e-6
#: Command modes: the track speeds apply ("drive"), or the UGV comes to rest ("stop"); the CAN
#: link sends them as TRACK_CMD's mode (recovery.can.protocol.TrackMode DRIVE / STOP).
MODE_DRIVE = "drive"
MODE_STOP = "stop"


@dataclass(frozen=True)
class TrackCommand:
    """Left/right track speed command (m/s) decided at ``t`` (s): the one command type from
    guidance through the recovery system to the CAN link.

    status: "ok" (a fresh plan), "fallback" (the shifted previous plan after a failed or late
    solve), "stop" (a controlled stop: failures exhausted, invalid state, or docked; or a stop
    the system decided, see ``reason``).
    solve_ms: solver time of this step (ms, 0 for the baseline). docked: the UGV is on the frame
    within tolerance (the command then brings it to rest).
    reason: why the system commands a stop when it, not the controller, decides it (the
    supervisor's state in lower case, "docked", "no time yet", "runner stopped"); "" for the
    controller's own commands. :attr:`mode` is "stop" for status "stop", "drive" otherwise.
    """

    t: float
    v_left: float
    v_right: float
    status: str = "ok"
    solve_ms: float = 0.0
    docked: bool = False
    reason: str = ""

    def __post_init__(self) -> None:
        if self.status not in STATUSES:
            raise ValueError(f"TrackCommand.status must be one of {STATUSES}, got {self.status!r}")
        if not (math.isfinite(self.v_left) and math.isfinite(self.v_right)):
            raise ValueError(f"TrackCommand speeds must be finite, got ({self.v_left}, "
                             f"{self.v_right})")

    @property
    def mode(self) -> str:
        """MODE_STOP for a stop (status "stop"), MODE_DRIVE otherwise."""
        return MODE_STOP if self.status == "stop" else MODE_DRIVE

    @classmethod
    def stop(cls, t: float, reason: str, *, docked: bool = False) -> TrackCommand:
        """Zero speeds, status "stop", at ``t`` (s; NaN when there is no time yet)."""
        return cls(float(t), 0.0, 0.0, "stop", docked=docked, reason=reason)


@dataclass(frozen=True)
class ControllerParams:
    """Parameters shared by every controller.

    period: nominal control period (s; the rate limit per step is accel_max * period).
    delay: actuation delay to compensate (s). lateral_tol / longitudinal_tol (m), yaw_tol (rad):
    docking tolerances. settle_speed: track speed (m/s) under which the UGV counts as at rest.
    max_retries: re-plans from the frame back to staging when the UGV came to rest off tolerance.
    dock_window: number of consecutive measured poses averaged for the docked test.
    measurement_blend: in (0, 1]; 1 uses each measured pose as is, smaller values blend it with
    the model prediction from the previous step (a light observer against white state noise).
    blend_gate_distance (m) / blend_gate_yaw (rad): a measured pose farther than this from the
    prediction is used as is, not blended (the prediction has lost the UGV).
    settle_yaw_rate: yaw rate (rad/s) under which, with ``settle_speed``, the UGV counts as at
    rest (the retry test).
    on_path_distance: a pose within this distance (m) of the path counts as on it: the
    reference then runs on with time (``reference_lead``); farther off, the progress is the
    UGV's projection.
    dock_settle_speed: track-travel speed (|v| + gauge/2 |omega|, m/s) under which the docked
    test runs. dock_window_s: the docked test runs once the progress is within this time (s) of
    the end of the path.
    reference_lead: while the UGV is on the path, the reference's progress runs on with time,
    at most this far (s) ahead of the point the UGV projects to. Without it the reference would
    only move when the UGV does: a UGV at rest at the start of a turn in place, or a couple of
    centimetres beside the end of a leg (a tracked vehicle cannot close a sideways offset by
    driving on), sees a reference that asks for nothing and stays where it is.
    """

    period: float = 0.1
    delay: float = 0.0
    lateral_tol: float = 0.03
    longitudinal_tol: float = 0.05
    yaw_tol: float = math.radians(2.0)
    settle_speed: float = 0.02
    max_retries: int = 2
    dock_window: int = 5
    measurement_blend: float = 1.0
    reference_lead: float = 0.5
    blend_gate_distance: float = 0.3
    blend_gate_yaw: float = 0.5
    settle_yaw_rate: float = 0.05
    on_path_distance: float = 0.05
    dock_settle_speed: float = 0.05
    dock_window_s: float = 0.5

    def __post_init__(self) -> None:
        if not (math.isfinite(self.period) and self.period > 0):
            raise ValueError(f"ControllerParams.period must be > 0 s, got {self.period}")
        if not (math.isfinite(self.delay) and self.delay >= 0):
            raise ValueError(f"ControllerParams.delay must be >= 0 s, got {self.delay}")
        for name in ("lateral_tol", "longitudinal_tol", "yaw_tol", "settle_speed",
                     "reference_lead", "blend_gate_distance", "blend_gate_yaw",
                     "settle_yaw_rate", "on_path_distance", "dock_settle_speed",
                     "dock_window_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"ControllerParams.{name} must be > 0, got {getattr(self, name)}")
        if not 0 < self.measurement_blend <= 1:
            raise ValueError(f"ControllerParams.measurement_blend must lie in (0, 1], got "
                             f"{self.measurement_blend}")
        if self.dock_window < 1:
            raise ValueError(f"ControllerParams.dock_window must be >= 1, got {self.dock_window}")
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
        self._progress_t: float | None = None
        self._sent: deque[tuple[float, np.ndarray]] = deque(maxlen=64)
        self._last_u: np.ndarray | None = None
        self._docked = False
        self._stopped = False
        self._retries = 0
        self._last_t: float | None = None
        self._recent: deque[np.ndarray] = deque(maxlen=self.params.dock_window)
        self._xhat: np.ndarray | None = None
        self._xhat_t: float | None = None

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
    def _propagate(self, pose: np.ndarray, t_a: float, t_b: float) -> np.ndarray:
        """Pose (x, y, yaw) moved from ``t_a`` to ``t_b`` under the commands already sent, each
        acting from its send time plus the delay until the next one acts."""
        x, y, yaw = float(pose[0]), float(pose[1]), float(pose[2])
        if t_b <= t_a or not self._sent:
            return np.array([x, y, yaw])
        delay = self.params.delay
        times = [ti + delay for ti, _ in self._sent]
        for i, (ta, (_, u)) in enumerate(zip(times, self._sent, strict=True)):
            tb = times[i + 1] if i + 1 < len(times) else math.inf
            lo, hi = max(ta, t_a), min(tb, t_b)
            if hi > lo:
                x, y, yaw = step_pose(x, y, yaw, u[0], u[1], hi - lo, self.track)
        return np.array([x, y, yaw])

    def _predict(self, t: float, s: np.ndarray) -> np.ndarray:
        """Pose (x, y, yaw) at ``t + delay``: the (optionally blended) estimate moved forward
        under the commands already sent."""
        return self._propagate(self._filter(t, s), t, t + self.params.delay)

    def _filter(self, t: float, s: np.ndarray) -> np.ndarray:
        """Blend the measured pose with the model prediction from the last step:
        ``pred + blend * (measured - pred)``; ``blend = 1`` uses the measurement as is."""
        meas = np.asarray(s[:3], dtype=float)
        blend = self.params.measurement_blend
        if blend >= 1.0 or self._xhat is None or self._xhat_t is None or t <= self._xhat_t:
            est = meas.copy()
        else:
            pred = self._propagate(self._xhat, self._xhat_t, t)
            innov = meas - pred
            innov[2] = math.remainder(innov[2], 2 * math.pi)
            p = self.params
            if (np.hypot(innov[0], innov[1]) > p.blend_gate_distance
                    or abs(innov[2]) > p.blend_gate_yaw):
                est = meas.copy()  # far from the prediction: trust the measurement
            else:
                est = pred + blend * innov
        self._xhat, self._xhat_t = est, float(t)
        return est

    def _previous_input(self, s: np.ndarray) -> np.ndarray:
        """Track speeds in force when the new command starts: the last one sent, else measured."""
        if self._last_u is not None:
            return self._last_u.copy()
        ul, ur = track_speeds(s[3], s[4], self.track)
        return self.limits.clip_speed(np.array([ul, ur]))

    def _ensure_path(self, t: float, pose: np.ndarray, s: np.ndarray, follow: bool = True) -> bool:
        """Plan when there is no path, when the pose has left it (``follow``: the controller tracks
        the path itself, and its progress along it is kept here) or for a retry; returns True
        when it re-planned. ``t``: the control time (s)."""
        if self._path is None:
            return self._replan(t, pose, s)
        off = follow and self._follow(t, pose)
        retry = self._retry_due(pose, s)
        if retry:
            self._retries += 1
        if not (off or retry):
            return False
        return self._replan(t, pose, s)

    def _follow(self, t: float, pose: np.ndarray) -> bool:
        """Move the progress along the path to the pose at control time ``t`` (s); returns
        whether the pose has left the path (``replan_distance``, or ``replan_yaw`` outside turns
        in place)."""
        path, pp = self._path, self.path_params
        t_proj, dist, dyaw = path.project(pose[0], pose[1], pose[2], self._progress)
        if dist < self.params.on_path_distance:
            # on the path: on with time, boundedly ahead of the UGV, never back
            since = 0.0 if self._progress_t is None else max(0.0, t - self._progress_t)
            lead = min(self._progress + since, t_proj + self.params.reference_lead)
            self._progress = max(self._progress, t_proj, lead)
        else:
            self._progress = t_proj
        self._progress_t = t
        turning = path.direction_at(self._progress) == 0
        return dist > pp.replan_distance or (dyaw > pp.replan_yaw and not turning)

    def _retry_due(self, pose: np.ndarray, s: np.ndarray) -> bool:
        """A retry from the frame back to staging: the path is done, the UGV at rest and not
        docked, retries are left, and the path is not the hold at the docked pose."""
        p = self.params
        finished = self._progress >= self._path.t[-1] - PATH_END_TOL_S
        at_rest = abs(s[3]) < p.settle_speed and abs(s[4]) < p.settle_yaw_rate
        return (finished and at_rest and not self._docked_estimate(pose)
                and self._retries < p.max_retries and not self._path.at_dock)

    def _replan(self, t: float, pose: np.ndarray, s: np.ndarray) -> bool:
        """A new path from the pose, starting at the UGV's track-travel speed; returns True."""
        self._path = plan_path(pose[0], pose[1], pose[2], self.frame, self.path_params,
                               start_speed=self._track_travel_speed(s))
        self._progress, self._progress_t = 0.0, t
        return True

    def _track_travel_speed(self, s: np.ndarray) -> float:
        """|v| + gauge/2 |omega| of the state ``s`` (m/s): the outer track's speed bound."""
        return abs(s[3]) + self.track.gauge / 2 * abs(s[4])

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

    def _docked_estimate(self, pose: np.ndarray) -> bool:
        """Docked test on the mean of the last ``dock_window`` measured poses (noise averaging);
        False until that many poses have been seen."""
        if len(self._recent) < self.params.dock_window:
            return False
        recent = np.array(self._recent)
        yaw = math.atan2(np.mean(np.sin(recent[:, 2])), np.mean(np.cos(recent[:, 2])))
        return self.is_docked(float(np.mean(recent[:, 0])), float(np.mean(recent[:, 1])), yaw)

    def _check_docked(self, pose: np.ndarray, s: np.ndarray) -> bool:
        if self._docked:
            return True
        self._recent.append(np.asarray(pose[:3], dtype=float).copy())
        p = self.params
        path_done = (self._path is not None
                     and self._progress >= self._path.t[-1] - p.dock_window_s)
        if (path_done and self._track_travel_speed(s) < p.dock_settle_speed
                and self._docked_estimate(pose)):
            self._docked = True
        return self._docked

    def _common_step(self, t: float, state
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | TrackCommand:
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
