"""The recovery state machine on scripted inputs."""

from dataclasses import replace

import pytest

from recovery.config import load_config
from recovery.supervisor import State, Supervisor, SupervisorInput


@pytest.fixture
def sup() -> Supervisor:
    return Supervisor(load_config().supervisor)


def tick(t, **kw):
    base = dict(calibrated=True, detected=True, position_std=0.02)
    base.update(kw)
    return SupervisorInput(t=t, **base)


def drive_to_approach(sup, t0=0.0, dt=0.1):
    t = t0
    sup.update(tick(t))
    for _ in range(sup.config.acquire_frames + 1):
        t += dt
        sup.update(tick(t))
    assert sup.state is State.APPROACH
    return t


def test_nominal_recovery(sup):
    assert sup.update(tick(0.0, calibrated=False, detected=False)) is State.CALIBRATE
    assert sup.update(tick(0.1, detected=False)) is State.WAIT
    t = drive_to_approach(sup, 0.2)
    assert sup.update(tick(t + 0.1, at_staging=True)) is State.ENTER
    assert sup.update(tick(t + 0.2)) is State.ENTER
    assert sup.update(tick(t + 0.3, docked=True)) is State.DOCKED
    assert sup.update(tick(t + 0.4, detected=False)) is State.DOCKED  # terminal
    assert [tr.target for tr in sup.transitions] == [
        State.WAIT, State.ACQUIRE, State.APPROACH, State.ENTER, State.DOCKED]
    assert all(tr.reason for tr in sup.transitions)


def run_acquire(sup, pattern, dt=0.1):
    """Ticks 1..n with ``detected`` from ``pattern`` after the first detection (t = 0):
    the tick at which APPROACH began (None: never)."""
    sup.reset(calibrated=True)
    assert sup.update(tick(0.0)) is State.ACQUIRE
    for i, seen in enumerate(pattern, start=1):
        if sup.update(tick(dt * i, detected=bool(seen))) is State.APPROACH:
            return i
    return None


def test_acquire_confirms_m_detections_of_the_last_n_frames(sup):
    assert (sup.config.acquire_frames, sup.acquire_window) == (5, 8)   # the shipped 5 of 8
    assert run_acquire(sup, [1, 1, 1, 1]) == 4
    # a detector that misses a far UGV now and then still confirms it
    assert run_acquire(sup, [0, 1, 0, 1, 1, 0, 1]) == 7
    assert "5 of the last 8 ticks" in sup.transitions[-1].reason
    # scattered detections (1 in 3) never do, however long they go on
    assert run_acquire(sup, [0, 0, 1] * 30) is None
    assert sup.state is State.ACQUIRE


def test_acquire_counts_only_the_window(sup):
    # 4 detections (ticks 0-3), 4 misses, then detections: by tick 12 only 8-12 are in it
    assert run_acquire(sup, [1, 1, 1, 0, 0, 0, 0, 1, 1, 1, 1, 1]) == 12


def test_no_misses_allowed_asks_for_them_in_a_row():
    sup = Supervisor(replace(load_config().supervisor, acquire_max_misses=0))
    assert sup.acquire_window == 5
    assert run_acquire(sup, [1, 1, 1, 0, 1, 1, 1]) is None    # a miss restarts the count
    assert run_acquire(sup, [1, 1, 1, 0, 1, 1, 1, 1, 1]) == 9


def test_a_broken_off_acquisition_starts_again_from_nothing(sup):
    sup.reset(calibrated=True)
    for i in range(4):                                 # 4 of the 5 detections ...
        assert sup.update(tick(0.1 * i)) is State.ACQUIRE
    assert sup.update(tick(0.4, link_ok=False)) is State.WAIT   # ... then broken off
    for i in range(3):
        assert sup.update(tick(0.5 + 0.1 * i, detected=False)) is State.WAIT
    for i in range(4):                                 # 5 fresh ones needed, not 1
        assert sup.update(tick(0.8 + 0.1 * i)) is State.ACQUIRE
    assert sup.update(tick(1.2)) is State.APPROACH


def test_detections_while_calibrating_do_not_count():
    sup = Supervisor(load_config().supervisor)
    for i in range(5):
        assert sup.update(tick(0.1 * i, calibrated=False)) is State.CALIBRATE
    assert sup.update(tick(0.5, detected=False)) is State.WAIT
    for i in range(4):
        assert sup.update(tick(0.6 + 0.1 * i)) is State.ACQUIRE
    assert sup.update(tick(1.0)) is State.APPROACH


