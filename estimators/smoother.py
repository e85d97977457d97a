"""Fixed-lag smoother tracker on GTSAM (IncrementalFixedLagSmoother, iSAM2).

Variables: one 7-vector per measurement time, the state of :mod:`estimators.motion` (pose x, y,
yaw on the ground plane plus v, omega and the slip factors), so the ground-plane and height
constraint holds by construction (z, roll, pitch are not variables). Yaw is a real number kept
continuous between neighbouring states; every factor wraps the yaw differences it forms. Pose and
velocity share one variable (rather than a Pose2 and a velocity key) so that one
``marginalCovariance`` call gives the newest state's full covariance, pose-velocity cross terms
included, and so that the motion factor is exactly the EKF's motion model.

Factors (``gtsam.CustomFactor`` with analytic Jacobians unless said):
- a Gaussian prior on the first state (``PriorFactorVector``);
- motion between consecutive states: ``x_b - f(x_a)`` with the motion model's f, Jacobian and
  accumulated process noise Q over the interval (commands in force at creation time);
- one factor per visible corner: its pixel through the camera model, robust (Huber or Cauchy);
- pose measurements (x, y, yaw with a 3x3 covariance), robust too.

Measurements are chi-square gated against the predicted state first (as in the EKF), so gross
outliers never enter the graph; the robust kernels soften the rest. A measurement older than the
newest state (and inside the window) gets its own state: the motion factor across its time is
removed and replaced by two. ``ISAM2Params.findUnusedFactorSlots`` is on so the factor graph does
not grow without bound. The newest state and its marginal covariance are what the guidance uses;
:meth:`FixedLagSmootherTracker.smoothed` returns the smoothed window.
"""

from __future__ import annotations

import bisect
import logging
import math
from collections.abc import Callable

import gtsam
import numpy as np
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
)
from estimators.motion import IYAW, STATE_DIM, CommandLog, MotionModel, TrackSpeeds
from estimators.types import Estimate, NotInitialisedError, TrackerStats, UpdateOutcome

FloatArray = NDArray[np.float64]

logger = logging.getLogger(__name__)

#: Symbol character of the state variables.
KEY_CHAR = "s"
#: Default iSAM2 relinearisation thresholds per state component (x, y, yaw, v, omega, a_v, a_w).
RELINEARIZE_THRESHOLD = (0.1, 0.1, 0.1, 1.0, 1.0, 1.0, 1.0)
#: Measurements closer than this in time (s) share a state.
SAME_STATE_S = 1e-4


def _motion_error(motion: MotionModel, t0: float, t1: float, commands: CommandLog
                  ) -> Callable:
    def error(this: gtsam.CustomFactor, values: gtsam.Values, H: list | None) -> FloatArray:
        ka, kb = this.keys()
        xa, xb = values.atVector(ka), values.atVector(kb)
        fx, F, _ = motion.propagate(xa, t0, t1, commands)
        e = xb - fx
        e[IYAW] = wrap_angle(float(e[IYAW]))
        if H is not None:
            H[0] = -F
            H[1] = np.eye(STATE_DIM)
        return e
    return error


def _corner_error(camera: CornerCamera, index: int, measured: FloatArray) -> Callable:
    mu, mv = float(measured[0]), float(measured[1])
    def error(this: gtsam.CustomFactor, values: gtsam.Values, H: list | None) -> FloatArray:
        x = values.atVector(this.keys()[0])
        res = camera.project_one(index, float(x[0]), float(x[1]), float(x[IYAW]))
        if res is None:
            # behind the camera at this linearisation point: no information, zero error
            if H is not None:
                H[0] = np.zeros((2, STATE_DIM))
            return np.zeros(2)
        u, v, J = res
        if H is not None:
            Hx = np.zeros((2, STATE_DIM))
            Hx[0, :3] = J[:3]
            Hx[1, :3] = J[3:]
            H[0] = Hx
        return np.array((u - mu, v - mv))
    return error


def _pose_error(measured: FloatArray) -> Callable:
    def error(this: gtsam.CustomFactor, values: gtsam.Values, H: list | None) -> FloatArray:
        x = values.atVector(this.keys()[0])
        e = POSE_H @ x - measured
        e[2] = wrap_angle(float(e[2]))
        if H is not None:
            H[0] = POSE_H.copy()
        return e
    return error


