"""The one Tracker interface shared by the EKF and the fixed-lag smoother.

All times are explicit seconds on the caller's clock; no tracker reads the wall clock. Inputs are
numpy arrays; bad input (NaN/inf, wrong shapes, non-PD covariances) raises ValueError naming it.

Time discipline (a tracker is a library core; the stream's clock is the caller's to police):
- a non-finite time stamp raises ValueError (every entry point);
- a measurement older than ``max_measurement_age_s`` before the newest time is dropped, counted
  (``stats.too_old``) and answered with reason "too old";
- a measurement more than ``max_gap_s`` after the last one the tracker used restarts the track
  from it (reason "restarted", ``stats.restarts``) instead of integrating the gap: after a long
  dropout (or a clock that jumped ahead) the prediction says nothing, and a linearised update from
  it would be worse than a fresh ground-plane start. A corner set that cannot start a track
  (fewer than 3 good corners) is fused the ordinary way;
- prediction over any interval costs at most :data:`estimators.motion.MAX_STEPS` steps per
  command segment (:meth:`estimators.motion.MotionModel.propagate`), never time linear in a gap.

Half a turn by motion: the UGV's top is a rectangle, so corners read front-for-rear (a far,
end-on view) fit a pose half a turn round just as well, and a track started from them holds its
heading 180 deg off while everything else agrees. The motion model tells: driven by its track
speeds, such a track sees the UGV move backwards, and its forward slip factor ``a_v`` (the share
of the commanded speed the UGV makes good, physically in (0, ~1]) goes negative. When the
newest state's ``a_v`` is below ``half_turn_slip`` and :data:`HALF_TURN_SIGMAS` standard
deviations below 0, the track is turned half a turn round (yaw + pi; v changes sign, and its
covariance terms with it; ``a_v``, learnt under the wrong heading, starts again from the start
prior, widened by how far its turned value lies from it) and restarted from that state (counts
and the commands in force survive, as after a gap, and measurements stamped before it are too
old; ``stats.turned_by_motion``; the update's outcome says ``turned_by_motion``). The corners
that follow keep the network's labelling; labelling them as the track sees the UGV is the
caller's (``recovery.loop.corners.resolve_half_turn``). Only sustained motion against the track
speeds gets there: ``a_v`` follows a slow random walk (``slip_sigma``), and a right track whose
UGV is pushed backwards for 3 s keeps it above 0.7 (tested).
"""

from __future__ import annotations

import logging
import math
from abc import ABC, abstractmethod
from dataclasses import replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from estimators.angles import wrap_angle
from estimators.camera import CornerCamera
from estimators.ground import NoGroundIntersection, solve_ground_pose
from estimators.measurement import MAX_MISFIT_RMS_SIGMAS
from estimators.motion import IAV, IAW, IV, IW, IYAW, STATE_DIM, MotionModel
from estimators.types import Estimate, TrackerStats, UpdateOutcome

FloatArray = NDArray[np.float64]

logger = logging.getLogger(__name__)

#: a forward slip factor estimated below this turns the track half a turn round (the UGV moved
#: against its track speeds at over half their speed: see the module docstring)
HALF_TURN_SLIP = -0.5
#: ... when it is also this many standard deviations below 0
HALF_TURN_SIGMAS = 3.0


