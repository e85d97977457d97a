"""Extended Kalman filter tracker on filterpy, with gating, dropouts and late measurements.

- Prediction: :class:`estimators.motion.MotionModel` (track-speed commands with online slip while
  fresh, else constant velocity); the covariance grows through camera dropouts.
- Updates: filterpy's ``ExtendedKalmanFilter.update`` (Joseph form) with the corner model or the
  pose model; the pose residual wraps the yaw difference.
- Gating: each corner alone, then the measurement as a whole (chi-square at ``gate_probability``);
  rejections are counted in :class:`estimators.types.TrackerStats`.
- Late measurements and commands (up to ``max_measurement_age_s`` older than the newest time): the
  filter goes back to its state after the last earlier measurement, inserts the new one in time
  order and re-applies everything after it (as robot_localization does). Older ones are dropped.
"""

from __future__ import annotations

import bisect
import logging
import math
from dataclasses import dataclass, field, replace

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter
from numpy.typing import ArrayLike, NDArray

from estimators.angles import wrap_angle
from estimators.base import HALF_TURN_SLIP, Tracker
from estimators.camera import CornerCamera
from estimators.measurement import (
    POSE_H,
    check_time,
    check_track_speeds,
    chi2_gates,
    gate_corners,
    pose_nis,
    pose_residual,
)
from estimators.motion import IYAW, STATE_DIM, CommandLog, MotionModel, TrackSpeeds
from estimators.types import Estimate, NotInitialisedError, TrackerStats, UpdateOutcome

FloatArray = NDArray[np.float64]

logger = logging.getLogger(__name__)

#: Times closer than this (s) count as equal.
_EPS_T = 1e-9


@dataclass
class _Event:
    t: float
    seq: int
    kind: str                      # "corners" | "pose"
    data: tuple
    outcome: UpdateOutcome | None = None
    x: FloatArray = field(default_factory=lambda: np.zeros(0))
    P: FloatArray = field(default_factory=lambda: np.zeros(0))

    @property
    def key(self) -> tuple[float, int]:
        return (self.t, self.seq)


