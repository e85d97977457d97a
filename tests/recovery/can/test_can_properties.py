"""Property tests (hypothesis) of the ECU's frame decoder, the E2E receiver state machine
(CommandGuard) and the carrier's CommandLink. Simulated time throughout."""

from __future__ import annotations

import uuid

import can
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from hil.ecu import UgvEcu
from recovery.can import (
    LATCHED_FAULTS,
    TRACK_CMD,
    CommandGuard,
    CommandLink,
    E2EReceiver,
    Fault,
    GuardParams,
    Protocol,
    ProtocolError,
    TrackCmdFrame,
    TrackMode,
)
from recovery.can.bus import open_bus
from recovery.can.protocol import MESSAGE_NAMES

P = Protocol()
T = 0.02
SETTINGS = settings(max_examples=60, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow])


# ----------------------------------------------------------------------------- decoder
@SETTINGS
@given(st.sampled_from([P.frame_id(n) for n in MESSAGE_NAMES] + [0x000, 0x7FF, 0x123]),
       st.binary(min_size=0, max_size=8), st.booleans())
def test_the_decoder_accepts_only_in_range_frames_and_raises_only_protocol_errors(
        arb_id, data, extended):
    msg = can.Message(arbitration_id=arb_id, data=data, is_extended_id=extended)
    try:
        name, values = P.decode(msg)
    except ProtocolError:
        return
    spec = P.db.get_message_by_name(name)
    assert len(data) == spec.length and not extended
    for sig in spec.signals:
        assert sig.minimum - abs(sig.scale) <= values[sig.name] <= sig.maximum + abs(sig.scale)


@SETTINGS
@given(st.lists(st.tuples(st.sampled_from([0x100, 0x101, 0x102, 0x201]),
                          st.binary(min_size=0, max_size=8)), max_size=40))
def test_the_ecu_survives_any_frames_and_never_drives_on_garbage(frames):
    bus = open_bus("virtual", f"test-prop-{uuid.uuid4().hex[:8]}")
    try:
        ecu = UgvEcu(bus)
        t = 0.0
        for arb_id, data in frames:
            ecu.handle_frame(can.Message(arbitration_id=arb_id, data=data,
                                         is_extended_id=False), t)
            ecu.tick(t)
            t += 0.005
        # random bytes essentially never carry a valid CRC-8 *and* a heartbeat first
        assert ecu.mode is not TrackMode.DRIVE or ecu.receiver.accepted["CARRIER_HEARTBEAT"]
    finally:
        bus.shutdown()


def test_the_receiver_counts_every_frame_once() -> None:
    rx = E2EReceiver(P, [TRACK_CMD])
    good = [P.encode_track_cmd(0.1, 0.1, TrackMode.DRIVE, c % 16) for c in range(20)]
    bad = can.Message(arbitration_id=0x101, data=b"\x00" * 8, is_extended_id=False)
    for m in good:
        rx.receive(m)
        rx.receive(bad)
    assert rx.accepted[TRACK_CMD] == 20 and rx.rejected() == 20


# ----------------------------------------------------------------------------- guard
def _cmd(counter: int, left: float = 0.3, right: float = 0.3,
         mode: TrackMode = TrackMode.DRIVE) -> TrackCmdFrame:
    return TrackCmdFrame(left, right, mode, counter % 16)


@SETTINGS
@given(st.lists(st.sampled_from([("ok",), ("dup",), ("drop", "ok"), ("drop", "dup")]),
                min_size=20, max_size=100)
       .map(lambda runs: [ev for run in runs for ev in run]),   # never two losses in a row
       st.lists(st.floats(-0.6, 0.6), min_size=1, max_size=10))
def test_a_clean_stream_with_single_losses_and_duplicates_never_faults(events, speeds):
    g = CommandGuard(GuardParams())
    t, counter, applied = 0.0, 0, []
    for k, ev in enumerate(events):
        v = round(speeds[k % len(speeds)], 3)
        cmd = _cmd(counter, v, v)
        if ev != "drop":
            applied += g.frame(t, cmd).applied
            if ev == "dup":
                assert g.frame(t + 0.001, cmd).applied == ()
        g.tick(t + 0.01)
        counter += 1
        t += T
    assert g.faults == Fault.NONE
    assert len(applied) >= len([e for e in events if e != "drop"]) - 2


@SETTINGS
@given(st.integers(0, 15), st.floats(0.001, 0.019), st.integers(20, 60),
       st.floats(-0.6, 0.6), st.floats(-0.6, 0.6), st.integers(1, 20))
def test_a_second_sender_at_the_nominal_rate_never_gets_a_command_applied(
        offset, phase, n, left, right, start):
    """Any counter offset, any phase between the carrier's frames, any command."""
    left, right = round(left, 3), round(right, 3)
    assume((left, right) != (0.3, 0.3))
    g = CommandGuard(GuardParams())
    attacker = offset
    applied = []
    for k in range(n):
        t = k * T
        applied += g.frame(t, _cmd(k)).applied
        if k >= start:
            applied += g.frame(t + phase, _cmd(attacker + k, left, right)).applied
        g.tick(t + phase + 0.0001)
    assert all((c.left, c.right) == (0.3, 0.3) for c in applied)
    if n - start >= 3:    # latched by the attacker's third frame at the latest
        assert g.faults & (Fault.SECOND_SENDER | Fault.E2E | Fault.WATCHDOG)


