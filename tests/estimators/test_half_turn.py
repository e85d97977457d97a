"""Half a turn by motion (estimators.base): a track whose heading is 180 deg off sees the UGV
drive against its track speeds; its forward slip factor goes negative and the track turns round.
A track with the right heading never turns, whether the UGV drives forwards, reverses, is stuck
or is pushed backwards for a while."""

import math

import numpy as np
import pytest

from estimators import MotionModel, make_tracker
from estimators.angles import wrap_angle
from estimators.motion import IAV, CommandLog, TrackSpeeds
from tests.estimators.fixtures import default_camera, noisy_corners

GAUGE = 0.4
TRUE_SLIP = (0.9, 0.8)
#: corner i of a UGV read half a turn round is labelled HALF_TURN[i] (k1..k4 as k3, k4, k1, k2)
HALF_TURN = np.array([2, 3, 0, 1])


def _forward(t: float) -> tuple[float, float]:
    """Track speeds (m/s): forward at ~0.3 m/s with a slow weave."""
    vc, wc = 0.3, 0.3 * math.sin(0.4 * t)
    return vc - wc * GAUGE / 2, vc + wc * GAUGE / 2


def _reverse_then_forward(t: float) -> tuple[float, float]:
    """Backwards at 0.25 m/s for 4 s, then forwards."""
    vc = -0.25 if t < 4.0 else 0.25
    wc = 0.2 * math.sin(0.5 * t)
    return vc - wc * GAUGE / 2, vc + wc * GAUGE / 2


def _truth(commands, duration: float, slip=TRUE_SLIP, rate: float = 50.0,
           pushed: tuple[float, float] = (0.0, 0.0)):
    """Times (N,) and 7-states of the UGV driven by ``commands`` from (0.3 m, 5.0 m), facing the
    camera; from ``pushed[0]`` to ``pushed[1]`` s it moves backwards at its commanded speed."""
    model = MotionModel(track_gauge=GAUGE)
    log = CommandLog()
    times = np.arange(int(duration * rate) + 1) / rate
    for t in times:
        log.add(TrackSpeeds(float(t), *commands(float(t))))
    x = np.array([0.3, 5.0, math.pi - 0.1, 0.0, 0.0, *slip])
    states = [x]
    for k in range(1, len(times)):
        x = states[-1].copy()
        x[IAV] = -1.0 if pushed[0] <= times[k - 1] < pushed[1] else slip[0]
        states.append(model.propagate(x, float(times[k - 1]), float(times[k]), log)[0])
    return times, np.array(states)


def _drive(kind: str, commands, duration: float, start_turned: bool, read_turned: bool,
           slip=TRUE_SLIP, seed: int = 3, pushed: tuple[float, float] = (0.0, 0.0), **kwargs):
    """Run a tracker over the drive at ~20 Hz; the corners read half a turn round while
    ``read_turned`` and the track has not turned (a caller that relabels against the track, as
    recovery.loop.corners does, reads them right after). Returns (tracker, times of the half
    turns, the truth's last state)."""
    times, states = _truth(commands, duration, slip, pushed=pushed)
    tracker = make_tracker(kind, default_camera(), motion=MotionModel(track_gauge=GAUGE),
                           **kwargs)
    yaw0 = states[0, 2] + (math.pi if start_turned else 0.0)
    tracker.reset(0.0, (states[0, 0], states[0, 1], yaw0), np.diag([0.05, 0.05, 0.05]) ** 2)
    rng = np.random.default_rng(seed)
    turns = []
    for k in range(1, len(times)):
        t = float(times[k])
        tracker.update_control(float(times[k - 1]), *commands(float(times[k - 1])))
        if k % 5 == 0 or k % 5 == 3:
            px, vis = noisy_corners(tracker.camera, states[k], rng, sigma=1.5)
            if read_turned and not turns:
                px, vis = px[HALF_TURN], vis[HALF_TURN]
            out = tracker.update_corners(t, px, vis, 1.5)
            if out.turned_by_motion:
                turns.append(t)
    tracker.predict(float(times[-1]))
    return tracker, turns, states[-1]


@pytest.mark.parametrize("kind", ["ekf", "smoother"])
def test_a_track_half_a_turn_off_turns_round_once_the_ugv_drives(kind):
    tracker, turns, truth = _drive(kind, _forward, 12.0, start_turned=True, read_turned=True)
    assert len(turns) == 1 and turns[0] < 6.0, turns
    assert tracker.stats.turned_by_motion == 1 and tracker.stats.restarts == 0
    e = tracker.estimate()
    assert abs(wrap_angle(e.yaw - truth[2])) < math.radians(5.0), math.degrees(e.yaw - truth[2])
    assert math.hypot(e.x - truth[0], e.y - truth[1]) < 0.1
    assert e.slip[0] == pytest.approx(TRUE_SLIP[0], abs=0.05)   # restarted from the prior
    assert e.v > 0


@pytest.mark.parametrize("kind", ["ekf", "smoother"])
@pytest.mark.parametrize("commands, slip, pushed", [
    (_forward, TRUE_SLIP, (0.0, 0.0)), (_reverse_then_forward, TRUE_SLIP, (0.0, 0.0)),
    (_forward, (0.0, 0.0), (0.0, 0.0)),                        # stuck: no motion
    (_forward, TRUE_SLIP, (5.0, 8.0))],                        # pushed back for 3 s
    ids=["forward", "reverse-then-forward", "stuck", "pushed-back"])
def test_a_track_with_the_right_heading_never_turns(kind, commands, slip, pushed):
    tracker, turns, truth = _drive(kind, commands, 12.0, start_turned=False, read_turned=False,
                                   slip=slip, pushed=pushed)
    assert turns == [] and tracker.stats.turned_by_motion == 0
    e = tracker.estimate()
    assert abs(wrap_angle(e.yaw - truth[2])) < math.radians(5.0)


def test_without_the_rule_the_track_keeps_the_wrong_heading_and_a_negative_slip():
    tracker, turns, truth = _drive("ekf", _forward, 12.0, start_turned=True, read_turned=True,
                                   half_turn_slip=None)
    e = tracker.estimate()
    assert turns == [] and e.slip[0] < -0.5
    assert abs(wrap_angle(e.yaw - truth[2] - math.pi)) < math.radians(10.0)


@pytest.mark.parametrize("bad", [0.0, 0.3, math.nan, -math.inf, True, "-0.5"])
def test_half_turn_slip_must_be_a_negative_number_or_none(bad):
    with pytest.raises(ValueError, match="half_turn_slip"):
        make_tracker("ekf", default_camera(), half_turn_slip=bad)
