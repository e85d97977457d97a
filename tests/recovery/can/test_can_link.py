"""CommandLink on the virtual bus: rates, staleness, STOP on close, health, bus errors, reopen."""

from __future__ import annotations

import time
import uuid

import can
import pytest

from hil.ecu import EcuParams, UgvEcu
from recovery.can import (
    CARRIER_HEARTBEAT,
    TRACK_CMD,
    CommandLink,
    Fault,
    LinkState,
    Protocol,
    TrackMode,
)
from recovery.can.bus import open_bus
from recovery.config import load_config

P = Protocol()


class FlakyBus(can.BusABC):
    """A virtual bus whose send (and optionally recv) can be made to fail."""

    def __init__(self, channel: str) -> None:
        self.inner = can.Bus(channel=channel, interface="virtual")
        self.fail_send = False
        self.fail_recv = False
        super().__init__(channel=channel)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if self.fail_send:
            raise can.CanOperationError("injected send failure")
        self.inner.send(msg, timeout)

    def _recv_internal(self, timeout: float | None):
        if self.fail_recv:
            raise can.CanOperationError("injected receive failure")
        return self.inner.recv(timeout), False

    def shutdown(self) -> None:
        self.inner.shutdown()
        super().shutdown()


def _channel() -> str:
    return f"test-link-{uuid.uuid4().hex[:8]}"


def _drain(bus: can.BusABC) -> list[can.Message]:
    out = []
    while (m := bus.recv(0)) is not None:
        out.append(m)
    return out


def _modes(frames: list[can.Message]) -> list[TrackMode]:
    return [P.track_command(P.decode(m)[1]).mode for m in frames
            if m.arbitration_id == P.frame_id(TRACK_CMD)]


@pytest.fixture
def chan():
    name = _channel()
    buses: list[can.BusABC] = []

    def make() -> can.BusABC:
        b = open_bus("virtual", name)
        buses.append(b)
        return b

    yield make
    for b in buses:
        b.shutdown()


def test_fixed_rates_whatever_the_service_rate(chan) -> None:
    link, sniffer = CommandLink(chan()), chan()
    t = 0.0
    while t < 1.0 - 1e-9:  # serviced at 1 kHz
        link.set_command(0.2, 0.2, stamp=t)
        link.service(t)
        t += 0.001
    frames = _drain(sniffer)
    cmds = [m for m in frames if m.arbitration_id == P.frame_id(TRACK_CMD)]
    hbs = [m for m in frames if m.arbitration_id == P.frame_id(CARRIER_HEARTBEAT)]
    assert len(cmds) == 50 and len(hbs) == 10
    counters = [P.decode(m)[1]["Counter"] for m in cmds]
    assert counters[:17] == [i % 16 for i in range(17)]


def test_slow_service_still_sends_at_most_one_frame_per_slot(chan) -> None:
    link, sniffer = CommandLink(chan()), chan()
    for k in range(10):  # serviced at 10 Hz: one TRACK_CMD per call, no bursts
        link.service(k * 0.1)
    cmds = [m for m in _drain(sniffer) if m.arbitration_id == P.frame_id(TRACK_CMD)]
    assert len(cmds) == 10


def test_stale_command_is_replaced_by_stop(chan) -> None:
    link, sniffer = CommandLink(chan(), command_stale_s=0.2), chan()
    link.set_command(0.4, 0.4, stamp=0.0)
    t = 0.0
    while t < 0.5:
        link.service(t)
        t += 0.01
    modes = _modes(_drain(sniffer))
    assert modes[:10] == [TrackMode.DRIVE] * 10       # 0.00 .. 0.18 s
    assert set(modes[11:]) == {TrackMode.STOP}        # after 0.2 s
    h = link.health(t)
    assert h.command_stale and link.stale_stops == 1 and h.state is LinkState.DEGRADED
    link.set_command(0.4, 0.4, stamp=t)
    link.service(t + 0.02)
    assert _modes(_drain(sniffer)) == [TrackMode.DRIVE]
    assert not link.health(t + 0.02).command_stale


