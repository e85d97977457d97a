"""Crawler (skid-steer) track kinematics, written once for floats, numpy arrays and CasADi SX/MX.

Frames and conventions (the repo's, see docs/architecture.md):

- World F^W: origin at the UGV's centre on the hanging frame, X starboard, Y forward (away from the
  carrier), Z up.
- Body F^R: X starboard, Y forward. The attitude is ``R_world_ugv = rot_z(yaw)``, so the body's
  forward axis in the world is ``R @ (0, 1) = (-sin(yaw), cos(yaw))`` and its starboard axis is
  ``R @ (1, 0) = (cos(yaw), sin(yaw))``. ``yaw = 0`` faces world +Y; positive yaw turns to port
  (counter-clockwise seen from above).
- Pose state ``(x, y, yaw)`` in m, m, rad. Body forward speed ``v`` (m/s, negative = reversing)
  moves the centre by ``(-sin(yaw), cos(yaw)) * v``; yaw rate ``omega`` (rad/s) about +Z.
- Tracks: the left (port, body -X) and right (starboard, body +X) track speeds (m/s, positive
  drives forward).  ICR-style model with an *effective* track gauge ``B`` (the gauge the vehicle
  turns as if it had, larger than the geometric one because the tracks skid) and a longitudinal
  track efficiency ``eta`` (1 = no slip)::

      v     = eta * (v_left + v_right) / 2
      omega = eta * (v_right - v_left) / B

  Equal and opposite track speeds turn the vehicle in place.

Every function here uses only ``+ - * /`` and :func:`sin` / :func:`cos` from this module, which
dispatch to CasADi when given a CasADi symbol and to numpy otherwise, so the MPC's symbolic model
and the numpy simulation are the same code.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np


def _is_casadi(value: Any) -> bool:
    return type(value).__module__.split(".")[0] == "casadi"


def sin(a: Any) -> Any:
    """sin for floats, numpy arrays and CasADi expressions."""
    if _is_casadi(a):
        import casadi

        return casadi.sin(a)
    return np.sin(a)


def cos(a: Any) -> Any:
    """cos for floats, numpy arrays and CasADi expressions."""
    if _is_casadi(a):
        import casadi

        return casadi.cos(a)
    return np.cos(a)


@dataclass(frozen=True)
class TrackParams:
    """Track model: effective gauge ``gauge`` (m, > 0), longitudinal efficiency ``eta`` (0, 1.5]."""

    gauge: float = 0.40
    eta: float = 1.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.gauge) and self.gauge > 0):
            raise ValueError(f"TrackParams.gauge must be a finite value > 0 m, got {self.gauge}")
        if not (math.isfinite(self.eta) and 0 < self.eta <= 1.5):
            raise ValueError(f"TrackParams.eta must lie in (0, 1.5], got {self.eta}")


@dataclass(frozen=True)
class TrackLimits:
    """Per-track speed limit ``speed_max`` (m/s) and acceleration limit ``accel_max`` (m/s^2)."""

    speed_max: float = 0.6
    accel_max: float = 0.8

    def __post_init__(self) -> None:
        for name in ("speed_max", "accel_max"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"TrackLimits.{name} must be a finite value > 0, got {value}")

    def clip_speed(self, u: np.ndarray) -> np.ndarray:
        """Clip track speeds (m/s) to +-speed_max."""
        return np.clip(np.asarray(u, dtype=float), -self.speed_max, self.speed_max)

    def rate_limit(self, u: np.ndarray, u_prev: np.ndarray, dt: float) -> np.ndarray:
        """Move from ``u_prev`` towards ``u`` by at most ``accel_max * dt`` per track, then clip."""
        u = np.asarray(u, dtype=float)
        u_prev = np.asarray(u_prev, dtype=float)
        step = self.accel_max * dt
        return self.clip_speed(u_prev + np.clip(u - u_prev, -step, step))


def forward_axis(yaw: Any) -> tuple[Any, Any]:
    """The body's forward axis in F^W, ``(-sin(yaw), cos(yaw))`` (``rot_z(yaw) @ (0, 1)``)."""
    return -sin(yaw), cos(yaw)


def starboard_axis(yaw: Any) -> tuple[Any, Any]:
    """The body's starboard axis in F^W, ``(cos(yaw), sin(yaw))`` (``rot_z(yaw) @ (1, 0)``)."""
    return cos(yaw), sin(yaw)


def body_velocity(v_left: Any, v_right: Any, params: TrackParams) -> tuple[Any, Any]:
    """Track speeds (m/s) to body forward speed ``v`` (m/s) and yaw rate ``omega`` (rad/s)."""
    v = params.eta * (v_left + v_right) * 0.5
    omega = params.eta * (v_right - v_left) / params.gauge
    return v, omega


def track_speeds(v: Any, omega: Any, params: TrackParams) -> tuple[Any, Any]:
    """Inverse of :func:`body_velocity`: ``(v, omega)`` to ``(v_left, v_right)`` in m/s."""
    half = omega * params.gauge * 0.5
    return (v - half) / params.eta, (v + half) / params.eta


def pose_derivative(x: Any, y: Any, yaw: Any, v_left: Any, v_right: Any,
                    params: TrackParams) -> tuple[Any, Any, Any]:
    """Time derivative of the world pose ``(x, y, yaw)`` under the given track speeds."""
    v, omega = body_velocity(v_left, v_right, params)
    fx, fy = forward_axis(yaw)
    return fx * v, fy * v, omega


def step_pose(x: Any, y: Any, yaw: Any, v_left: Any, v_right: Any, dt: float,
              params: TrackParams, substeps: int = 1) -> tuple[Any, Any, Any]:
    """Integrate the pose over ``dt`` s with constant track speeds (classic RK4, ``substeps``).

    Works on floats, numpy arrays (element-wise, batched) and CasADi SX/MX alike.
    """
    if substeps < 1:
        raise ValueError(f"substeps must be >= 1, got {substeps}")
    h = dt / substeps
    for _ in range(substeps):
        k1 = pose_derivative(x, y, yaw, v_left, v_right, params)
        k2 = pose_derivative(x + 0.5 * h * k1[0], y + 0.5 * h * k1[1], yaw + 0.5 * h * k1[2],
                             v_left, v_right, params)
        k3 = pose_derivative(x + 0.5 * h * k2[0], y + 0.5 * h * k2[1], yaw + 0.5 * h * k2[2],
                             v_left, v_right, params)
        k4 = pose_derivative(x + h * k3[0], y + h * k3[1], yaw + h * k3[2], v_left, v_right, params)
        x = x + h / 6.0 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        y = y + h / 6.0 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        yaw = yaw + h / 6.0 * (k1[2] + 2 * k2[2] + 2 * k3[2] + k4[2])
    return x, y, yaw


def wrap_angle(angle: Any) -> Any:
    """Wrap angles (rad, float or numpy array) to (-pi, pi]."""
    a = np.asarray(angle, dtype=float)
    wrapped = -np.remainder(-a + np.pi, 2 * np.pi) + np.pi
    return float(wrapped) if wrapped.ndim == 0 else wrapped
