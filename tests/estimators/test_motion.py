"""Motion model: arc integration, analytic Jacobians, regimes, noise."""

import math

import numpy as np
import pytest

from estimators.motion import (
    IV,
    IW,
    STATE_DIM,
    CommandLog,
    MotionModel,
    TrackSpeeds,
    arc,
)


def _num_jac(f, x, h=1e-6):
    cols = []
    for i in range(len(x)):
        d = np.zeros(len(x))
        d[i] = h
        cols.append((f(x + d) - f(x - d)) / (2 * h))
    return np.column_stack(cols)


@pytest.mark.parametrize("v,w,dt", [(0.5, 0.8, 0.1), (0.3, 1e-7, 0.033), (-0.2, -1.0, 0.2),
                                    (0.0, 0.5, 0.05)])
def test_arc_jacobian(v, w, dt):
    def f(p):
        return np.array(arc(0.1, 0.2, p[0], p[1], p[2], dt)[:2])
    _, _, _, J = arc(0.1, 0.2, 0.7, v, w, dt)
    np.testing.assert_allclose(J, _num_jac(f, np.array([0.7, v, w])), atol=1e-7)


def test_arc_geometry():
    # facing +Y (yaw 0) forward 1 m
    x, y, yaw, _ = arc(0.0, 0.0, 0.0, 1.0, 0.0, 1.0)
    assert (x, y, yaw) == pytest.approx((0.0, 1.0, 0.0))
    # a quarter circle of radius 1 turning to port (w > 0) ends at (-1, 1) facing -X
    x, y, yaw, _ = arc(0.0, 0.0, 0.0, 1.0, 1.0, math.pi / 2)
    assert (x, y, yaw) == pytest.approx((-1.0, 1.0, math.pi / 2))


@pytest.mark.parametrize("cmd", [None, TrackSpeeds(0.0, 0.3, 0.5)])
def test_step_jacobian(cmd):
    m = MotionModel()
    x0 = np.array([0.2, 1.5, 0.4, 0.35, -0.6, 0.95, 0.8])
    _, F, Q = m.step(x0, 0.05, cmd)
    np.testing.assert_allclose(F, _num_jac(lambda x: m.step(x, 0.05, cmd)[0], x0), atol=1e-7)
    assert np.linalg.eigvalsh(Q)[0] > 0


def test_propagate_matches_chained_steps_and_switches_on_staleness():
    m = MotionModel(command_timeout_s=0.3)
    log = CommandLog()
    log.add(TrackSpeeds(0.0, 0.4, 0.4))
    x0 = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.9, 1.0])
    x1, F, _ = m.propagate(x0, 0.0, 1.0, log)
    # commanded for 0.3 s at a_v * 0.4 = 0.36 m/s, then constant velocity at that speed
    assert x1[IV] == pytest.approx(0.36)
    assert x1[1] == pytest.approx(0.36 * 1.0)
    np.testing.assert_allclose(F, _num_jac(lambda x: m.propagate(x, 0.0, 1.0, log)[0], x0),
                               atol=1e-6)
    # splitting the interval gives the same state
    xa, _, _ = m.propagate(x0, 0.0, 0.45, log)
    xb, _, _ = m.propagate(xa, 0.45, 1.0, log)
    np.testing.assert_allclose(xb, x1, atol=1e-12)


def test_commands_turn_the_right_way():
    m = MotionModel(track_gauge=0.4)
    log = CommandLog()
    log.add(TrackSpeeds(0.0, 0.1, 0.3))       # right track faster: turn to port, omega > 0
    x = np.zeros(STATE_DIM)
    x[5:] = 1.0
    x1, _, _ = m.propagate(x, 0.0, 0.2, log)
    assert x1[IW] == pytest.approx(0.5)
    assert x1[IV] == pytest.approx(0.2)


def test_covariance_grows_without_measurements():
    m = MotionModel()
    x = np.array([0.0, 2.0, 0.0, 0.4, 0.1, 1.0, 1.0])
    _, F1, Q1 = m.propagate(x, 0.0, 1.0, None)
    _, F3, Q3 = m.propagate(x, 0.0, 3.0, None)
    assert np.trace(Q3[:2, :2]) > 5 * np.trace(Q1[:2, :2])


def test_bad_parameters():
    with pytest.raises(ValueError, match="track_gauge"):
        MotionModel(track_gauge=0.0)
    with pytest.raises(ValueError, match="accel_sigma"):
        MotionModel(accel_sigma=float("nan"))
    with pytest.raises(ValueError, match="before"):
        MotionModel().propagate(np.zeros(STATE_DIM), 1.0, 0.5, None)
