"""recovery.loop.clock: frame stamps are counted drops, the control clock raises."""

import math

import pytest

from recovery.loop.clock import STAMP_DROPS, TOO_OLD, FrameClock


def test_bad_stamps_are_named():
    clock = FrameClock(max_future_s=0.5, max_dropped_frames=3)
    assert clock.stamp_fault("soon", None) == "stamp not a number"
    assert clock.stamp_fault(math.nan, None) == "stamp not finite"
    clock.accept(1.0)
    assert clock.stamp_fault(1.0, None) == "stamp not increasing"
    clock.tick(1.0)
    assert clock.stamp_fault(1.6, clock.now) == "stamp in the future"
    assert clock.stamp_fault(1.5, clock.now) is None
    assert clock.stamp_fault(9.0, None) is None          # no control clock to compare with
    assert set(STAMP_DROPS) == {"stamp not a number", "stamp not finite",
                                "stamp not increasing", "stamp in the future"}


def test_a_run_of_drops_is_a_fault_until_a_frame_is_accepted():
    clock = FrameClock(max_future_s=0.5, max_dropped_frames=2)
    clock.drop("stamp not finite")
    assert clock.fault is None
    clock.drop(TOO_OLD)
    assert clock.fault == "2 camera frames in a row dropped (too old)"
    assert clock.dropped_frames == {"stamp not finite": 1, "too old": 1}
    clock.accept(0.1)
    assert clock.fault is None and clock.dropped_frames["too old"] == 1


def test_the_control_clock_must_be_finite_and_monotonic():
    clock = FrameClock(max_future_s=0.5, max_dropped_frames=2)
    assert clock.tick(2) == 2.0
    with pytest.raises(ValueError, match="finite"):
        clock.tick(math.inf)
    with pytest.raises(ValueError, match="monotonic"):
        clock.tick(1.0)
    with pytest.raises(ValueError, match="time in seconds"):
        clock.tick(None)


def test_without_a_clock_the_frame_stamp_is_the_step_time():
    clock = FrameClock(max_future_s=0.5, max_dropped_frames=2)
    clock.tick(3.0)
    assert clock.step_time(3.5, "corners") == 3.5
    assert clock.step_time(2.0, "corners") == 3.0             # never back
    assert clock.step_time(99.0, "stamp not increasing") == 3.0  # a dropped stamp does not move it


@pytest.mark.parametrize("kw", [{"max_future_s": 0.0, "max_dropped_frames": 1},
                                {"max_future_s": math.inf, "max_dropped_frames": 1},
                                {"max_future_s": 0.5, "max_dropped_frames": 0}])
def test_bad_settings_are_refused(kw):
    with pytest.raises(ValueError):
        FrameClock(**kw)
