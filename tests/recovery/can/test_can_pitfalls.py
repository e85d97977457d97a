"""python-can 4.6.1 pitfalls the link must survive, each shown, and CommandLink's answer to it.

1. ``bus.send_periodic`` stops for good, silently, after a single send error.
2. A Notifier listener without ``on_error`` lets an exception kill the receive thread.
3. A bus can't have two Notifiers.
4. A full virtual-bus receive queue makes ``send`` block (forever without a timeout).
"""

from __future__ import annotations

import threading
import time
import uuid

import can
import pytest
from can.broadcastmanager import ThreadBasedCyclicSendTask

from hil.ecu import UgvEcu
from recovery.can import TRACK_CMD, CommandLink, LinkState, Protocol
from recovery.can.bus import open_bus
from tests.recovery.can.test_can_link import FlakyBus

P = Protocol()


def _channel() -> str:
    return f"test-pitfall-{uuid.uuid4().hex[:8]}"


def _wait(predicate, timeout: float = 3.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.01)
    return predicate()


class _Count(can.Listener):
    def __init__(self) -> None:
        self.n = 0

    def on_message_received(self, msg: can.Message) -> None:
        self.n += 1

    def on_error(self, exc: Exception) -> None:
        pass


@pytest.mark.filterwarnings("ignore::pytest.PytestUnhandledThreadExceptionWarning")
def test_send_periodic_stops_for_good_after_one_error() -> None:
    name = _channel()
    flaky, sniffer = FlakyBus(name), open_bus("virtual", name)
    try:
        flaky.fail_send = True
        task = flaky.send_periodic(P.encode_track_cmd(0, 0, 0, 0), 0.01)
        assert _wait(lambda: task.stopped)       # the first send failed: task is dead
        flaky.fail_send = False                  # the bus is fine again ...
        time.sleep(0.1)
        assert sniffer.recv(0) is None           # ... but nothing is ever sent again
        # with an on_error callback that returns True the task keeps going
        flaky.fail_send = True
        errors = []
        task2 = ThreadBasedCyclicSendTask(flaky, threading.Lock(),
                                          P.encode_track_cmd(0, 0, 0, 0), 0.01,
                                          on_error=lambda exc: errors.append(exc) or True)
        assert _wait(lambda: len(errors) >= 2)
        flaky.fail_send = False
        assert _wait(lambda: sniffer.recv(0.05) is not None)
        assert not task2.stopped
        task2.stop()
    finally:
        flaky.shutdown()
        sniffer.shutdown()


def test_command_link_keeps_sending_after_send_errors() -> None:
    name = _channel()
    flaky, sniffer = FlakyBus(name), open_bus("virtual", name)
    link = CommandLink(flaky, max_consecutive_errors=3)
    try:
        flaky.fail_send = True
        link.start()
        assert _wait(lambda: link.health().state is LinkState.ERROR)
        assert sniffer.recv(0) is None
        flaky.fail_send = False
        assert _wait(lambda: sniffer.recv(0.05) is not None)
        assert _wait(lambda: link.health().consecutive_errors == 0)
    finally:
        link.close()
        flaky.shutdown()
        sniffer.shutdown()


@pytest.mark.filterwarnings("ignore::pytest.PytestUnhandledThreadExceptionWarning")
def test_notifier_listener_without_on_error_kills_the_receive_thread() -> None:
    class NoOnError(can.Listener):
        def on_message_received(self, msg: can.Message) -> None:
            pass

    bus = FlakyBus(_channel())
    bus.fail_recv = True
    notifier = can.Notifier(bus, [NoOnError()], timeout=0.01)
    try:
        assert _wait(lambda: notifier.exception is not None)
        assert _wait(lambda: not any(t.is_alive() for t in notifier._readers))
    finally:
        notifier.stop()
        bus.shutdown()


def test_command_link_notifier_survives_receive_errors() -> None:
    name = _channel()
    flaky, ecu_bus = FlakyBus(name), open_bus("virtual", name)
    ecu = UgvEcu(ecu_bus)
    link = CommandLink(flaky)
    try:
        flaky.fail_recv = True
        link.start()
        assert _wait(lambda: link.health().rx_errors >= 3)
        flaky.fail_recv = False
        ecu.start()
        assert _wait(lambda: link.ugv_status is not None)   # the receive thread is alive
    finally:
        link.close()
        ecu.close()
        flaky.shutdown()
        ecu_bus.shutdown()


def test_a_bus_cannot_have_two_notifiers_and_the_link_joins_the_existing_one() -> None:
    name = _channel()
    bus, ecu_bus = open_bus("virtual", name), open_bus("virtual", name)
    other = _Count()
    notifier = can.Notifier(bus, [other], timeout=0.05)
    ecu = UgvEcu(ecu_bus).start()
    link = CommandLink(bus)
    try:
        with pytest.raises(ValueError):
            can.Notifier(bus, [_Count()])
        link.start()                                    # no second Notifier: it joins
        assert _wait(lambda: link.ugv_status is not None)
        assert other.n > 0                              # the first listener still gets frames
        assert len(can.Notifier.find_instances(bus)) == 1
    finally:
        link.close()
        ecu.close()
        notifier.stop()
        bus.shutdown()
        ecu_bus.shutdown()


def test_full_virtual_queue_blocks_send_without_a_timeout() -> None:
    name = _channel()
    sender = open_bus("virtual", name)
    sleeper = open_bus("virtual", name, rx_queue_size=2)   # a node that never reads
    msg = P.encode_track_cmd(0, 0, 0, 0)
    try:
        sender.send(msg)
        sender.send(msg)                                  # the queue is full now
        with pytest.raises(can.CanOperationError):
            sender.send(msg, timeout=0.05)
        done = threading.Event()
        blocked = threading.Thread(target=lambda: (sender.send(msg), done.set()), daemon=True)
        blocked.start()
        assert not done.wait(0.3)                         # still blocked
        sleeper.recv(0)                                   # make room: it goes through
        assert done.wait(2.0)
    finally:
        sender.shutdown()
        sleeper.shutdown()


def test_command_link_never_blocks_on_a_full_queue() -> None:
    name = _channel()
    bus = open_bus("virtual", name)
    sleeper = open_bus("virtual", name, rx_queue_size=1)
    link = CommandLink(bus, send_timeout_s=0.005, send_retries=0)
    try:
        for k in range(5):
            link.service(k * 0.02)                          # returns: frames are refused
        h = link.health(0.1)
        assert h.tx_frames >= 1 and h.tx_errors >= 3 and "Could not send" in h.last_error
        assert sleeper.recv(0).arbitration_id in (P.frame_id(TRACK_CMD),
                                                  P.frame_id("CARRIER_HEARTBEAT"))
    finally:
        bus.shutdown()
        sleeper.shutdown()
