"""Build a docking controller from plain numbers (what the system's configuration holds).

    ctrl = make_controller("mpc", track_speed_max=0.6, track_accel_max=0.8, approach_speed=0.5,
                           track_gauge=0.40, entry="reverse", staging_distance=1.2,
                           horizon_steps=25, dt=0.1, max_solver_failures=3)

Every argument has the shipped default; units SI (m, s, rad, m/s, m/s^2).
"""

from __future__ import annotations

import math

from guidance.baseline import GracefulController, GracefulParams
from guidance.controller import ControllerParams
from guidance.frame import FrameGeometry
from guidance.kinematics import TrackLimits, TrackParams
from guidance.mpc import MpcParams
from guidance.mpc_controller import MpcController
from guidance.path import PathParams

KINDS = ("mpc", "baseline")


def make_controller(kind: str = "mpc", *, frame_length: float = 0.90, frame_width: float = 0.65,
                    ugv_length: float = 0.72, ugv_width: float = 0.48,
                    track_speed_max: float = 0.6, track_accel_max: float = 0.8,
                    approach_speed: float = 0.5, final_speed: float = 0.3,
                    track_gauge: float = 0.40, entry: str = "reverse",
                    staging_distance: float = 1.2, horizon_steps: int = 25, dt: float = 0.1,
                    max_solver_failures: int = 3, solver: str = "fatrop",
                    deadline_s: float | None = 0.05, period: float = 0.1, delay: float = 0.0,
                    lateral_tol: float = 0.03, longitudinal_tol: float = 0.05,
                    yaw_tol: float = math.radians(2.0), measurement_blend: float = 1.0,
                    max_retries: int = 2, jit: bool = False
                    ) -> MpcController | GracefulController:
    """An :class:`MpcController` (``kind="mpc"``) or :class:`GracefulController` ("baseline").

    ``period``: the rate the caller steps the controller at (s); ``delay``: actuation delay to
    compensate (s); ``deadline_s``: an MPC solve slower than this counts as failed (None: none).
    Raises ``ValueError`` naming the bad argument.
    """
    if kind not in KINDS:
        raise ValueError(f"make_controller: kind must be one of {KINDS}, got {kind!r}")
    frame = FrameGeometry(frame_length=frame_length, frame_width=frame_width,
                          ugv_length=ugv_length, ugv_width=ugv_width,
                          staging_distance=staging_distance, entry=entry)
    track = TrackParams(gauge=track_gauge)
    limits = TrackLimits(speed_max=track_speed_max, accel_max=track_accel_max)
    path = PathParams(cruise_speed=approach_speed, final_speed=min(final_speed, approach_speed),
                      gauge=track_gauge)
    params = ControllerParams(period=period, delay=delay, lateral_tol=lateral_tol,
                              longitudinal_tol=longitudinal_tol, yaw_tol=yaw_tol,
                              measurement_blend=measurement_blend, max_retries=max_retries)
    if kind == "baseline":
        law = GracefulParams(v_max=approach_speed, v_final=path.final_speed)
        return GracefulController(frame, track, limits, path, params, law)
    mpc = MpcParams(horizon_steps=horizon_steps, dt=dt, solver=solver, jit=jit)
    return MpcController(frame, track, limits, path, params, mpc,
                         max_failures=max_solver_failures, deadline_s=deadline_s)
