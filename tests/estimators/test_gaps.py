"""Gaps and far stamps in the estimators core (issue 14, finding 1): prediction over any
interval costs a bounded number of steps, and a measurement after a long gap restarts the track
instead of being fused through an integrated gap."""

import math

import numpy as np
import pytest

from estimators import make_tracker
from estimators.motion import MAX_STEP_S, MAX_STEPS, CommandLog, MotionModel, TrackSpeeds
from tests.estimators.fixtures import default_camera, noisy_corners, straight_drive

KINDS = ["ekf", "smoother"]
P0 = np.diag([0.05, 0.05, 0.05]) ** 2


def _count_steps(monkeypatch, limit=10_000):
    calls, step = [0], MotionModel.step

    def counted(model, *args, **kwargs):
        calls[0] += 1
        if calls[0] > limit:
            raise AssertionError("propagate's cost grew with the gap")
        return step(model, *args, **kwargs)

    monkeypatch.setattr(MotionModel, "step", counted)
    return calls


def test_propagate_over_a_huge_gap_is_bounded_and_finite(monkeypatch):
    calls = _count_steps(monkeypatch)
    x = np.array([0.3, 4.0, 3.0, 0.4, 0.1, 1.0, 1.0])
    commands = CommandLog()
    commands.add(TrackSpeeds(0.5, 0.3, 0.35))
    xn, F, Q = MotionModel().propagate(x, 0.0, 1e6, commands)
    assert calls[0] <= 3 * (MAX_STEPS + 1)
    assert np.all(np.isfinite(xn)) and np.all(np.isfinite(F)) and np.all(np.isfinite(Q))
    assert Q[0, 0] > 1e6   # and it says it knows nothing


def test_short_intervals_are_stepped_as_before(monkeypatch):
    """Up to MAX_STEPS * MAX_STEP_S the steps are MAX_STEP_S long, as they always were."""
    seen = []
    step = MotionModel.step

    def spy(model, x, dt, cmd):
        seen.append(dt)
        return step(model, x, dt, cmd)

    monkeypatch.setattr(MotionModel, "step", spy)
    x = np.array([0.3, 4.0, 3.0, 0.4, 0.1, 1.0, 1.0])
    MotionModel().propagate(x, 0.0, 0.95 * MAX_STEPS * MAX_STEP_S, None)
    assert max(seen) == pytest.approx(MAX_STEP_S)


@pytest.mark.parametrize("kind", KINDS)
def test_a_measurement_after_a_long_gap_restarts_the_track(kind):
    times, states = straight_drive(n=40)
    rng = np.random.default_rng(2)
    tr = make_tracker(kind, default_camera(), max_gap_s=2.0)
    tr.reset(times[0], states[0, :3], P0, v=states[0, 3], omega=states[0, 4])
    for k in range(1, 20):
        tr.update_corners(times[k], *noisy_corners(tr.camera, states[k], rng), 2.2)
    tr.update_control(times[19], 0.3, 0.35)
    updates = tr.stats.updates
    # the UGV reappears 30 s later somewhere else
    later = states[39].copy()
    later[:2] += (0.5, -0.8)
    out = tr.update_corners(times[19] + 30.0, *noisy_corners(tr.camera, later, rng), 2.2)
    assert out.accepted and out.reason == "restarted"
    e = tr.estimate()
    assert tr.stats.restarts == 1 and tr.stats.updates == updates + 1
    assert math.hypot(e.x - later[0], e.y - later[1]) < 0.1
    assert e.t == pytest.approx(times[19] + 30.0)
    # a measurement shortly after is an ordinary update
    out = tr.update_corners(times[19] + 30.1, *noisy_corners(tr.camera, later, rng), 2.2)
    assert out.reason == "ok" and tr.stats.restarts == 1


@pytest.mark.parametrize("kind", KINDS)
def test_reset_at_a_time_is_not_a_gap(kind):
    times, states = straight_drive(n=5)
    tr = make_tracker(kind, default_camera(), max_gap_s=2.0)
    tr.reset(100.0, states[0, :3], P0)
    out = tr.update_corners(100.1, *noisy_corners(tr.camera, states[0], np.random.default_rng(0)),
                            2.2)
    assert out.reason == "ok"


def test_max_gap_must_exceed_the_measurement_age():
    with pytest.raises(ValueError, match="max_gap_s"):
        make_tracker("ekf", default_camera(), max_measurement_age_s=0.3, max_gap_s=0.2)
