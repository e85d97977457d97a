"""The simulated crawler plant: frames, actuator lag, limits, slip, skid steering, noise."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hil.plant import CrawlerPlant, PlantParams
from recovery.config import load_config

NO_SLIP = PlantParams(slip=0.0, icr_factor=1.0)


def _drive(plant: CrawlerPlant, left: float, right: float, duration: float,
           dt: float = 0.01) -> None:
    plant.set_setpoints(left, right)
    for _ in range(round(duration / dt)):
        plant.step(dt)


def test_forward_at_yaw_zero_moves_along_world_plus_y() -> None:
    p = CrawlerPlant(NO_SLIP)
    _drive(p, 0.5, 0.5, 2.0)
    x, y, yaw = p.pose
    assert abs(x) < 1e-12 and yaw == 0.0
    # distance = 0.5 m/s * 2 s minus the lag's deficit (about tau * v)
    assert y == pytest.approx(1.0 - 0.5 * NO_SLIP.actuator_tau_s, abs=0.01)


@pytest.mark.parametrize("yaw", [math.pi / 2, -math.pi / 2, math.pi, 0.7])
def test_forward_direction_is_minus_sin_cos(yaw: float) -> None:
    p = CrawlerPlant(NO_SLIP, yaw=yaw)
    _drive(p, 0.4, 0.4, 1.0)
    d = p.pose[:2] / np.linalg.norm(p.pose[:2])
    assert d == pytest.approx([-math.sin(yaw), math.cos(yaw)], abs=1e-9)


def test_skid_steering_turns_counter_clockwise_when_right_is_faster() -> None:
    params = PlantParams(slip=0.0, icr_factor=1.25)
    p = CrawlerPlant(params)
    _drive(p, -0.2, 0.2, 2.0)
    w = (0.2 - -0.2) / (params.icr_factor * params.track_gauge)
    assert p.yaw_rate == pytest.approx(w, rel=1e-6)
    assert np.linalg.norm(p.pose[:2]) < 1e-9   # turning on the spot


def test_first_order_lag_and_acceleration_limit() -> None:
    tau = 0.1
    p = CrawlerPlant(PlantParams(actuator_tau_s=tau, motor_accel_max=100.0))
    _drive(p, 0.5, 0.5, tau, dt=0.001)
    assert p.v_left == pytest.approx(0.5 * (1 - math.exp(-1)), rel=1e-6)
    q = CrawlerPlant(PlantParams(actuator_tau_s=0.01, motor_accel_max=1.0))
    _drive(q, 0.5, 0.5, 0.2, dt=0.001)
    assert q.v_left == pytest.approx(0.2, abs=1e-6)   # limited to 1 m/s^2


def test_speed_saturation() -> None:
    p = CrawlerPlant(PlantParams(speed_max=0.5))
    _drive(p, 2.0, -2.0, 2.0)
    assert p.track_speeds == pytest.approx((0.5, -0.5))


def test_slip_shortens_the_path_and_terrain_noise_is_seeded() -> None:
    plain = CrawlerPlant(PlantParams(slip=0.0))
    slipping = CrawlerPlant(PlantParams(slip=0.1))
    for p in (plain, slipping):
        _drive(p, 0.5, 0.5, 2.0)
    assert slipping.y == pytest.approx(0.9 * plain.y, rel=1e-9)
    runs = []
    for seed in (1, 1, 2):
        p = CrawlerPlant(PlantParams(terrain_slip_sigma=0.05), seed=seed)
        _drive(p, 0.5, 0.5, 2.0)
        runs.append(tuple(p.pose))
    assert runs[0] == runs[1] and runs[0] != runs[2]
    assert abs(runs[0][2]) > 1e-4   # uneven slip makes it veer


def test_step_is_independent_of_how_time_is_cut() -> None:
    a, b = CrawlerPlant(), CrawlerPlant()
    _drive(a, 0.3, 0.5, 1.0, dt=0.005)
    _drive(b, 0.3, 0.5, 1.0, dt=0.1)
    assert a.pose == pytest.approx(b.pose, abs=1e-9)
    assert a.t == pytest.approx(1.0)


def test_battery_drains_and_bad_input_is_refused() -> None:
    p = CrawlerPlant(PlantParams(battery_drain_per_mps=1.0), battery_pct=50.0)
    _drive(p, 0.5, 0.5, 2.0)
    assert 48.0 < p.battery_pct < 50.0 and p.state().battery_pct == p.battery_pct
    with pytest.raises(ValueError, match="dt"):
        p.step(-0.1)
    with pytest.raises(ValueError, match="set-point"):
        p.set_setpoints(float("nan"), 0.0)
    with pytest.raises(ValueError, match="icr_factor"):
        PlantParams(icr_factor=0.9)
    with pytest.raises(ValueError, match="slip"):
        PlantParams(slip=1.0)
    assert PlantParams.from_config(load_config()).track_gauge == 0.40
