"""Issue 14, the CAN half: each finding reproduced as it was found, and the behaviour since.

* finding 2: a second sender with its own valid counter must never win, and errors that are not
  "in a row" (every other frame bad) must still fault;
* finding 3: WATCHDOG / E2E / RANGE / SECOND_SENDER latch; a burst of stale frames queued during
  an outage must not clear them; only the documented re-arm (STOP held, then CARRIER_REARM) does;
* finding 4: a caller stamp far in the future must not keep DRIVE alive; ``set_command`` after
  ``close()`` raises;
* finding 10: a send the transport drops (an exception, or python-can-remote's silent drop after
  its websocket closed) turns the link to ERROR at once, with the reason.

All on simulated time (manual link, stepped ECU); nothing depends on the machine's speed.
"""

from __future__ import annotations

import uuid

import can
import pytest

from hil.ecu import EcuParams, UgvEcu
from recovery.can import (
    TRACK_CMD,
    CommandLink,
    Fault,
    LinkState,
    Protocol,
    Rejection,
    TrackMode,
)
from recovery.can.bus import open_bus
from tests.recovery.can.test_can_link import FlakyBus

P = Protocol()
DT = 0.005
ATTACK = (0.6, -0.6)


class Rig:
    """Manual CommandLink + stepped ECU on one virtual channel; optional extra nodes."""

    def __init__(self, params: EcuParams | None = None) -> None:
        self.name = f"test-safety-{uuid.uuid4().hex[:8]}"
        self.buses: list[can.BusABC] = []
        self.carrier = self.bus()
        self.link = CommandLink(self.carrier)
        self.targets: list[tuple[float, float]] = []
        self.ecu = UgvEcu(self.bus(), params=params)
        self.t = 0.0

    def bus(self) -> can.BusABC:
        self.buses.append(open_bus("virtual", self.name))
        return self.buses[-1]

    def step(self, cmd=(0.3, 0.3), mode=TrackMode.DRIVE, link: bool = True, hook=None) -> None:
        if link:
            if cmd is not None:
                self.link.set_command(*cmd, mode=mode, stamp=self.t)
            self.link.service(self.t)
        if hook is not None:
            hook(self.t)
        self.ecu.step(self.t)
        self.targets.append(self.ecu.stats().target)
        self.t += DT

    def run(self, duration: float, **kw) -> None:
        end = self.t + duration
        while self.t < end - 1e-9:
            self.step(**kw)

    def close(self) -> None:
        for b in self.buses:
            b.shutdown()


@pytest.fixture
def rig():
    rigs: list[Rig] = []

    def make(**kw) -> Rig:
        rigs.append(Rig(**kw))
        return rigs[-1]

    yield make
    for r in rigs:
        r.close()


# ----------------------------------------------------------------------------- finding 2
@pytest.mark.parametrize("offset", [0, 1, 2, 5, 12])
def test_a_second_sender_never_wins_and_latches(rig, offset) -> None:
    """A second node sends TRACK_CMD (0.6, -0.6) once per period with its own valid counter and
    CRC, between the carrier's frames. Before: applied in 49 of 50 periods, no fault."""
    r = rig()
    r.run(0.5)
    attacker = r.bus()
    counter = [(r.ecu.stats().command.counter + offset) % 16]
    r.targets.clear()

    def inject(t: float) -> None:
        if round(t / DT) % 4 == 2:   # halfway between two carrier frames (every 20 ms)
            attacker.send(P.encode_track_cmd(*ATTACK, TrackMode.DRIVE, counter[0]))
            counter[0] = (counter[0] + 1) % 16

    r.run(1.0, hook=inject)
    assert all(tgt != ATTACK and tgt[1] >= 0.0 for tgt in r.targets)
    assert r.ecu.fault_flags & Fault.SECOND_SENDER or r.ecu.fault_flags & Fault.E2E
    assert r.ecu.mode is TrackMode.STOP and r.ecu.setpoints[1] >= 0.0
    h = r.link.health(r.t)
    assert h.ugv_status.stopped_by_fault and h.ugv_latched
    assert any("latched" in reason for reason in h.reasons)


