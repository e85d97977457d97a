"""Crawler kinematics: one definition for numpy and CasADi, conventions, limits."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from guidance.kinematics import (
    TrackLimits,
    TrackParams,
    body_velocity,
    forward_axis,
    starboard_axis,
    step_pose,
    track_speeds,
)
from recovery.geometry import rot_z

PARAMS = TrackParams(gauge=0.40, eta=0.9)


def test_forward_axis_matches_rot_z() -> None:
    for yaw in (0.0, 0.3, -1.2, math.pi, 2.5):
        R = rot_z(yaw)
        assert np.allclose(forward_axis(yaw), (R @ [0.0, 1.0, 0.0])[:2])
        assert np.allclose(starboard_axis(yaw), (R @ [1.0, 0.0, 0.0])[:2])


def test_yaw_zero_drives_along_plus_y() -> None:
    x, y, yaw = step_pose(0.0, 0.0, 0.0, 0.5, 0.5, 1.0, TrackParams())
    assert x == pytest.approx(0.0, abs=1e-12)
    assert y == pytest.approx(0.5)
    assert yaw == pytest.approx(0.0)


def test_straight_line_any_heading() -> None:
    yaw0 = 0.7
    x, y, yaw = step_pose(1.0, 2.0, yaw0, -0.3, -0.3, 2.0, PARAMS, substeps=4)
    d = -0.3 * 0.9 * 2.0
    assert x == pytest.approx(1.0 - math.sin(yaw0) * d)
    assert y == pytest.approx(2.0 + math.cos(yaw0) * d)
    assert yaw == pytest.approx(yaw0)


def test_turn_in_place_keeps_position() -> None:
    x, y, yaw = step_pose(0.5, -0.2, 0.1, -0.2, 0.2, 1.5, PARAMS, substeps=3)
    assert (x, y) == pytest.approx((0.5, -0.2), abs=1e-12)
    # right track faster -> positive (counter-clockwise, to port) yaw rate
    assert yaw == pytest.approx(0.1 + 0.9 * 0.4 / 0.40 * 1.5)


def test_constant_turn_stays_on_circle() -> None:
    v, omega = body_velocity(0.3, 0.5, PARAMS)
    radius = v / omega
    x, y, yaw = 0.0, 0.0, 0.0
    for _ in range(50):
        x, y, yaw = step_pose(x, y, yaw, 0.3, 0.5, 0.1, PARAMS)
    # centre of the circle lies to port (-X body axis) at distance radius
    cx, cy = -radius, 0.0
    assert math.hypot(x - cx, y - cy) == pytest.approx(radius, rel=1e-6)


def test_track_speeds_inverts_body_velocity() -> None:
    for ul, ur in ((0.1, 0.4), (-0.6, 0.6), (0.2, -0.5)):
        v, omega = body_velocity(ul, ur, PARAMS)
        assert track_speeds(v, omega, PARAMS) == pytest.approx((ul, ur))


def test_symbolic_equals_numpy() -> None:
    sx = ca.SX.sym("s", 5)
    out = step_pose(sx[0], sx[1], sx[2], sx[3], sx[4], 0.1, PARAMS, substeps=2)
    f = ca.Function("f", [sx], [ca.vertcat(*out)])
    mx = ca.MX.sym("m", 5)
    g = ca.Function("g", [mx], [ca.vertcat(*step_pose(mx[0], mx[1], mx[2], mx[3], mx[4], 0.1,
                                                       PARAMS, substeps=2))])
    rng = np.random.default_rng(3)
    batch = rng.uniform([-3, -3, -math.pi, -0.6, -0.6], [3, 3, math.pi, 0.6, 0.6], (20, 5))
    numeric = np.column_stack(step_pose(batch[:, 0], batch[:, 1], batch[:, 2], batch[:, 3],
                                        batch[:, 4], 0.1, PARAMS, substeps=2))
    for row, expect in zip(batch, numeric, strict=True):
        assert np.allclose(np.asarray(f(row)).ravel(), expect, atol=1e-12)
        assert np.allclose(np.asarray(g(row)).ravel(), expect, atol=1e-12)
        scalar = step_pose(*row, 0.1, PARAMS, substeps=2)
        assert np.allclose(scalar, expect, atol=1e-12)


def test_limits_rate_limit_and_clip() -> None:
    lim = TrackLimits(speed_max=0.6, accel_max=0.8)
    u = lim.rate_limit(np.array([0.6, -0.6]), np.array([0.0, 0.0]), 0.1)
    assert u == pytest.approx([0.08, -0.08])
    assert lim.clip_speed(np.array([1.0, -2.0])) == pytest.approx([0.6, -0.6])


@pytest.mark.parametrize("kwargs", [{"gauge": 0.0}, {"gauge": float("nan")}, {"eta": 0.0}])
def test_bad_track_params(kwargs) -> None:
    with pytest.raises(ValueError, match="TrackParams"):
        TrackParams(**kwargs)


def test_bad_limits() -> None:
    with pytest.raises(ValueError, match="speed_max"):
        TrackLimits(speed_max=-1.0)