class Tracker(ABC):
    """Pose tracker of the UGV on the ground plane (state: see :mod:`estimators.motion`).

    Args:
        camera: the camera and UGV geometry the corner pixels come from.
        motion: the motion model (noise, track gauge, command timeout).
        gate_probability: chi-square gate for whole measurements and single corners.
        max_measurement_age_s: measurements up to this much older than the newest time are put in
            their place (history and re-filter); older ones are dropped and counted.
        init_speed_sigma: prior standard deviation of v at start, m/s.
        init_turn_sigma: prior standard deviation of omega at start, rad/s.
        init_slip_sigma: prior standard deviation of the slip factors at start.
        max_gap_s: a measurement this long (s) after the last one used restarts the track.
        half_turn_slip: a forward slip factor estimated below this (< 0) turns the track half
            a turn round (module docstring); None: never.
    """

    def __init__(self, camera: CornerCamera, motion: MotionModel | None = None,
                 gate_probability: float = 0.997, max_measurement_age_s: float = 0.3,
                 init_speed_sigma: float = 0.5, init_turn_sigma: float = 1.0,
                 init_slip_sigma: float = 0.1, max_gap_s: float = 5.0,
                 half_turn_slip: float | None = HALF_TURN_SLIP) -> None:
        if not isinstance(camera, CornerCamera):
            raise TypeError(f"camera: expected a CornerCamera, got {type(camera).__name__}")
        self.camera = camera
        self.motion = MotionModel() if motion is None else motion
        if not 0.0 < gate_probability < 1.0:
            raise ValueError(f"gate_probability: must be in (0, 1), got {gate_probability!r}")
        self.gate_probability = float(gate_probability)
        for name, value in (("max_measurement_age_s", max_measurement_age_s),
                            ("init_speed_sigma", init_speed_sigma),
                            ("init_turn_sigma", init_turn_sigma),
                            ("init_slip_sigma", init_slip_sigma)):
            zero_ok = name == "max_measurement_age_s"
            if not math.isfinite(value) or value < 0 or (value == 0 and not zero_ok):
                raise ValueError(f"{name}: must be finite and {'>=' if zero_ok else '>'} 0, "
                                 f"got {value!r}")
        self.max_measurement_age_s = float(max_measurement_age_s)
        if not math.isfinite(max_gap_s) or max_gap_s <= max_measurement_age_s:
            raise ValueError(f"max_gap_s: must be finite and > max_measurement_age_s "
                             f"({max_measurement_age_s}), got {max_gap_s!r}")
        self.max_gap_s = float(max_gap_s)
        if half_turn_slip is not None and not (isinstance(half_turn_slip, (int, float))
                                               and -math.inf < half_turn_slip < 0):
            raise ValueError(f"half_turn_slip: must be a finite number < 0 or None, "
                             f"got {half_turn_slip!r}")
        self.half_turn_slip = None if half_turn_slip is None else float(half_turn_slip)
        self._last_used_t = -math.inf
        self._init_sigmas = (float(init_speed_sigma), float(init_turn_sigma),
                             float(init_slip_sigma))

    # ------------------------------------------------------------------------- the interface
    @abstractmethod
    def predict(self, t: float) -> None:
        """Advance the tracker's time to ``t`` (s) without a measurement (t must not go back)."""

    def update_corners(self, t: float, pixels: ArrayLike, visible: ArrayLike,
                       sigma_px: ArrayLike = 2.2) -> UpdateOutcome:
        """Fuse corner pixels k1..k4 (4, 2) seen at ``t``; ``visible`` (4,) bool; sigma per axis.

        An uninitialised tracker starts itself from the corners (>= 3, ground-plane solve)."""
        from estimators.measurement import check_corners, check_time
        t = check_time(t)
        px, vis, sigma = check_corners(pixels, visible, sigma_px)
        gap = self.initialised and t - self._last_used_t > self.max_gap_s
        if not self.initialised or gap:
            start = self._start_from_corners(px, vis, sigma)
            if start is not None:
                x, P = self._initial_state(start[0], start[1], 0.0, 0.0, (1.0, 1.0))
                return self._begin(t, x, P, restart=gap, used_corners=int(vis.sum()))
            if not gap:
                return UpdateOutcome(False, "not initialised")
        return self._used(t, self._process(t, "corners", (px, vis, sigma)))

    def update_pose(self, t: float, pose_xy_yaw: ArrayLike, cov: ArrayLike) -> UpdateOutcome:
        """Fuse a pose measurement (x m, y m, yaw rad in F^W) with its 3x3 covariance.

        An uninitialised tracker starts itself from the pose."""
        from estimators.measurement import check_pose, check_time
        t = check_time(t)
        z, R = check_pose(pose_xy_yaw, cov)
        gap = self.initialised and t - self._last_used_t > self.max_gap_s
        if not self.initialised or gap:
            x, P = self._initial_state(z, R, 0.0, 0.0, (1.0, 1.0))
            return self._begin(t, x, P, restart=gap, dof=3)
        return self._used(t, self._process(t, "pose", (z, R)))

    def _used(self, t: float, outcome: UpdateOutcome) -> UpdateOutcome:
        if outcome.accepted:
            self._last_used_t = max(self._last_used_t, t)
            if self._turn_half_by_motion():
                outcome = replace(outcome, turned_by_motion=True)
        return outcome

    def _turn_half_by_motion(self) -> bool:
        """Turn the track half a turn round if its newest forward slip factor says it is
        (module docstring); whether it did."""
        if self.half_turn_slip is None:
            return False
        t, x, P = self._newest_state()
        a_v, sd = float(x[IAV]), math.sqrt(max(float(P[IAV, IAV]), 0.0))
        if not (a_v < self.half_turn_slip and a_v + HALF_TURN_SIGMAS * sd < 0.0):
            return False
        xt, Pt = _turned_half(x, P, self._init_sigmas[2])
        now, last_used = self.time, self._last_used_t
        self._restart(t, "turned_by_motion")
        self._start(t, xt, Pt)
        self._last_used_t = last_used      # the turn is no gap: the next reading must not restart
        self.predict(now)
        logger.warning("track turned half a turn round at t=%.3f s: the UGV moved against its "
                       "track speeds (forward slip factor %.2f +- %.2f)", t, a_v, sd)
        return True

    def _restart(self, t: float, counter: str) -> None:
        """Forget the track before a new start at ``t``, counting it in ``counter``: counts and
        the commands in force from ``t`` on survive."""
        counts = dict(self._counts)
        kept = self._commands.window(t, math.inf)
        self.reset()
        for cmd in kept:
            self._commands.add(cmd)
        self._counts = counts
        self._counts[counter] = counts.get(counter, 0) + 1

    def _begin(self, t: float, x: FloatArray, P: FloatArray, restart: bool, **fields: int
               ) -> UpdateOutcome:
        """Start (or, after a gap, restart) the track at ``t``: counts and the commands in force
        from ``t`` on survive a restart."""
        if restart:
            self._restart(t, "restarts")
        self._start(t, x, P)
        self._last_used_t = t
        self._counts["updates"] += 1
        return UpdateOutcome(True, "restarted" if restart else "initialised", **fields)

    @abstractmethod
    def _start(self, t: float, x: FloatArray, P: FloatArray) -> None:
        """Begin tracking at ``t`` from state ``x`` with covariance ``P``."""

    @abstractmethod
    def _newest_state(self) -> tuple[float, FloatArray, FloatArray]:
        """The newest state the tracker holds: (its time s, state (7,), covariance (7, 7))."""

    @abstractmethod
    def _process(self, t: float, kind: str, data: tuple) -> UpdateOutcome:
        """Fuse a checked measurement of ``kind`` "corners" or "pose" taken at ``t``."""

    @abstractmethod
    def update_control(self, t: float, v_left: float, v_right: float) -> None:
        """Track speeds (m/s) commanded or measured at ``t``; they drive the model until stale."""

    @abstractmethod
    def estimate(self, t: float | None = None) -> Estimate:
        """The state at ``t`` (default: the tracker's time); raises NotInitialisedError."""

    @abstractmethod
    def reset(self, t: float | None = None, pose_xy_yaw: ArrayLike | None = None,
              cov: ArrayLike | None = None, v: float = 0.0, omega: float = 0.0,
              slip: tuple[float, float] = (1.0, 1.0)) -> None:
        """Forget everything; with ``t`` and a pose (and its 3x3 cov), start from that state."""

    @property
    @abstractmethod
    def initialised(self) -> bool:
        """Whether the tracker has a state."""

    @property
    @abstractmethod
    def time(self) -> float:
        """The tracker's current time, s (-inf before it starts)."""

    @property
    @abstractmethod
    def stats(self) -> TrackerStats:
        """Counts of updates, rejections, late and dropped measurements since the last reset."""

    # ---------------------------------------------------------------------- shared helpers
    def _initial_state(self, pose_xy_yaw: ArrayLike, cov: ArrayLike, v: float, omega: float,
                       slip: tuple[float, float]) -> tuple[FloatArray, FloatArray]:
        from estimators.measurement import check_pose
        z, R = check_pose(pose_xy_yaw, cov)
        vals = (v, omega, slip[0], slip[1])
        if not all(math.isfinite(float(a)) for a in vals):
            raise ValueError(f"reset: v, omega and slip must be finite, got {vals!r}")
        x = np.zeros(STATE_DIM)
        x[:3] = z
        x[IYAW] = wrap_angle(float(z[2]))
        x[IV], x[IW], x[IAV], x[IAW] = (float(a) for a in vals)
        P = np.zeros((STATE_DIM, STATE_DIM))
        P[:3, :3] = R
        sv, sw, ss = self._init_sigmas
        P[IV, IV], P[IW, IW] = sv ** 2, sw ** 2
        P[IAV, IAV] = P[IAW, IAW] = ss ** 2
        return x, P

    def _start_from_corners(self, px: FloatArray, vis: NDArray[np.bool_], sigma: FloatArray
                            ) -> tuple[FloatArray, FloatArray] | None:
        """A ground-plane solve good enough to start from, or None (too few or bad corners)."""
        if vis.sum() < 3:  # 2 corners fit any pose of a pair; a start needs a check
            return None
        try:
            solve = solve_ground_pose(self.camera, px, vis, float(sigma[vis].max()))
        except NoGroundIntersection:
            return None
        if solve is None or solve.rms_px > MAX_MISFIT_RMS_SIGMAS * float(sigma[vis].max()):
            return None
        return solve.pose, solve.cov

    def _make_estimate(self, t: float, x: FloatArray, P: FloatArray) -> Estimate:
        cov = 0.5 * (P[:5, :5] + P[:5, :5].T)
        cov.setflags(write=False)
        return Estimate(t=t, x=float(x[0]), y=float(x[1]), yaw=wrap_angle(float(x[IYAW])),
                        v=float(x[IV]), omega=float(x[IW]), cov=cov,
                        z=self.camera.centre_z(float(x[0]), float(x[1])),
                        slip=(float(x[IAV]), float(x[IAW])), stats=self.stats)


def _turned_half(x: FloatArray, P: FloatArray, slip_sigma: float
                 ) -> tuple[FloatArray, FloatArray]:
    """The state (7,) and covariance (7, 7) half a turn round: yaw + pi (wrapped), v negated with
    its covariance terms; the forward slip factor restarts from the start prior (1, its standard
    deviation ``slip_sigma``) widened by the distance of the turned value (-a_v) from 1, without
    cross terms (learnt under the wrong heading, it lags the truth)."""
    signs = np.ones(STATE_DIM)
    signs[IV] = -1.0
    xt = signs * x
    xt[IYAW] = wrap_angle(float(x[IYAW]) + math.pi)
    Pt = signs[:, None] * P * signs[None, :]
    xt[IAV] = 1.0
    Pt[IAV, :] = Pt[:, IAV] = 0.0
    Pt[IAV, IAV] = slip_sigma ** 2 + (1.0 + float(x[IAV])) ** 2
    return xt, Pt