def test_set_command_refuses_bad_input(chan) -> None:
    link = CommandLink.from_config(chan(), load_config().can, load_config().limits)
    with pytest.raises(ValueError, match="speed_max"):
        link.set_command(0.61, 0.0, stamp=0.0)
    with pytest.raises(ValueError, match="finite"):
        link.set_command(float("nan"), 0.0, stamp=0.0)
    with pytest.raises(ValueError, match="command_rate_hz"):
        CommandLink(chan(), command_rate_hz=0.0)


def test_close_sends_stop_before_shutting_down(chan) -> None:
    link, sniffer = CommandLink(chan(), stop_frames_on_close=3), chan()
    link.set_command(0.5, 0.5, stamp=0.0)
    link.service(0.0)
    _drain(sniffer)
    link.close()
    assert _modes(_drain(sniffer)) == [TrackMode.STOP] * 3
    assert link.health().state is LinkState.CLOSED
    link.service(1.0)  # a closed link sends nothing
    assert _drain(sniffer) == []
    with pytest.raises(RuntimeError, match="closed"):
        link.start()


def _run(link: CommandLink, ecu: UgvEcu, t0: float, t1: float, cmd=(0.4, 0.4),
         dt: float = 0.005) -> float:
    t = t0
    while t < t1 - 1e-9:
        if cmd is not None:
            link.set_command(*cmd, stamp=t)
        link.service(t)
        ecu.step(t)
        t += dt
    return t


def test_health_follows_the_ugv_status(chan) -> None:
    link = CommandLink(chan(), status_timeout_s=0.25)
    assert link.health(0.0).state is LinkState.STARTING
    ecu = UgvEcu(chan())
    t = _run(link, ecu, 0.0, 1.0)
    h = link.health(t)
    assert h.state is LinkState.OK and h.ugv_status is not None
    assert h.ugv_status.left == pytest.approx(0.4, abs=0.01)
    assert h.ugv_status.mode is TrackMode.DRIVE and h.status_age_s < 0.03
    # the ECU falls silent: status goes stale
    while t < 1.5:
        link.set_command(0.4, 0.4, stamp=t)
        link.service(t)
        t += 0.005
    h = link.health(t)
    assert h.state is LinkState.DEGRADED and any("stale" in r for r in h.reasons)


def test_no_status_at_all_is_reported(chan) -> None:
    link = CommandLink(chan(), status_timeout_s=0.25)
    link.service(0.0)
    link.service(0.3)
    h = link.health(0.3)
    assert h.state is LinkState.DEGRADED and "no UGV_STATUS received" in h.reasons


def test_ugv_fault_shows_in_health(chan) -> None:
    link, ecu = CommandLink(chan()), UgvEcu(chan())
    t = _run(link, ecu, 0.0, 0.5)
    t = _run(link, ecu, t, t + 0.2, cmd=None)   # commands go stale -> STOP (not a fault)
    assert link.health(t).ugv_faults == Fault.NONE
    # a silent carrier: the ECU's watchdog trips and the link reports it
    while t < 1.2:
        ecu.step(t)
        t += 0.005
    link.service(t)
    h = link.health(t)
    assert h.ugv_faults & Fault.WATCHDOG and any("UGV fault" in r for r in h.reasons)


