"""Baseline: a graceful pose-following control law (Park & Kuipers 2011), as in Nav2's docking.

The manoeuvre comes from the same planner as the MPC (:func:`guidance.path.plan_path`): its pieces
become legs. A turn-in-place leg turns to the piece's final heading with a proportional, capped
yaw rate; a drive leg steers with the smooth control law towards the piece's final pose; the last
leg aims ``overshoot`` (0.25 m) past the docked pose along the entry direction, as Nav2 does, so the
heading has settled when the UGV arrives, and stops when the UGV reaches the docked pose along the
frame axis.

Control law (egocentric polar coordinates of the target, motion direction ``d``: the law steers the
*motion* heading, which is the body heading turned by pi when reversing): ``r`` the distance to
the target, ``theta`` the target's motion heading and ``delta`` the vehicle's motion heading, both
relative to the line of sight from the vehicle to the target::

    kappa = -(1/r) * [k_delta * (delta - atan(-k_phi * theta))
                      + (1 + k_phi / (1 + (k_phi theta)^2)) * sin(delta)]
    v     = v_max / (1 + beta * |kappa|^lambda),   omega = kappa * v

(angles counter-clockwise from the line of sight: a vehicle heading left of the target turns
right). Track speeds come from (v, omega) with the model's gauge, scaled
down together to the speed limit and rate-limited to the acceleration limit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from guidance.controller import ControllerBase, ControllerParams, TrackCommand
from guidance.frame import FrameGeometry
from guidance.kinematics import TrackLimits, TrackParams, track_speeds, wrap_angle
from guidance.path import PathParams


@dataclass(frozen=True)
class GracefulParams:
    """Control-law gains (k_phi, k_delta, beta, lambda as in Nav2), speeds (m/s), turn-in-place
    gain (1/s) and rate cap (rad/s), leg tolerances (m, rad), overshoot past the dock (m),
    braking deceleration for the slow-down near stops (m/s^2)."""

    k_phi: float = 3.0
    k_delta: float = 2.0
    beta: float = 0.4
    lam: float = 2.0
    v_max: float = 0.5
    v_final: float = 0.3
    v_min: float = 0.05
    turn_gain: float = 2.0
    turn_rate: float = 1.0
    leg_tolerance: float = 0.05
    yaw_tolerance: float = math.radians(1.0)
    overshoot: float = 0.25
    brake: float = 0.3

    def __post_init__(self) -> None:
        for name, value in vars(self).items():
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"GracefulParams.{name} must be a finite value > 0, got {value}")


def graceful_curvature(r: float, theta: float, delta: float, k_phi: float, k_delta: float) -> float:
    """Park & Kuipers curvature (1/m) for target distance ``r`` (m), target orientation ``theta``
    and vehicle heading ``delta`` (rad) relative to the line of sight."""
    r = max(r, 1e-3)
    return -(1.0 / r) * (k_delta * (delta - math.atan(-k_phi * theta))
                         + (1.0 + k_phi / (1.0 + (k_phi * theta) ** 2)) * math.sin(delta))


def _motion_angle(yaw: float, direction: int) -> float:
    """Math angle (from world +X, CCW) of the motion direction ``direction * forward(yaw)``."""
    return yaw + math.pi / 2 + (0.0 if direction > 0 else math.pi)


class GracefulController(ControllerBase):
    """Pose-following baseline with the same interface as :class:`MpcController`."""

    def __init__(self, frame: FrameGeometry, track: TrackParams, limits: TrackLimits,
                 path_params: PathParams, params: ControllerParams,
                 law: GracefulParams = GracefulParams()) -> None:
        self.law = law
        super().__init__(frame, track, limits, path_params, params)

    def reset(self) -> None:
        super().reset()
        self._legs: list[tuple[int, np.ndarray, bool]] = []  # (direction, end pose, final leg)
        self._leg = 0
        self._target_trace = np.zeros((0, 3))

    def predicted_trajectory(self) -> np.ndarray:
        """(2, 3): the current pose and the current leg's target pose (x, y, yaw)."""
        return self._target_trace.copy()

    def _build_legs(self) -> None:
        path = self._path
        assert path is not None and path.piece is not None
        legs: list[tuple[int, np.ndarray, bool]] = []
        pieces = np.unique(path.piece)
        for k in pieces:
            idx = np.nonzero(path.piece == k)[0]
            end = idx[-1]
            direction = int(path.direction[idx[0]]) if len(idx) else 0
            pose = np.array([path.x[end], path.y[end], path.yaw[end]])
            legs.append((direction, pose, False))
        if legs:
            d, pose, _ = legs[-1]
            legs[-1] = (d, pose, True)
        self._legs, self._leg = legs, 0

    def step(self, t: float, state) -> TrackCommand:
        """One control step at time ``t`` (s) for ``state = (x, y, yaw, v, omega)`` in F^W."""
        common = self._common_step(t, state)
        if isinstance(common, TrackCommand):
            return common
        s, pose, u_prev = common
        if self._ensure_path(t, pose, s, follow=False) or not self._legs:
            self._build_legs()
        v, omega = 0.0, 0.0
        while self._leg < len(self._legs):
            direction, target, final = self._legs[self._leg]
            if direction == 0:
                err = wrap_angle(target[2] - pose[2])
                if abs(err) <= self.law.yaw_tolerance:
                    self._leg += 1
                    continue
                omega = float(np.clip(self.law.turn_gain * err, -self.law.turn_rate,
                                      self.law.turn_rate))
                break
            res = self._drive(pose, direction, target, final)
            if res is None:
                self._leg += 1
                continue
            v, omega = res
            break
        if self._leg >= len(self._legs):
            v, omega = 0.0, 0.0
            # the path is done: let the base class see it (docked check / retry)
            self._progress = self._path.t[-1] if self._path is not None else 0.0
        ul, ur = track_speeds(v, omega, self.track)
        u = np.array([ul, ur])
        peak = float(np.max(np.abs(u)))
        if peak > self.limits.speed_max:
            u *= self.limits.speed_max / peak
        u = self.limits.rate_limit(u, u_prev, self.params.period)
        return self._emit(t, u, "ok")

    def _drive(self, pose: np.ndarray, direction: int, target: np.ndarray,
               final: bool) -> tuple[float, float] | None:
        """(v, omega) towards ``target`` driving in ``direction``; None when the leg is done."""
        law = self.law
        psi_t = _motion_angle(target[2], direction)
        u_t = np.array([math.cos(psi_t), math.sin(psi_t)])
        to_target = target[:2] - pose[:2]
        remaining = float(to_target @ u_t)  # along the target's motion direction
        dist = float(np.hypot(*to_target))
        if final:
            if remaining <= 0.0:
                return None
            aim = target[:2] + law.overshoot * u_t
            v_cap = law.v_final
        else:
            if dist <= law.leg_tolerance or (remaining <= 0.0 and dist < 4 * law.leg_tolerance):
                return None
            aim = target[:2]
            v_cap = law.v_max
        self._target_trace = np.array([pose, [aim[0], aim[1], target[2]]])
        los = aim - pose[:2]
        r = float(np.hypot(*los))
        lam = math.atan2(los[1], los[0])
        theta = wrap_angle(psi_t - lam)
        delta = wrap_angle(_motion_angle(pose[2], direction) - lam)
        kappa = graceful_curvature(r, theta, delta, law.k_phi, law.k_delta)
        v_m = v_cap / (1.0 + law.beta * abs(kappa) ** law.lam)
        v_m = min(v_m, max(law.v_min, math.sqrt(2 * law.brake * max(remaining, 0.0))))
        if not final:
            v_m = max(v_m, law.v_min)
        omega = kappa * v_m
        return direction * v_m, omega