def test_errors_that_are_not_in_a_row_still_fault(rig) -> None:
    """Every other TRACK_CMD has a bad CRC: never 3 in a row, so before it never faulted."""
    r = rig()
    r.run(0.5)
    spy = r.bus()
    counter = [r.ecu.stats().command.counter]

    def corrupt_every_other(t: float) -> None:
        while spy.recv(0) is not None:
            pass
        if round(t / DT) % 8 == 6:
            counter[0] = (counter[0] + 1) % 16
            bad = P.encode_track_cmd(0.3, 0.3, TrackMode.DRIVE, counter[0])
            data = bytearray(bad.data)
            data[0] ^= 0x5A
            bad.data = data
            spy.send(bad)

    r.run(1.0, hook=corrupt_every_other)
    assert r.ecu.rejected(Rejection.CRC) >= 10
    assert r.ecu.fault_flags & Fault.E2E and r.ecu.mode is TrackMode.STOP


# ----------------------------------------------------------------------------- finding 3
def test_a_stale_burst_after_an_outage_does_not_clear_the_watchdog(rig) -> None:
    """12 frames queued during an outage arrive in one burst, nothing live sends after.
    Before: the watchdog cleared at once and the ECU drove toward 0.6 m/s."""
    r = rig()
    r.run(0.5)
    queued: list[can.Message] = []
    sniffer = r.bus()
    ecu_bus = r.ecu.bus
    end = r.t + 0.3
    while r.t < end:           # the ECU hears nothing; the link's frames pile up
        r.link.set_command(0.6, 0.6, stamp=r.t)
        r.link.service(r.t)
        queued.extend(iter(lambda: sniffer.recv(0), None))
        while ecu_bus.recv(0) is not None:
            pass
        r.ecu.tick(r.t)
        r.t += DT
    assert r.ecu.fault_flags & Fault.WATCHDOG
    cmds = [m for m in queued if m.arbitration_id == P.frame_id(TRACK_CMD)]
    assert len(cmds) >= 12
    for m in queued:           # the burst
        r.ecu.handle_frame(m, r.t)
    r.targets.clear()
    r.run(0.3, link=False)     # nothing live
    assert all(tgt == (0.0, 0.0) for tgt in r.targets)
    assert r.ecu.fault_flags & Fault.WATCHDOG and r.ecu.mode is TrackMode.STOP


def test_latched_faults_need_the_rearm(rig) -> None:
    r = rig()
    r.run(0.5)
    r.run(0.3, link=False)                 # the link is cut: watchdog
    assert r.ecu.fault_flags & Fault.WATCHDOG
    r.targets.clear()
    r.run(1.0)                             # the link is back, live and clean: still latched
    assert r.ecu.fault_flags & Fault.WATCHDOG and r.ecu.mode is TrackMode.STOP
    assert all(tgt == (0.0, 0.0) for tgt in r.targets)
    h = r.link.health(r.t)
    assert h.ugv_status.rearm_required and h.ugv_latched & Fault.WATCHDOG
    assert h.sent_mode is TrackMode.STOP   # the link holds while the UGV is latched
    r.link.request_rearm()
    r.run(0.3)
    assert r.ecu.fault_flags == Fault.NONE and r.ecu.mode is TrackMode.DRIVE
    assert r.link.health(r.t).state is LinkState.OK


def test_rearm_is_refused_unless_stop_was_held(rig) -> None:
    r = rig()
    r.run(0.5)
    r.run(0.3, link=False)
    r.run(0.05, cmd=(0.0, 0.0), mode=TrackMode.STOP)     # STOP, but only for 50 ms
    r.ecu.handle_frame(P.encode_rearm(3), r.t)
    r.run(0.01, cmd=(0.0, 0.0), mode=TrackMode.STOP)
    assert r.ecu.fault_flags & Fault.WATCHDOG
    assert r.ecu.rejected(Rejection.REARM, name="CARRIER_REARM") == 1
    r.run(0.6, cmd=(0.0, 0.0), mode=TrackMode.STOP)      # held long enough now
    r.ecu.handle_frame(P.encode_rearm(4), r.t)
    r.run(0.01, cmd=(0.0, 0.0), mode=TrackMode.STOP)
    assert r.ecu.fault_flags == Fault.NONE