@SETTINGS
@given(st.lists(st.tuples(st.sampled_from(["frame", "stop", "error", "tick", "gap", "rearm",
                                           "attack"]),
                          st.integers(0, 15)), min_size=5, max_size=120))
def test_nothing_is_applied_while_latched_and_rearm_needs_the_hold(events):
    params = GuardParams()
    g = CommandGuard(params)
    t, counter = 0.0, 0
    stop_since = None   # our own bookkeeping of the clean STOP hold
    last_frame = None
    for ev, arg in events:
        t += T
        latched_before = g.latched
        if ev in ("frame", "stop"):
            mode = TrackMode.DRIVE if ev == "frame" else TrackMode.STOP
            if last_frame is not None and t - last_frame > params.watchdog_s:
                stop_since = None
            v = g.frame(t, _cmd(counter, 0.2, 0.2, mode) if mode is TrackMode.DRIVE
                        else _cmd(counter, 0.0, 0.0, mode))
            counter += 1
            last_frame = t
            if v.rejection is None and mode is TrackMode.STOP:
                stop_since = t if stop_since is None else stop_since
            else:
                stop_since = None
            if latched_before:
                assert v.applied == ()
        elif ev == "attack":
            v = g.frame(t, _cmd(counter + arg, 0.6, -0.6))
            stop_since = None if v.rejection is not None or arg else stop_since
            if latched_before:
                assert v.applied == ()
        elif ev == "error":
            from recovery.can.protocol import Rejection
            g.error(t, Rejection.CRC, "prop")
            stop_since = None
        elif ev == "gap":
            t += 0.3
            g.tick(t)
            stop_since = None
        elif ev == "tick":
            g.tick(t)
        else:
            done, _ = g.rearm(t)
            if latched_before and done:
                assert g.latched == Fault.NONE
            if latched_before and (stop_since is None or t - stop_since < params.rearm_hold_s):
                assert not done
        assert not g.faults & ~LATCHED_FAULTS   # the guard only ever sets its own faults


@SETTINGS
@given(st.integers(5, 40), st.floats(0.11, 2.0))
def test_a_stale_burst_never_clears_the_watchdog(n_burst, outage):
    g = CommandGuard(GuardParams())
    for k in range(20):
        g.frame(k * T, _cmd(k))
        g.tick(k * T + 0.001)
    t = 19 * T + outage
    g.tick(t)
    assert g.faults & Fault.WATCHDOG
    for k in range(n_burst):   # everything the sender queued, at one instant
        assert g.frame(t, _cmd(20 + k, 0.0, 0.0, TrackMode.STOP)
                       if k % 3 == 0 else _cmd(20 + k)).applied == ()
    assert not g.rearm(t)[0] and g.faults & Fault.WATCHDOG


# ----------------------------------------------------------------------------- link
@SETTINGS
@given(st.lists(st.tuples(st.floats(0.001, 0.08),                   # service step, s
                          st.one_of(st.none(),                      # no set_command now
                                    st.tuples(st.floats(-0.6, 0.6),
                                              st.sampled_from([-1e6, -5.0, 0.0, 0.01, 5.0,
                                                               1e6])))),
                min_size=5, max_size=80))
def test_the_link_never_sends_drive_older_than_its_stale_age(steps):
    name = f"test-prop-link-{uuid.uuid4().hex[:8]}"
    bus, sniffer = open_bus("virtual", name), open_bus("virtual", name)
    try:
        link = CommandLink(bus, command_stale_s=0.2)
        t = 0.0
        last_set = None
        expected_counter = None
        for dt, command in steps:
            if command is not None:
                speed, stamp_offset = command
                link.set_command(speed, speed, stamp=t + stamp_offset)
                last_set = t
            t += dt
            link.service(t)
            while (m := sniffer.recv(0)) is not None:
                if m.arbitration_id != P.frame_id(TRACK_CMD):
                    continue
                cmd = P.track_command(P.decode(m)[1])
                if expected_counter is not None:
                    assert cmd.counter == expected_counter
                expected_counter = (cmd.counter + 1) % 16
                if cmd.mode is TrackMode.DRIVE:
                    # staleness is measured on the link's clock from the set_command call
                    assert last_set is not None and t - last_set <= 0.2 + 0.08 + 1e-9
        link.close()
    finally:
        bus.shutdown()
        sniffer.shutdown()


@SETTINGS
@given(st.integers(0, 15), st.sampled_from([1, 2]), st.integers(25, 45))
def test_a_run_of_lost_frames_within_the_watchdog_does_not_trip_it(start, lost, at):
    """Two frames lost in a row: the counter jumps, the next frame continues the jump, the
    stream re-synchronises and the command in force never gets older than the watchdog."""
    g = CommandGuard(GuardParams())
    k = 0
    for i in range(60):
        if at <= i < at + lost:
            k += 1
            continue
        g.frame(i * T, _cmd(start + k, 0.2 + 0.001 * i, 0.2))
        g.tick(i * T + 0.005)
        k += 1
    assert g.faults == Fault.NONE
    assert g.applied is not None and g.applied_time >= 58 * T - 1e-9