class FixedLagSmootherTracker(Tracker):
    """Fixed-lag smoother pose tracker.

    Args (besides those of :class:`estimators.base.Tracker`):
        lag_s: smoother window, s (tracker.lag_s); states older than newest - lag are
            marginalised out. Late measurements older than the window are dropped and counted.
        robust: "huber", "cauchy" or "none": the kernel on corner and pose factors.
        robust_k: the kernel's threshold on the whitened error (2.5: corners that pass the
            chi-square gate keep nearly full weight; 1.345 costs ~1 % of accuracy here).
        relinearize_threshold: iSAM2 relinearisation threshold on state deltas: one number, or
            one per state component (default: 0.1 m / rad on the pose, 1.0 on v, omega and the
            slip factors, which enter the factors almost linearly; relinearising on their noise
            cost CPU spikes of several ms without changing the accuracy).
        relinearize_skip: iSAM2 checks for relinearisation every this many updates.
    """

    def __init__(self, camera: CornerCamera, motion: MotionModel | None = None,
                 lag_s: float = 1.5, gate_probability: float = 0.997,
                 max_measurement_age_s: float = 0.3, init_speed_sigma: float = 0.5,
                 init_turn_sigma: float = 1.0, init_slip_sigma: float = 0.1,
                 robust: str = "huber", robust_k: float = 2.5,
                 relinearize_threshold: float | tuple[float, ...] = RELINEARIZE_THRESHOLD,
                 relinearize_skip: int = 1, max_gap_s: float = 5.0,
                 half_turn_slip: float | None = HALF_TURN_SLIP) -> None:
        super().__init__(camera, motion, gate_probability, max_measurement_age_s,
                         init_speed_sigma, init_turn_sigma, init_slip_sigma, max_gap_s,
                         half_turn_slip)
        if not math.isfinite(lag_s) or lag_s <= 0:
            raise ValueError(f"lag_s: must be finite and > 0, got {lag_s!r}")
        if robust not in ("huber", "cauchy", "none"):
            raise ValueError(f"robust: expected 'huber', 'cauchy' or 'none', got {robust!r}")
        if not math.isfinite(robust_k) or robust_k <= 0:
            raise ValueError(f"robust_k: must be finite and > 0, got {robust_k!r}")
        thr = np.asarray(relinearize_threshold, dtype=float)
        if thr.shape not in ((), (STATE_DIM,)) or not np.all(np.isfinite(thr)) \
                or np.any(thr <= 0):
            raise ValueError(f"relinearize_threshold: must be one or {STATE_DIM} finite numbers "
                             f"> 0, got {relinearize_threshold!r}")
        self.lag_s = float(lag_s)
        self.robust = robust
        self.robust_k = float(robust_k)
        self.relinearize_threshold = np.broadcast_to(thr, (STATE_DIM,)).copy()
        if int(relinearize_skip) < 1:
            raise ValueError(f"relinearize_skip: must be >= 1, got {relinearize_skip!r}")
        self.relinearize_skip = int(relinearize_skip)
        self._gates = chi2_gates(self.gate_probability, 8)
        self._commands = CommandLog()
        self.reset()

    # ------------------------------------------------------------------------------- reset
    def reset(self, t: float | None = None, pose_xy_yaw: ArrayLike | None = None,
              cov: ArrayLike | None = None, v: float = 0.0, omega: float = 0.0,
              slip: tuple[float, float] = (1.0, 1.0)) -> None:
        params = gtsam.ISAM2Params()
        params.findUnusedFactorSlots = True
        params.relinearizeSkip = self.relinearize_skip
        thresholds = gtsam.ISAM2ThresholdMap()
        thresholds.insert((KEY_CHAR, self.relinearize_threshold))
        params.setRelinearizeThreshold(thresholds)
        self._smoother = gtsam.IncrementalFixedLagSmoother(self.lag_s, params)
        self._times: list[float] = []     # state times, increasing
        self._keys: list[int] = []        # their keys
        self._motion_index: dict[int, int] = {}  # key -> index of the factor to the next state
        self._next = 0
        self._commands.clear()
        self._counts = dict(updates=0, rejected_corners=0, rejected_measurements=0, late=0,
                            too_old=0, consecutive_rejections=0)
        self._initialised = False
        self._t = -math.inf
        self._last_used_t = -math.inf
        self._newest: tuple[float, FloatArray, FloatArray] | None = None
        if t is None and pose_xy_yaw is None:
            return
        if t is None or pose_xy_yaw is None or cov is None:
            raise ValueError("reset: give t, pose_xy_yaw and cov together (or none of them)")
        t = check_time(t)
        x, P = self._initial_state(pose_xy_yaw, cov, v, omega, slip)
        self._start(t, x, P)
        self._last_used_t = t

    def _start(self, t: float, x: FloatArray, P: FloatArray) -> None:
        key = self._new_key()
        graph = gtsam.NonlinearFactorGraph()
        graph.add(gtsam.PriorFactorVector(key, x, gtsam.noiseModel.Gaussian.Covariance(P)))
        values = gtsam.Values()
        values.insert(key, x)
        self._smoother.update(graph, values, {key: t})
        self._times, self._keys = [t], [key]
        self._t = t
        self._newest = (t, x.copy(), P.copy())
        self._initialised = True

    def _new_key(self) -> int:
        key = gtsam.symbol(KEY_CHAR, self._next)
        self._next += 1
        return key

    def _newest_state(self) -> tuple[float, FloatArray, FloatArray]:
        if self._newest is None:
            raise NotInitialisedError("the smoother has no state yet")
        t, x, P = self._newest
        return t, x.copy(), P.copy()

    @property
    def initialised(self) -> bool:
        return self._initialised

    @property
    def stats(self) -> TrackerStats:
        return TrackerStats(**self._counts)

    @property
    def time(self) -> float:
        """The tracker's current time, s (-inf before it starts)."""
        return self._t

    # ------------------------------------------------------------------------------ inputs
    def predict(self, t: float) -> None:
        t = check_time(t)
        if not self._initialised:
            return
        if t < self._t - 1e-9:
            raise ValueError(f"predict: t={t} is before the tracker time {self._t}")
        self._t = max(self._t, t)

    def update_control(self, t: float, v_left: float, v_right: float) -> None:
        """Commands drive the motion factors made after they arrive (a late command does not
        rewrite factors already in the graph)."""
        t = check_time(t)
        vl, vr = check_track_speeds(v_left, v_right)
        self._commands.add(TrackSpeeds(t, vl, vr))
        self._commands.prune(self._times[0] if self._initialised else t)

    def _robust(self, base: gtsam.noiseModel.Base) -> gtsam.noiseModel.Base:
        if self.robust == "none":
            return base
        kernel = (gtsam.noiseModel.mEstimator.Huber.Create(self.robust_k) if self.robust == "huber"
                  else gtsam.noiseModel.mEstimator.Cauchy.Create(self.robust_k))
        return gtsam.noiseModel.Robust.Create(kernel, base)

    def _state_at(self, i: int) -> tuple[FloatArray, FloatArray]:
        key = self._keys[i]
        if i == len(self._keys) - 1 and self._newest is not None:
            return self._newest[1], self._newest[2]
        return (self._smoother.calculateEstimateVector(key),
                self._smoother.marginalCovariance(key))

    def _motion_factor(self, ka: int, kb: int, ta: float, tb: float, xa: FloatArray
                       ) -> gtsam.CustomFactor:
        cmds = self._commands.window(ta, tb)
        _, _, Q = self.motion.propagate(xa, ta, tb, cmds)
        Q = 0.5 * (Q + Q.T) + 1e-12 * np.eye(STATE_DIM)
        return gtsam.CustomFactor(gtsam.noiseModel.Gaussian.Covariance(Q), [ka, kb],
                                  _motion_error(self.motion, ta, tb, cmds))

    def _process(self, t: float, kind: str, data: tuple) -> UpdateOutcome:
        newest_t = self._times[-1]
        late = t < newest_t - SAME_STATE_S
        if t < self._t - self.max_measurement_age_s or (late and t < self._times[0] - SAME_STATE_S):
            self._counts["too_old"] += 1
            logger.debug("smoother: %s at t=%.3f s dropped (too old for t=%.3f s or the window)",
                         kind, t, self._t)
            return UpdateOutcome(False, "too old", late=True)
        # which state the measurement belongs to, and the prior to gate it against
        if not late:
            i_prev = len(self._times) - 1
        else:
            i_prev = bisect.bisect_right(self._times, t + SAME_STATE_S) - 1
        t_prev = self._times[i_prev]
        x_prev, P_prev = self._state_at(i_prev)
        same = abs(t - t_prev) <= SAME_STATE_S
        if same:
            x_pred, P_pred = x_prev, P_prev
        else:
            x_pred, F, Q = self.motion.propagate(x_prev, t_prev, t, self._commands)
            P_pred = F @ P_prev @ F.T + Q

        if kind == "corners":
            px, vis, sigma = data
            g = gate_corners(self.camera, x_pred, P_pred, px, vis, sigma, self._gates)
            used = tuple(bool(u) for u in g.used)
            if g.dof == 0 or not g.accepted:
                out = UpdateOutcome(False, "no corners" if g.dof == 0 else "gated",
                                    int(g.used.sum()), g.rejected, g.nis, g.dof, late, used)
                self._count(out)
                return out
            out = UpdateOutcome(True, "ok", int(g.used.sum()), g.rejected, g.nis, g.dof, late,
                                used, noise_scale=g.noise_scale)
            meas = [(int(j), px[j].copy(), float(sigma[j]) * g.noise_scale)
                    for j in np.flatnonzero(g.used)]
        else:
            z, R = data
            nis = pose_nis(x_pred, P_pred, z, R)
            if nis > self._gates[3]:
                out = UpdateOutcome(False, "gated", nis=nis, dof=3, late=late)
                self._count(out)
                return out
            out = UpdateOutcome(True, "ok", nis=nis, dof=3, late=late)
            meas = []

        graph = gtsam.NonlinearFactorGraph()
        values = gtsam.Values()
        stamps: dict = {}
        remove: list[int] = []
        motion_keys: list[int] = []   # keys whose outgoing motion factor is added, in order
        if same:
            key = self._keys[i_prev]
        else:
            key = self._new_key()
            x_init = x_pred.copy()
            values.insert(key, x_init)
            stamps[key] = t
            ka = self._keys[i_prev]
            graph.add(self._motion_factor(ka, key, t_prev, t, x_prev))
            motion_keys.append(ka)
            if late:
                kb, tb = self._keys[i_prev + 1], self._times[i_prev + 1]
                remove.append(self._motion_index.pop(ka))
                graph.add(self._motion_factor(key, kb, t, tb, x_init))
                motion_keys.append(key)
        n_motion = graph.size()
        if kind == "corners":
            for j, pix, sig in meas:
                noise = self._robust(gtsam.noiseModel.Isotropic.Sigma(2, sig))
                graph.add(gtsam.CustomFactor(noise, [key], _corner_error(self.camera, j, pix)))
        else:
            z, R = data
            graph.add(gtsam.CustomFactor(self._robust(gtsam.noiseModel.Gaussian.Covariance(R)),
                                         [key], _pose_error(z)))
        self._smoother.update(graph, values, stamps, remove)
        indices = list(self._smoother.getISAM2Result().getNewFactorsIndices())
        for k, idx in zip(motion_keys, indices[:n_motion], strict=True):
            self._motion_index[k] = idx
        if not same:
            i_new = i_prev + 1
            self._times.insert(i_new, t)
            self._keys.insert(i_new, key)
        self._t = max(self._t, t)
        self._after_update()
        if late:
            self._counts["late"] += 1
        self._count(out)
        return out

    def _after_update(self) -> None:
        kept = self._smoother.timestamps()
        n = 0
        while n < len(self._keys) - 1 and self._keys[n] not in kept:
            self._motion_index.pop(self._keys[n], None)
            n += 1
        if n:
            del self._keys[:n]
            del self._times[:n]
            self._commands.prune(self._times[0])
        key = self._keys[-1]
        x = self._smoother.calculateEstimateVector(key)
        P = self._smoother.marginalCovariance(key)
        self._newest = (self._times[-1], x, 0.5 * (P + P.T))

    def _count(self, out: UpdateOutcome) -> None:
        if not out.accepted and logger.isEnabledFor(logging.DEBUG):
            logger.debug("smoother: measurement rejected (%s, NIS %.1f, %d dof)", out.reason,
                         out.nis, out.dof)
        c = self._counts
        c["updates"] += int(out.accepted)
        c["rejected_corners"] += out.rejected_corners
        c["rejected_measurements"] += int(not out.accepted)
        c["consecutive_rejections"] = 0 if out.accepted else c["consecutive_rejections"] + 1

    # ---------------------------------------------------------------------------- estimate
    def estimate(self, t: float | None = None) -> Estimate:
        if not self._initialised or self._newest is None:
            raise NotInitialisedError("estimate: the smoother has not started (reset it or feed "
                                      "it a pose or >= 3 corners)")
        t = self._t if t is None else check_time(t)
        tn, xn, Pn = self._newest
        if t >= tn:
            x, F, Q = self.motion.propagate(xn, tn, t, self._commands)
            return self._make_estimate(t, x, F @ Pn @ F.T + Q)
        if t < self._times[0]:
            raise ValueError(f"estimate: t={t} is older than the window (from {self._times[0]})")
        i = bisect.bisect_right(self._times, t) - 1
        xa, Pa = self._state_at(i)
        x, F, Q = self.motion.propagate(xa, self._times[i], t, self._commands)
        return self._make_estimate(t, x, F @ Pa @ F.T + Q)

    @property
    def window_start(self) -> float:
        """Time of the oldest state still in the window, s (-inf before the start)."""
        return self._times[0] if self._times else -math.inf

    def smoothed(self) -> list[Estimate]:
        """The smoothed states in the window, oldest first, with their marginal covariances."""
        return [self._make_estimate(t, *self._state_at(i)) for i, t in enumerate(self._times)]
