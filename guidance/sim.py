"""Closed-loop docking simulation on the kinematic crawler model (no perception).

The plant differs from the controller's model on purpose: its own track parameters (slip
mismatch), its tracks follow the commands with the acceleration limit after an actuation delay,
and the controller sees the state through white Gaussian noise. Used by the benchmark and tests.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from guidance.frame import FrameGeometry
from guidance.kinematics import TrackLimits, TrackParams, body_velocity, step_pose, wrap_angle


@dataclass(frozen=True)
class PlantParams:
    """Plant: ``track`` its true track parameters, actuation ``delay`` (s), state noise
    ``pos_sigma`` (m) and ``yaw_sigma`` (rad) seen by the controller, integration step ``dt``
    (s)."""

    track: TrackParams = TrackParams()
    delay: float = 0.05
    pos_sigma: float = 0.02
    yaw_sigma: float = math.radians(1.0)
    dt: float = 0.01

    def __post_init__(self) -> None:
        if self.delay < 0 or self.pos_sigma < 0 or self.yaw_sigma < 0 or not self.dt > 0:
            raise ValueError(f"PlantParams: delay, noise must be >= 0 and dt > 0, got {self}")


@dataclass
class Episode:
    """Result of one closed-loop run (true states, not the noisy ones)."""

    success: bool
    docked: bool
    time_to_dock: float
    final_pose: np.ndarray
    rail_violation: bool
    path_length: float
    solve_ms: list[float] = field(default_factory=list)
    solve_cpu_ms: list[float] = field(default_factory=list)
    statuses: dict[str, int] = field(default_factory=dict)
    trajectory: np.ndarray | None = None


def run_episode(controller, frame: FrameGeometry, limits: TrackLimits, plant: PlantParams,
                start: tuple[float, float, float], rng: np.random.Generator,
                period: float = 0.1, t_max: float = 60.0, keep_trajectory: bool = False,
                success_lateral: float = 0.03, success_yaw: float = math.radians(2.0),
                success_longitudinal: float = 0.05) -> Episode:
    """Run ``controller`` (``reset()``/``step(t, state)``/``docked``) from ``start`` = (x, y, yaw).

    Success: the controller reports docked (or the run ends at rest) with the true pose within
    ``success_lateral`` (m), ``success_longitudinal`` (m), ``success_yaw`` (rad) of the docked
    pose, and no footprint corner ever across a rail inside the corridor.
    """
    controller.reset()
    x, y, yaw = (float(v) for v in start)
    u_act = np.zeros(2)          # track speeds the plant has now
    pending: list[tuple[float, np.ndarray]] = []  # (time it takes effect, command)
    u_target = np.zeros(2)
    t = 0.0
    violation = frame.rail_violation(x, y, yaw)
    length = 0.0
    solve_ms: list[float] = []
    solve_cpu_ms: list[float] = []
    statuses: dict[str, int] = {}
    traj = []
    docked_at = math.nan
    steps_per_control = max(1, int(round(period / plant.dt)))
    k = 0
    while t < t_max:
        if k % steps_per_control == 0:
            v, omega = body_velocity(u_act[0], u_act[1], plant.track)
            noisy = np.array([x + rng.normal(0, plant.pos_sigma),
                              y + rng.normal(0, plant.pos_sigma),
                              wrap_angle(yaw + rng.normal(0, plant.yaw_sigma)), v, omega])
            cmd = controller.step(t, noisy)
            statuses[cmd.status] = statuses.get(cmd.status, 0) + 1
            if cmd.solve_ms > 0:
                solve_ms.append(cmd.solve_ms)
                last = getattr(controller, "last_solution", None)
                if last is not None:
                    solve_cpu_ms.append(last.cpu_s * 1e3)
            pending.append((t + plant.delay, np.array([cmd.v_left, cmd.v_right])))
            if controller.docked and math.isnan(docked_at):
                docked_at = t
        while pending and pending[0][0] <= t + 1e-9:
            u_target = pending.pop(0)[1]
        u_act = limits.rate_limit(u_target, u_act, plant.dt)
        nx, ny, nyaw = step_pose(x, y, yaw, u_act[0], u_act[1], plant.dt, plant.track)
        length += math.hypot(nx - x, ny - y)
        x, y, yaw = nx, ny, nyaw
        if not violation and frame.rail_violation(x, y, yaw):
            violation = True
        if keep_trajectory:
            traj.append((t, x, y, yaw, u_act[0], u_act[1]))
        t += plant.dt
        k += 1
        at_rest = abs(u_act[0]) < 1e-3 and abs(u_act[1]) < 1e-3
        if not math.isnan(docked_at) and at_rest:
            break
        if statuses.get("stop", 0) > 0 and at_rest and not controller.docked:
            break
    ex, ey, eyaw = frame.dock_errors(x, y, yaw)
    within = (abs(ex) <= success_lateral and abs(ey) <= success_longitudinal
              and abs(eyaw) <= success_yaw)
    docked = bool(controller.docked)
    return Episode(success=docked and within and not violation, docked=docked,
                   time_to_dock=docked_at, final_pose=np.array([x, y, yaw]),
                   rail_violation=violation, path_length=length, solve_ms=solve_ms,
                   solve_cpu_ms=solve_cpu_ms,
                   statuses=statuses, trajectory=np.array(traj) if keep_trajectory else None)