class EkfTracker(Tracker):
    """EKF pose tracker; arguments as :class:`estimators.base.Tracker`."""

    def __init__(self, camera: CornerCamera, motion: MotionModel | None = None,
                 gate_probability: float = 0.997, max_measurement_age_s: float = 0.3,
                 init_speed_sigma: float = 0.5, init_turn_sigma: float = 1.0,
                 init_slip_sigma: float = 0.1, max_gap_s: float = 5.0,
                 half_turn_slip: float | None = HALF_TURN_SLIP) -> None:
        super().__init__(camera, motion, gate_probability, max_measurement_age_s,
                         init_speed_sigma, init_turn_sigma, init_slip_sigma, max_gap_s,
                         half_turn_slip)
        self._gates = chi2_gates(self.gate_probability, 8)
        self._kf = ExtendedKalmanFilter(dim_x=STATE_DIM, dim_z=3)
        self._commands = CommandLog()
        self.reset()

    # ------------------------------------------------------------------------------- reset
    def reset(self, t: float | None = None, pose_xy_yaw: ArrayLike | None = None,
              cov: ArrayLike | None = None, v: float = 0.0, omega: float = 0.0,
              slip: tuple[float, float] = (1.0, 1.0)) -> None:
        self._events: list[_Event] = []
        self._keys: list[tuple[float, int]] = []
        self._seq = 0
        self._counts = dict(updates=0, rejected_corners=0, rejected_measurements=0, late=0,
                            too_old=0, consecutive_rejections=0)
        self._commands.clear()
        self._initialised = False
        self._t = -math.inf
        self._last_used_t = -math.inf
        if t is None and pose_xy_yaw is None:
            return
        if t is None or pose_xy_yaw is None or cov is None:
            raise ValueError("reset: give t, pose_xy_yaw and cov together (or none of them)")
        t = check_time(t)
        x, P = self._initial_state(pose_xy_yaw, cov, v, omega, slip)
        self._start(t, x, P)
        self._last_used_t = t

    def _start(self, t: float, x: FloatArray, P: FloatArray) -> None:
        self._kf.x = x.copy()
        self._kf.P = P.copy()
        self._t = t
        self._anchor = (t, x.copy(), P.copy())
        self._initialised = True

    def _newest_state(self) -> tuple[float, FloatArray, FloatArray]:
        return self._t, self._kf.x.copy(), self._kf.P.copy()

    @property
    def initialised(self) -> bool:
        return self._initialised

    @property
    def stats(self) -> TrackerStats:
        return TrackerStats(**self._counts)

    @property
    def time(self) -> float:
        """The filter's current time, s (-inf before it starts)."""
        return self._t

    # ----------------------------------------------------------------------------- predict
    def _propagate(self, x: FloatArray, P: FloatArray, t0: float, t1: float
                   ) -> tuple[FloatArray, FloatArray]:
        xn, F, Q = self.motion.propagate(x, t0, t1, self._commands)
        xn[IYAW] = wrap_angle(float(xn[IYAW]))
        Pn = F @ P @ F.T + Q
        return xn, 0.5 * (Pn + Pn.T)

    def predict(self, t: float) -> None:
        t = check_time(t)
        if not self._initialised:
            return
        if t < self._t - _EPS_T:
            raise ValueError(f"predict: t={t} is before the filter time {self._t}")
        if t > self._t:
            self._kf.x, self._kf.P = self._propagate(self._kf.x, self._kf.P, self._t, t)
            self._t = t

    # ------------------------------------------------------------------------------ inputs
    def update_control(self, t: float, v_left: float, v_right: float) -> None:
        t = check_time(t)
        vl, vr = check_track_speeds(v_left, v_right)
        self._commands.add(TrackSpeeds(t, vl, vr))
        if not self._initialised:
            self._commands.prune(t)          # only the newest matters before the start
            return
        if t < self._t:
            if t < self._t - self.max_measurement_age_s:
                return  # too old to matter for anything still in the history
            self._refilter(self._restore_index(t, strict=False))

    # ------------------------------------------------------------------------ processing
    def _process(self, t: float, kind: str, data: tuple) -> UpdateOutcome:
        if t < self._t - self.max_measurement_age_s or t < self._anchor[0]:
            self._counts["too_old"] += 1
            logger.debug("EKF: %s at t=%.3f s dropped, older than %.3f s before t=%.3f s",
                         kind, t, self.max_measurement_age_s, self._t)
            return UpdateOutcome(False, "too old")
        ev = _Event(t, self._seq, kind, data)
        self._seq += 1
        if t >= self._t:
            self._apply(ev)
            self._events.append(ev)
            self._keys.append(ev.key)
            self._prune()
            assert ev.outcome is not None
            return ev.outcome
        # late: insert in time order, go back and re-filter
        i = bisect.bisect_right(self._keys, ev.key)
        self._events.insert(i, ev)
        self._keys.insert(i, ev.key)
        self._counts["late"] += 1
        self._refilter(i)
        assert ev.outcome is not None
        return replace(ev.outcome, late=True)

    def _restore_index(self, t: float, strict: bool) -> int:
        """Index of the first event to re-apply after something changed at time t."""
        return bisect.bisect_right(self._keys, (t, math.inf if not strict else -1))

    def _refilter(self, i: int) -> None:
        t_now = self._t
        if i == 0:
            t0, x0, P0 = self._anchor
        else:
            prev = self._events[i - 1]
            t0, x0, P0 = prev.t, prev.x, prev.P
        self._kf.x, self._kf.P, self._t = x0.copy(), P0.copy(), t0
        for ev in self._events[i:]:
            if ev.outcome is not None:
                self._count(ev.outcome, -1)
            self._apply(ev)
        self.predict(t_now)

    def _count(self, out: UpdateOutcome, sign: int) -> None:
        c = self._counts
        c["updates"] += sign * int(out.accepted)
        c["rejected_corners"] += sign * out.rejected_corners
        c["rejected_measurements"] += sign * int(not out.accepted)
        if sign > 0:
            c["consecutive_rejections"] = 0 if out.accepted else c["consecutive_rejections"] + 1

    def _apply(self, ev: _Event) -> None:
        self.predict(ev.t)
        kf = self._kf
        if ev.kind == "corners":
            px, vis, sigma = ev.data
            g = gate_corners(self.camera, kf.x, kf.P, px, vis, sigma, self._gates)
            used = tuple(bool(u) for u in g.used)
            if g.dof == 0:
                out = UpdateOutcome(False, "no corners", 0, g.rejected, corners_used=used)
            elif not g.accepted:
                out = UpdateOutcome(False, "gated", int(g.used.sum()), g.rejected, g.nis, g.dof,
                                    corners_used=used)
            else:
                z = g.innovation  # residual already formed: update with h(x) = 0 around it
                kf.update(z, HJacobian=lambda _x, H=g.H: H, Hx=lambda _x: np.zeros(len(z)),
                          R=g.R)
                out = UpdateOutcome(True, "ok", int(g.used.sum()), g.rejected, g.nis, g.dof,
                                    corners_used=used, noise_scale=g.noise_scale)
        else:
            z, R = ev.data
            nis = pose_nis(kf.x, kf.P, z, R)
            if nis > self._gates[3]:
                out = UpdateOutcome(False, "gated", nis=nis, dof=3)
            else:
                kf.update(z, HJacobian=lambda _x: POSE_H, Hx=lambda x: POSE_H @ x, R=R,
                          residual=pose_residual)
                out = UpdateOutcome(True, "ok", nis=nis, dof=3)
        kf.x[IYAW] = wrap_angle(float(kf.x[IYAW]))
        kf.P = 0.5 * (kf.P + kf.P.T)
        if not out.accepted and logger.isEnabledFor(logging.DEBUG):
            logger.debug("EKF: %s at t=%.3f s rejected (%s, NIS %.1f, %d dof)", ev.kind, ev.t,
                         out.reason, out.nis, out.dof)
        ev.outcome = out
        ev.x, ev.P = kf.x.copy(), kf.P.copy()
        self._count(out, +1)

    def _prune(self) -> None:
        """Fold events older than the history window into the anchor state."""
        horizon = self._t - self.max_measurement_age_s
        n = bisect.bisect_left(self._keys, (horizon, -1))
        # keep the last event before the horizon as the restore point for the oldest late one
        if n > 1:
            last = self._events[n - 2]
            self._anchor = (last.t, last.x, last.P)
            del self._events[:n - 1]
            del self._keys[:n - 1]
        # the oldest restore point is the anchor: keep the command in force there and all later
        self._commands.prune(self._anchor[0])

    # ---------------------------------------------------------------------------- estimate
    def estimate(self, t: float | None = None) -> Estimate:
        if not self._initialised:
            raise NotInitialisedError("estimate: the EKF has not started (reset it or feed it a "
                                      "pose or >= 3 corners)")
        if t is None:
            return self._make_estimate(self._t, self._kf.x, self._kf.P)
        t = check_time(t)
        if t >= self._t:
            x, P = self._propagate(self._kf.x, self._kf.P, self._t, t)
            return self._make_estimate(t, x, P)
        if t < self._anchor[0]:
            raise ValueError(f"estimate: t={t} is older than the history (from {self._anchor[0]})")
        i = bisect.bisect_right(self._keys, (t, math.inf))
        if i == 0:
            t0, x0, P0 = self._anchor
        else:
            t0, x0, P0 = self._events[i - 1].t, self._events[i - 1].x, self._events[i - 1].P
        x, P = self._propagate(x0, P0, t0, t)
        return self._make_estimate(t, x, P)
