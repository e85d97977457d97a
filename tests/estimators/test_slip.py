"""Crawler kinematics with online slip: through a camera dropout, the commands with the slip
learnt before it predict the UGV far better than constant velocity or the raw commands."""

import math

import numpy as np
import pytest

from estimators import EkfTracker, MotionModel
from estimators.motion import CommandLog, TrackSpeeds
from tests.estimators.fixtures import default_camera, noisy_corners

GAUGE = 0.4
TRUE_SLIP = (0.85, 0.7)


def _commands(t: float) -> tuple[float, float]:
    vc = 0.3 + 0.1 * math.sin(0.7 * t)
    wc = 0.5 * math.sin(0.5 * t + 0.3)
    return vc - wc * GAUGE / 2, vc + wc * GAUGE / 2


def _truth(duration: float, rate: float = 50.0):
    model = MotionModel(track_gauge=GAUGE)
    log = CommandLog()
    times = np.arange(int(duration * rate) + 1) / rate
    for t in times:
        log.add(TrackSpeeds(float(t), *_commands(float(t))))
    x = np.array([0.3, 5.5, math.pi, 0.0, 0.0, *TRUE_SLIP])
    states = [x]
    for k in range(1, len(times)):
        x = model.propagate(x, float(times[k - 1]), float(times[k]), log)[0]
        states.append(x)
    return times, np.array(states)


def _run(tracker: EkfTracker, feed_commands: bool, times, states, seen_until: float, seed: int):
    cam = tracker.camera
    rng = np.random.default_rng(seed)
    tracker.reset(0.0, states[0, :3], np.diag([0.05, 0.05, 0.05]) ** 2)
    for k in range(1, len(times)):
        t = float(times[k])
        if feed_commands:
            tracker.update_control(float(times[k - 1]), *_commands(float(times[k - 1])))
        if k % 5 == 0 or k % 5 == 3:               # ~20 Hz camera
            tracker.predict(t)
            if t <= seen_until:
                px, vis = noisy_corners(cam, states[k], rng)
                assert vis.sum() >= 3
                tracker.update_corners(t, px, vis, 2.2)
    tracker.predict(float(times[-1]))
    e = tracker.estimate()
    return math.hypot(e.x - states[-1, 0], e.y - states[-1, 1]), e


def test_online_slip_beats_constant_velocity_and_raw_commands_through_a_dropout():
    times, states = _truth(13.0)
    cam = default_camera()
    online = EkfTracker(cam, MotionModel(track_gauge=GAUGE), init_slip_sigma=0.2)
    raw = EkfTracker(cam, MotionModel(track_gauge=GAUGE, slip_sigma=1e-6),
                     init_slip_sigma=1e-6)
    cv = EkfTracker(cam, MotionModel(track_gauge=GAUGE))
    err_online, e = _run(online, True, times, states, 10.0, seed=1)
    err_raw, _ = _run(raw, True, times, states, 10.0, seed=1)
    err_cv, _ = _run(cv, False, times, states, 10.0, seed=1)
    assert e.slip[0] == pytest.approx(TRUE_SLIP[0], abs=0.05)
    assert e.slip[1] == pytest.approx(TRUE_SLIP[1], abs=0.08)
    assert err_online < 0.5 * err_cv, (err_online, err_cv)
    assert err_online < 0.5 * err_raw, (err_online, err_raw)
    assert err_online < 3 * e.position_std


def test_stale_commands_fall_back_to_constant_velocity():
    cam = default_camera()
    tr = EkfTracker(cam, MotionModel(track_gauge=GAUGE, command_timeout_s=0.3))
    tr.reset(0.0, (0.0, 3.0, math.pi), np.diag([0.01, 0.01, 0.01]) ** 2, v=0.2)
    tr.update_control(0.0, 0.5, 0.5)
    tr.predict(0.2)
    assert tr.estimate().v == pytest.approx(0.5)      # driven by the fresh command
    tr.predict(2.0)
    e = tr.estimate()
    assert e.v == pytest.approx(0.5)                  # held at constant velocity after 0.3 s
    # commanded 0.3 s at 0.5 m/s, then constant velocity: 2.0 s at 0.5 m/s along -Y
    assert e.y == pytest.approx(3.0 - 1.0, abs=1e-9)
    assert (e.slip[0], e.slip[1]) == (pytest.approx(1.0), pytest.approx(1.0))


def test_late_command_is_refiltered():
    cam = default_camera()
    a = EkfTracker(cam)
    b = EkfTracker(cam)
    for tr in (a, b):
        tr.reset(0.0, (0.0, 3.0, math.pi), np.diag([0.01, 0.01, 0.01]) ** 2)
    a.update_control(0.1, 0.4, 0.4)
    a.predict(0.2)
    b.predict(0.2)
    b.update_control(0.1, 0.4, 0.4)                   # arrives 0.1 s late
    np.testing.assert_allclose(b.estimate().state5, a.estimate().state5, atol=1e-12)
    assert a.estimate().v == pytest.approx(0.4)