def test_send_errors_degrade_then_error_then_recover(chan) -> None:
    name = _channel()
    flaky = FlakyBus(name)
    ecu_bus = open_bus("virtual", name)
    try:
        link = CommandLink(flaky, max_consecutive_errors=5)
        ecu = UgvEcu(ecu_bus)
        t = _run(link, ecu, 0.0, 0.5)
        assert ecu.mode is TrackMode.DRIVE
        flaky.fail_send = True
        t = _run(link, ecu, t, t + 0.05)          # 3 failed frames
        assert link.health(t).state is LinkState.DEGRADED
        t = _run(link, ecu, t, t + 0.5)           # the outage goes on
        h = link.health(t)
        assert h.state is LinkState.ERROR and h.tx_errors >= 5
        assert ecu.fault_flags & Fault.WATCHDOG and ecu.mode is TrackMode.STOP
        flaky.fail_send = False
        t = _run(link, ecu, t, t + 0.5)
        # the link is fine again; the UGV's watchdog stays latched and the link holds STOP
        assert ecu.fault_flags == Fault.WATCHDOG and link.health(t).holding
        link.request_rearm()
        t = _run(link, ecu, t, t + 0.5)
        assert link.health(t).state is LinkState.OK
        assert ecu.fault_flags == Fault.NONE and ecu.mode is TrackMode.DRIVE
        assert ecu.setpoints[0] > 0.2  # ramping up again at accel_max
    finally:
        flaky.shutdown()
        ecu_bus.shutdown()


def test_a_bus_that_goes_away_is_reopened(chan) -> None:
    name = _channel()
    opened: list[can.BusABC] = []

    def reopen() -> can.BusABC:
        opened.append(open_bus("virtual", name))
        return opened[-1]

    first = open_bus("virtual", name)
    ecu_bus = open_bus("virtual", name)
    try:
        link = CommandLink(first, reopen=reopen, reopen_interval_s=0.1)
        ecu = UgvEcu(ecu_bus)
        t = _run(link, ecu, 0.0, 0.3)
        first.shutdown()                      # the bus goes away under the link
        t = _run(link, ecu, t, t + 0.15)
        assert link.health(t).state is LinkState.ERROR or opened
        t = _run(link, ecu, t, t + 0.6)
        link.request_rearm()                  # the outage latched the UGV's watchdog
        t = _run(link, ecu, t, t + 0.3)
        h = link.health(t)
        assert h.state is LinkState.OK and h.reopens == 1 and link.bus is opened[0]
        assert ecu.mode is TrackMode.DRIVE
    finally:
        for b in (first, ecu_bus, *opened):
            b.shutdown()


def test_reopen_gives_up_after_bounded_attempts(chan) -> None:
    attempts = []

    def reopen() -> can.BusABC:
        attempts.append(1)
        raise can.CanInitializationError("no such device")

    bus = chan()
    link = CommandLink(bus, reopen=reopen, reopen_interval_s=0.05, max_reopen_attempts=3,
                       max_consecutive_errors=2)
    bus.shutdown()
    t = 0.0
    while t < 1.0:
        link.service(t)
        t += 0.01
    h = link.health(t)
    assert h.state is LinkState.FAILED and len(attempts) == 3 and "no such device" in h.last_error


def test_thread_mode_drives_the_ecu_and_stops_on_close(chan) -> None:
    """Real threads on both ends: the ECU's watchdog and heartbeat timeouts are widened (1 and 2
    s) so that a starved thread on a loaded machine does not latch a fault; their timing is
    tested on simulated clocks elsewhere, and close() stops the UGV with STOP frames."""
    ecu = UgvEcu(chan(), params=EcuParams(watchdog_s=1.0, heartbeat_timeout_s=2.0)).start()
    link = CommandLink(chan()).start()
    try:
        with pytest.raises(RuntimeError, match="own thread"):
            link.service(0.0)
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline:
            link.set_command(0.3, 0.35)
            s = link.ugv_status
            if s is not None and s.right > 0.3 and ecu.mode is TrackMode.DRIVE:
                break
            time.sleep(0.02)
        assert link.ugv_status is not None and link.ugv_status.right > 0.3
        assert link.health().state is LinkState.OK
    finally:
        link.close()
    deadline = time.monotonic() + 2.0
    while ecu.mode is not TrackMode.STOP and time.monotonic() < deadline:
        time.sleep(0.01)
    ecu.close()
    assert ecu.stats().command.mode is TrackMode.STOP
