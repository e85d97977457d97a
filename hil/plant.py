"""The simulated crawler UGV: the true world the controller drives (not the controller's model).

Deliberately independent of ``guidance/``'s kinematics: each track follows its set-point through
a first-order actuator lag (time constant ``actuator_tau_s``) with a motor acceleration limit and
a speed saturation; the tracks slip longitudinally (a nominal slip fraction plus, optionally,
terrain noise: an Ornstein-Uhlenbeck process per track), and skid steering turns about an
instantaneous centre of rotation farther out than the track gauge (``icr_factor`` >= 1, the
"expanded gauge" of skid-steered vehicles). Battery drains with time and speed.

Frames: the pose is the UGV centre in F^W, (x, y) m and yaw rad; yaw = 0 means the UGV's forward
axis (+Y of F^R) points along world +Y, and forward motion moves the centre along
(-sin yaw, cos yaw). Positive yaw rate is counter-clockwise seen from above (right track faster).

Time is explicit: :meth:`CrawlerPlant.step` advances by ``dt`` seconds; nothing reads a clock.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class PlantParams:
    """Physical parameters of the simulated vehicle (SI units).

    Args:
        track_gauge: distance between the track centres, m.
        speed_max: saturation of each track's surface speed, m/s.
        motor_accel_max: physical acceleration limit of each track, m/s^2.
        actuator_tau_s: first-order lag of the track speed to its set-point, s.
        slip: nominal longitudinal slip fraction (ground speed = track speed * (1 - slip)).
        icr_factor: effective turning gauge / track gauge (>= 1; skid steering).
        terrain_slip_sigma: stationary std of the extra slip per track (0 = no terrain noise).
        terrain_tau_s: correlation time of the terrain slip noise, s.
        battery_drain_idle: %/s while standing.
        battery_drain_per_mps: extra %/s per m/s of mean |track speed|.
        max_substep_s: integration sub-step, s.
    """

    track_gauge: float = 0.40
    speed_max: float = 0.7
    motor_accel_max: float = 4.0
    actuator_tau_s: float = 0.06
    slip: float = 0.03
    icr_factor: float = 1.15
    terrain_slip_sigma: float = 0.0
    terrain_tau_s: float = 0.5
    battery_drain_idle: float = 0.002
    battery_drain_per_mps: float = 0.02
    max_substep_s: float = 0.005

    def __post_init__(self) -> None:
        positive = ("track_gauge", "speed_max", "motor_accel_max", "actuator_tau_s",
                    "terrain_tau_s", "max_substep_s")
        for name in positive:
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"PlantParams.{name}: must be finite and > 0, got {v!r}")
        if not 0 <= self.slip < 1:
            raise ValueError(f"PlantParams.slip: must lie in [0, 1), got {self.slip!r}")
        if not self.icr_factor >= 1:
            raise ValueError(f"PlantParams.icr_factor: must be >= 1, got {self.icr_factor!r}")
        for name in ("terrain_slip_sigma", "battery_drain_idle", "battery_drain_per_mps"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"PlantParams.{name}: must be finite and >= 0, got {v!r}")

    @classmethod
    def from_config(cls, config, **overrides) -> PlantParams:
        """Parameters with the gauge of ``recovery.config.Config.limits``."""
        overrides.setdefault("track_gauge", config.limits.track_gauge)
        return cls(**overrides)


@dataclass(frozen=True)
class PlantState:
    """Snapshot of the true vehicle at time ``t`` (s)."""

    t: float
    x: float
    y: float
    yaw: float
    v_left: float          #: track surface speed (what the ECU measures), m/s
    v_right: float
    v_forward: float       #: true ground speed along the UGV's +Y, m/s
    yaw_rate: float        #: rad/s, counter-clockwise positive
    setpoint_left: float
    setpoint_right: float
    battery_pct: float


class CrawlerPlant:
    """Simulated crawler dynamics (see module docstring).

    Args:
        params: physical parameters.
        x, y, yaw: initial pose in F^W (m, rad).
        battery_pct: initial state of charge (%).
        seed: seed of the terrain noise.
    """

    def __init__(self, params: PlantParams | None = None, x: float = 0.0, y: float = 0.0,
                 yaw: float = 0.0, battery_pct: float = 100.0, seed: int = 0) -> None:
        self.params = params or PlantParams()
        for name, v in (("x", x), ("y", y), ("yaw", yaw)):
            if not math.isfinite(v):
                raise ValueError(f"CrawlerPlant: {name} must be finite, got {v!r}")
        if not 0 <= battery_pct <= 100:
            raise ValueError(f"CrawlerPlant: battery_pct must lie in [0, 100], got {battery_pct}")
        self.t = 0.0
        self.x, self.y, self.yaw = float(x), float(y), _wrap(float(yaw))
        self.v_left = self.v_right = 0.0
        self.setpoint_left = self.setpoint_right = 0.0
        self.battery_pct = float(battery_pct)
        self._rng = np.random.default_rng(seed)
        self._terrain = np.zeros(2)
        self.v_forward = 0.0
        self.yaw_rate = 0.0

    # ---------------------------------------------------------------- inputs
    def set_setpoints(self, left: float, right: float) -> None:
        """Track speed set-points (m/s, forward positive), held until the next call."""
        if not (math.isfinite(left) and math.isfinite(right)):
            raise ValueError(f"CrawlerPlant.set_setpoints: non-finite set-point {left}, {right}")
        self.setpoint_left = float(left)
        self.setpoint_right = float(right)

    def step(self, dt: float) -> None:
        """Advance the vehicle by ``dt`` seconds (sub-stepped at ``max_substep_s``)."""
        if not (math.isfinite(dt) and dt >= 0):
            raise ValueError(f"CrawlerPlant.step: dt must be finite and >= 0, got {dt!r}")
        if dt == 0:
            return
        n = max(1, math.ceil(dt / self.params.max_substep_s - 1e-9))
        h = dt / n
        for _ in range(n):
            self._substep(h)
        self.t += dt

    def _substep(self, h: float) -> None:
        p = self.params
        self.v_left = self._actuate(self.v_left, self.setpoint_left, h)
        self.v_right = self._actuate(self.v_right, self.setpoint_right, h)
        if p.terrain_slip_sigma > 0:
            a = math.exp(-h / p.terrain_tau_s)
            self._terrain = a * self._terrain + p.terrain_slip_sigma * math.sqrt(1 - a * a) \
                * self._rng.standard_normal(2)
        slip_l = min(max(p.slip + self._terrain[0], 0.0), 0.9)
        slip_r = min(max(p.slip + self._terrain[1], 0.0), 0.9)
        g_l = self.v_left * (1 - slip_l)
        g_r = self.v_right * (1 - slip_r)
        v = 0.5 * (g_l + g_r)
        w = (g_r - g_l) / (p.icr_factor * p.track_gauge)
        yaw_mid = self.yaw + 0.5 * w * h
        self.x += -math.sin(yaw_mid) * v * h
        self.y += math.cos(yaw_mid) * v * h
        self.yaw = _wrap(self.yaw + w * h)
        self.v_forward, self.yaw_rate = v, w
        mean_speed = 0.5 * (abs(self.v_left) + abs(self.v_right))
        self.battery_pct = max(0.0, self.battery_pct - h * (p.battery_drain_idle
                                                            + p.battery_drain_per_mps * mean_speed))

    def _actuate(self, v: float, setpoint: float, h: float) -> float:
        p = self.params
        target = min(max(setpoint, -p.speed_max), p.speed_max)
        # exact first-order response over h, then the motor's acceleration limit
        dv = (target - v) * (1 - math.exp(-h / p.actuator_tau_s))
        limit = p.motor_accel_max * h
        dv = min(max(dv, -limit), limit)
        return min(max(v + dv, -p.speed_max), p.speed_max)

    # ---------------------------------------------------------------- outputs
    @property
    def pose(self) -> np.ndarray:
        """(x, y, yaw) of the UGV centre in F^W: m, m, rad in (-pi, pi]."""
        return np.array([self.x, self.y, self.yaw])

    @property
    def track_speeds(self) -> tuple[float, float]:
        """Measured track surface speeds (left, right), m/s."""
        return self.v_left, self.v_right

    def state(self) -> PlantState:
        """Snapshot of the whole state."""
        return PlantState(self.t, self.x, self.y, self.yaw, self.v_left, self.v_right,
                          self.v_forward, self.yaw_rate, self.setpoint_left,
                          self.setpoint_right, self.battery_pct)

    def set_pose(self, x: float, y: float, yaw: float) -> None:
        """Place the vehicle (e.g. at a scenario's start); speeds are kept."""
        self.x, self.y, self.yaw = float(x), float(y), _wrap(float(yaw))


def _wrap(angle: float) -> float:
    """Wrap to (-pi, pi]."""
    a = math.fmod(angle + math.pi, 2 * math.pi)
    if a <= 0:
        a += 2 * math.pi
    return a - math.pi
