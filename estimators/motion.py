"""Motion models on the ground plane: constant velocity, and crawler kinematics with online slip.

State vector (``STATE_DIM`` = 7), all in F^W except where said:

    0 x, 1 y     UGV centre, m
    2 yaw        heading about world Z, rad (0: facing +Y; positive turns to port), kept unwrapped
    3 v          forward speed along the UGV's +Y axis, m/s
    4 omega      yaw rate, rad/s
    5 a_v        longitudinal slip factor: effective forward speed = a_v * (v_left + v_right) / 2
    6 a_w        turn slip factor: effective yaw rate = a_w * (v_right - v_left) / gauge

The UGV's forward direction in F^W is (-sin yaw, cos yaw). The slip factors are the two-parameter
form of the instantaneous-centre-of-rotation (ICR) model of skid-steered vehicles (Martinez et al.
2005; Pentzer et al. 2014): ``a_w`` < 1 is the ICRs of the tracks lying outside the tracks
(symmetric ICRs at +-gauge / (2 a_w)), ``a_v`` < 1 is longitudinal track slip. Both follow a random
walk and are estimated online from how the camera sees the UGV respond to its track speeds.

Two regimes, per time interval:
- a *fresh* track-speed command (commanded or CAN-measured, at most ``command_timeout_s`` old)
  drives the UGV: v = a_v * v_cmd, omega = a_w * omega_cmd, pose integrated along the arc;
- otherwise constant velocity with white acceleration noise (the fallback when commands are stale).

Process noise (continuous white noise, discretised exactly for the linear parts):
- ``accel_sigma`` (m/s^2/sqrt(Hz)) on the forward speed, ``yaw_accel_sigma`` (rad/s^2/sqrt(Hz)) on
  omega, in the constant-velocity regime;
- ``lateral_sigma`` (m/sqrt(s)): random walk of the position across the heading (side slip);
- ``command_speed_sigma`` (m/s) and ``command_turn_sigma`` (rad/s): how far the real speed and yaw
  rate stray from the slip-scaled command (variance of v, omega; and the PSD of the pose's random
  walk along the heading and in yaw, m^2/s and rad^2/s);
- ``slip_sigma`` (1/sqrt(s)): random walk of both slip factors.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

STATE_DIM = 7
IX, IY, IYAW, IV, IW, IAV, IAW = range(STATE_DIM)
#: Longest single prediction step, s (longer intervals are split for linearisation accuracy).
MAX_STEP_S = 0.1
#: Most steps of one command segment of :meth:`MotionModel.propagate`: an interval longer than
#: ``MAX_STEPS * MAX_STEP_S`` (10 s) is split into this many longer steps, so the cost of a gap
#: is bounded (a stamp 1e6 s ahead costs what 10 s does, not 1e7 steps).
MAX_STEPS = 100


def arc(x: float, y: float, yaw: float, v: float, w: float, dt: float
        ) -> tuple[float, float, float, FloatArray]:
    """Move along a constant-(v, w) arc for dt s: (x, y, yaw) and d(x, y)/d(yaw, v, w) (2x3).

    Body frame: X starboard, Y forward; turning with w > 0 bends the path to port (-X).
    """
    th = w * dt
    if abs(th) < 1e-4:
        bx = -v * w * dt * dt / 2.0
        by = v * dt * (1.0 - th * th / 6.0)
        dbx_dv, dby_dv = -w * dt * dt / 2.0, dt * (1.0 - th * th / 6.0)
        dbx_dw, dby_dw = -v * dt * dt / 2.0, -v * w * dt ** 3 / 3.0
    else:
        s, c = math.sin(th), math.cos(th)
        bx = -v * (1.0 - c) / w
        by = v * s / w
        dbx_dv, dby_dv = -(1.0 - c) / w, s / w
        dbx_dw = -v * (s * dt / w - (1.0 - c) / (w * w))
        dby_dw = v * (c * dt / w - s / (w * w))
    cy, sy = math.cos(yaw), math.sin(yaw)
    dx = cy * bx - sy * by
    dy = sy * bx + cy * by
    J = np.array([[-dy, cy * dbx_dv - sy * dby_dv, cy * dbx_dw - sy * dby_dw],
                  [dx, sy * dbx_dv + cy * dby_dv, sy * dbx_dw + cy * dby_dw]])
    return x + dx, y + dy, yaw + th, J


@dataclass(frozen=True)
class TrackSpeeds:
    """Left and right track speeds (m/s, forward positive) that hold from time ``t`` (s).

    The motion model's input sample: the speeds measured on the UGV (UGV_STATUS) or commanded.
    It is not a command type: guidance's ``TrackCommand`` is the one command from guidance to
    CAN, and any object with ``t``, ``v_left`` and ``v_right`` serves where this is read.
    """

    t: float
    v_left: float
    v_right: float


class CommandLog:
    """Time-ordered track-speed commands; answers which command drives the UGV at a time."""

    def __init__(self) -> None:
        self._times: list[float] = []
        self._cmds: list[TrackSpeeds] = []

    def __len__(self) -> int:
        return len(self._cmds)

    def __iter__(self):
        """The commands in time order (a snapshot)."""
        return iter(list(self._cmds))

    def add(self, cmd: TrackSpeeds) -> None:
        """Insert a command in time order (a later one at the same time replaces it)."""
        i = bisect.bisect_right(self._times, cmd.t)
        if i > 0 and self._times[i - 1] == cmd.t:
            self._cmds[i - 1] = cmd
            return
        self._times.insert(i, cmd.t)
        self._cmds.insert(i, cmd)

    def active(self, t: float) -> tuple[TrackSpeeds | None, float]:
        """The latest command at or before ``t`` and the time of the next one (inf if none)."""
        i = bisect.bisect_right(self._times, t)
        nxt = self._times[i] if i < len(self._times) else math.inf
        return (self._cmds[i - 1] if i > 0 else None), nxt

    def window(self, t0: float, t1: float) -> CommandLog:
        """A copy holding the command in force at t0 and those that start in (t0, t1]."""
        out = CommandLog()
        i = max(bisect.bisect_right(self._times, t0) - 1, 0)
        j = bisect.bisect_right(self._times, t1)
        out._times = self._times[i:j]
        out._cmds = self._cmds[i:j]
        return out

    def prune(self, before: float) -> None:
        """Forget commands older than ``before``, keeping the one in force at ``before``."""
        i = bisect.bisect_right(self._times, before) - 1
        if i > 0:
            del self._times[:i]
            del self._cmds[:i]

    def clear(self) -> None:
        self._times.clear()
        self._cmds.clear()


@dataclass(frozen=True)
class MotionModel:
    """Ground-plane motion of a crawler UGV; see the module docstring for the state and noise.

    Attributes:
        accel_sigma: white forward-acceleration noise, m/s^2/sqrt(Hz) (config noise.accel_sigma).
        yaw_accel_sigma: white angular-acceleration noise, rad/s^2/sqrt(Hz) (noise.yaw_accel_sigma).
        lateral_sigma: side-slip random walk of the position across the heading, m/sqrt(s).
        slip_sigma: random walk of the slip factors, 1/sqrt(s) (noise.slip_sigma).
        command_speed_sigma: deviation of the speed from the slip-scaled command, m/s.
        command_turn_sigma: deviation of the yaw rate from the slip-scaled command, rad/s.
        track_gauge: effective distance between the track centres, m (limits.track_gauge).
        command_timeout_s: a command older than this no longer drives the model; constant
            velocity takes over (tracker.command_timeout_s).
    """

    accel_sigma: float = 0.5
    yaw_accel_sigma: float = 1.0
    lateral_sigma: float = 0.01
    slip_sigma: float = 0.02
    command_speed_sigma: float = 0.03
    command_turn_sigma: float = 0.08
    track_gauge: float = 0.40
    command_timeout_s: float = 0.3

    def __post_init__(self) -> None:
        for name in ("accel_sigma", "yaw_accel_sigma", "lateral_sigma", "slip_sigma",
                     "command_speed_sigma", "command_turn_sigma", "track_gauge",
                     "command_timeout_s"):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
                raise ValueError(f"MotionModel.{name}: must be finite and > 0, got {value!r}")

    # ------------------------------------------------------------------------------ one step
    def step(self, x: FloatArray, dt: float, cmd: TrackSpeeds | None
             ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """One step of dt s from state x: new state, Jacobian F (7x7) and process noise Q (7x7).

        ``cmd`` is the fresh command in force over the whole step, or None for constant velocity.
        """
        F = np.eye(STATE_DIM)
        Q = np.zeros((STATE_DIM, STATE_DIM))
        xn = x.copy()
        yaw = float(x[IYAW])
        lat = self.lateral_sigma ** 2 * dt
        if cmd is None:
            v, w = float(x[IV]), float(x[IW])
            xn[IX], xn[IY], xn[IYAW], J = arc(float(x[IX]), float(x[IY]), yaw, v, w, dt)
            F[0:2, IYAW] = J[:, 0]
            F[0:2, IV] = J[:, 1]
            F[0:2, IW] = J[:, 2]
            F[IYAW, IW] = dt
            qa, qw = self.accel_sigma ** 2, self.yaw_accel_sigma ** 2
            d3, d2 = dt ** 3 / 3.0, dt ** 2 / 2.0
            # local (lateral, forward) position noise and its correlation with v; yaw with omega
            fwd, fwd_v, var_v = qa * d3, qa * d2, qa * dt
            var_yaw, yaw_w, var_w = qw * d3, qw * d2, qw * dt
        else:
            vc = 0.5 * (cmd.v_left + cmd.v_right)
            wc = (cmd.v_right - cmd.v_left) / self.track_gauge
            v, w = float(x[IAV]) * vc, float(x[IAW]) * wc
            xn[IX], xn[IY], xn[IYAW], J = arc(float(x[IX]), float(x[IY]), yaw, v, w, dt)
            xn[IV], xn[IW] = v, w
            F[0:2, IYAW] = J[:, 0]
            F[0:2, IAV] = J[:, 1] * vc
            F[0:2, IAW] = J[:, 2] * wc
            F[IYAW, IAW] = dt * wc
            F[IV, IV], F[IW, IW] = 0.0, 0.0
            F[IV, IAV], F[IW, IAW] = vc, wc
            sv2, sw2 = self.command_speed_sigma ** 2, self.command_turn_sigma ** 2
            fwd, fwd_v, var_v = sv2 * dt, 0.0, sv2
            var_yaw, yaw_w, var_w = sw2 * dt, 0.0, sw2
        # rotate (lateral, forward) into world (x, y) at the mid-step heading: the UGV's
        # starboard axis is (c, s) and its forward axis (-s, c) in F^W
        ym = 0.5 * (yaw + float(xn[IYAW]))
        c, s = math.cos(ym), math.sin(ym)
        Q[0, 0] = lat * c * c + fwd * s * s
        Q[1, 1] = lat * s * s + fwd * c * c
        Q[0, 1] = Q[1, 0] = (lat - fwd) * c * s
        Q[0, IV] = Q[IV, 0] = -s * fwd_v
        Q[1, IV] = Q[IV, 1] = c * fwd_v
        Q[IYAW, IYAW], Q[IYAW, IW], Q[IW, IYAW] = var_yaw, yaw_w, yaw_w
        Q[IV, IV], Q[IW, IW] = var_v, var_w
        Q[IAV, IAV] = Q[IAW, IAW] = self.slip_sigma ** 2 * dt
        return xn, F, Q

    # ------------------------------------------------------------------------- an interval
    def propagate(self, x: FloatArray, t0: float, t1: float, commands: CommandLog | None
                  ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Propagate x from t0 to t1 (s): new state, total Jacobian F and accumulated noise Q.

        The interval is split where a command starts or goes stale and into steps of at most
        :data:`MAX_STEP_S`; a segment longer than ``MAX_STEPS * MAX_STEP_S`` is cut into
        :data:`MAX_STEPS` equal steps instead, so the cost is bounded by the number of commands
        in the interval, never linear in its length. t0 and t1 must be finite.
        """
        if not (math.isfinite(t0) and math.isfinite(t1)):
            raise ValueError(f"propagate: t0={t0} and t1={t1} must be finite")
        if t1 < t0:
            raise ValueError(f"propagate: t1={t1} is before t0={t0}")
        F = np.eye(STATE_DIM)
        Q = np.zeros((STATE_DIM, STATE_DIM))
        t = t0
        x = np.array(x, dtype=float)
        first = True
        seg_end, step_s = -math.inf, MAX_STEP_S
        while t1 - t > 1e-12:
            cmd, nxt = (None, math.inf) if commands is None else commands.active(t)
            fresh = None
            boundary = min(t1, nxt)
            if cmd is not None:
                stale_at = cmd.t + self.command_timeout_s
                if t < stale_at:
                    fresh = cmd
                    boundary = min(boundary, stale_at)
            if boundary != seg_end:  # a new segment: its step length
                seg_end = boundary
                step_s = max(MAX_STEP_S, (boundary - t) / MAX_STEPS)
            end = min(boundary, t + step_s)
            dt = end - t
            x, Fk, Qk = self.step(x, dt, fresh)
            if first:
                F, Q, first = Fk, Qk, False
            else:
                F = Fk @ F
                Q = Fk @ Q @ Fk.T + Qk
            t = end
        return x, F, Q