@pytest.mark.parametrize("count", [-1, 9])
def test_a_callers_count_outside_the_window_is_refused(sup, count):
    sup.reset(calibrated=True)
    with pytest.raises(ValueError,
                       match=r"recent_detections must lie in \[0, acquire_window = 8\]"):
        sup.update(tick(0.0, recent_detections=count))


def test_acquire_takes_the_callers_frame_count(sup):
    sup.reset(calibrated=True)
    sup.update(tick(0.0, recent_detections=1))
    assert sup.update(tick(0.1, recent_detections=4)) is State.ACQUIRE
    assert sup.update(tick(0.2, detected=False, recent_detections=5)) is State.APPROACH


def test_a_clock_going_back_starts_the_count_over(sup):
    sup.reset(calibrated=True)
    for i in range(4):
        sup.update(tick(0.1 * i))
    assert sup.update(tick(0.05)) is State.WAIT        # back: no detection, the count restarts
    for i in range(4):
        assert sup.update(tick(0.4 + 0.1 * i)) is State.ACQUIRE
    assert sup.update(tick(0.8)) is State.APPROACH     # 5 detections after the clock came back


def test_track_loss_holds_then_resumes(sup):
    sup.reset(calibrated=True)
    t = drive_to_approach(sup)
    lost = sup.config.lost_timeout_s
    assert sup.update(tick(t + lost * 0.5, detected=False)) is State.APPROACH
    assert sup.update(tick(t + lost * 1.1, detected=False)) is State.HOLD
    assert "track lost" in sup.transitions[-1].reason
    assert sup.update(tick(t + lost * 2.0, detected=False)) is State.HOLD
    assert sup.update(tick(t + lost * 2.1)) is State.APPROACH
    assert not State.HOLD.moving and State.APPROACH.moving


@pytest.mark.parametrize("fault, reason", [
    (dict(link_ok=False), "CAN link"),
    (dict(ugv_fault=True), "UGV reports"),
    (dict(position_std=1.0), "position std"),
])
def test_faults_hold(sup, fault, reason):
    sup.reset(calibrated=True)
    t = drive_to_approach(sup)
    sup.update(tick(t + 0.1, at_staging=True))
    assert sup.state is State.ENTER
    assert sup.update(tick(t + 0.2, **fault)) is State.HOLD
    assert reason in sup.transitions[-1].reason
    assert sup.update(tick(t + 0.3, **fault)) is State.HOLD
    assert sup.update(tick(t + 0.4)) is State.ENTER  # back where it was


def test_failed_entries_retry_then_abort(sup):
    sup.reset(calibrated=True)
    t = drive_to_approach(sup)
    sup.update(tick(t + 0.1, at_staging=True))
    for attempt in range(1, sup.config.max_retries + 1):
        t += 1.0
        assert sup.update(tick(t, entry_fault=True)) is State.RETRY
        assert sup.retries == attempt
        assert sup.update(tick(t + 0.1)) is State.RETRY
        assert sup.update(tick(t + 0.2, at_staging=True)) is State.ENTER
    assert sup.update(tick(t + 1.0, entry_fault=True)) is State.ABORT
    assert sup.update(tick(t + 1.1, at_staging=True)) is State.ABORT
    assert not State.ABORT.moving


def test_loss_during_acquire_returns_to_wait(sup):
    sup.reset(calibrated=True)
    sup.update(tick(0.0))
    assert sup.state is State.ACQUIRE
    assert sup.update(tick(0.1, link_ok=False)) is State.WAIT


def test_input_is_immutable():
    u = tick(0.0)
    with pytest.raises(AttributeError):
        u.t = 1.0  # type: ignore[misc]
    assert replace(u, t=1.0).t == 1.0


def test_guidance_failure_holds(sup):
    sup.reset(calibrated=True)
    t = drive_to_approach(sup)
    assert sup.update(tick(t + 0.1, guidance_ok=False)) is State.HOLD
    assert "guidance stopped" in sup.transitions[-1].reason
    assert sup.update(tick(t + 0.2)) is State.APPROACH