def test_recovery_is_measured_in_time_not_frames() -> None:
    """A re-arm right after a burst of STOP frames (many frames, no elapsed time) is refused."""
    from hil.ecu_faults import FaultInjector  # noqa: F401  (the ECU's own module loads)
    name = f"test-safety-{uuid.uuid4().hex[:8]}"
    bus = open_bus("virtual", name)
    try:
        ecu = UgvEcu(bus, params=EcuParams(require_heartbeat=False))
        t = 0.0
        for c in range(10):
            ecu.handle_frame(P.encode_track_cmd(0.3, 0.3, TrackMode.DRIVE, c), t)
            ecu.tick(t)
            t += 0.02
        t += 0.3
        ecu.tick(t)
        assert ecu.fault_flags & Fault.WATCHDOG
        for c in range(40):                    # 40 STOP frames, all at the same instant
            ecu.handle_frame(P.encode_track_cmd(0, 0, TrackMode.STOP, c % 16), t)
        ecu.handle_frame(P.encode_rearm(1), t)
        ecu.tick(t)
        assert ecu.fault_flags & Fault.WATCHDOG
    finally:
        bus.shutdown()


# ----------------------------------------------------------------------------- finding 4
def test_a_future_stamp_does_not_keep_drive_alive(rig) -> None:
    r = rig()
    r.link.set_command(0.4, 0.4, stamp=1e6)   # the control loop dies after this
    sniffer = r.bus()
    t = 0.0
    while t < 1.0:
        r.link.service(t)
        t += 0.01
    frames = [m for m in iter(lambda: sniffer.recv(0), None)
              if m.arbitration_id == P.frame_id(TRACK_CMD)]
    modes = [P.track_command(P.decode(m)[1]).mode for m in frames]
    assert modes[-30:] == [TrackMode.STOP] * 30
    assert r.link.health(t).command_stale


def test_a_future_stamp_in_thread_mode_is_clamped_to_the_link_clock(rig) -> None:
    import time

    r = rig()
    link = CommandLink(r.bus()).start()
    try:
        link.set_command(0.4, 0.4, stamp=time.monotonic() + 1000.0)
        deadline = time.monotonic() + 10.0      # stale after 0.2 s; generous for slow hosts
        while time.monotonic() < deadline and link.health().sent_mode is not TrackMode.STOP:
            time.sleep(0.01)
        assert link.health().sent_mode is TrackMode.STOP and link.health().command_stale
    finally:
        link.close()


def test_set_command_after_close_raises(rig) -> None:
    r = rig()
    r.link.close()
    with pytest.raises(RuntimeError, match="closed"):
        r.link.set_command(0.2, 0.2)


# ----------------------------------------------------------------------------- finding 10
def test_one_dropped_send_is_an_error_at_once(rig) -> None:
    name = f"test-safety-{uuid.uuid4().hex[:8]}"
    flaky = FlakyBus(name)
    try:
        link = CommandLink(flaky)
        link.service(0.0)
        flaky.fail_send = True
        link.service(0.02)
        h = link.health(0.02)
        assert h.state is LinkState.ERROR and "injected send failure" in " ".join(h.reasons)
        flaky.fail_send = False
        link.service(0.04)
        link.service(0.06)
        assert link.health(0.06).state is not LinkState.ERROR
    finally:
        flaky.shutdown()


def test_remote_websocket_closed_is_an_error_at_once() -> None:
    from hil.bus import serve_remote

    bridge = serve_remote("virtual", f"test-safety-{uuid.uuid4().hex[:8]}")
    carrier = open_bus("remote", bridge.url)
    try:
        link = CommandLink(carrier)
        link.service(0.0)
        assert link.health(0.0).state is not LinkState.ERROR
        carrier.remote_protocol.close()      # the websocket closes: sends vanish silently
        link.service(0.02)
        h = link.health(0.02)
        assert h.state is LinkState.ERROR and "websocket" in " ".join(h.reasons)
    finally:
        try:
            carrier.shutdown()
        except Exception:
            pass
        bridge.close()


def test_a_speed_limit_above_the_dbc_range_is_refused(rig) -> None:
    r = rig()
    with pytest.raises(ValueError, match="speed_max"):
        CommandLink(r.bus(), speed_max=5.0)
