"""Bus factory, SocketCAN (where the kernel has it), and carrier <-> ECU across processes."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
import tomllib
import uuid

import can
import pytest
import tomli_w

from hil.bus import (
    BusUnavailable,
    open_bus,
    open_bus_from_config,
    serve_remote,
    socketcan_available,
)
from hil.ecu import UgvEcu
from recovery.can import CommandLink, Fault, LinkState, Protocol, TrackMode
from recovery.config import default_config_path, load_config

P = Protocol()
SOCKETCAN_OK, SOCKETCAN_WHY = socketcan_available("vcan0")


class _Cuttable(can.BusABC):
    """Wraps a bus; ``cut = True`` makes every send fail (a cut transmit line)."""

    def __init__(self, inner: can.BusABC) -> None:
        self.inner = inner
        self.cut = False
        super().__init__(channel=inner.channel_info)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if self.cut:
            raise can.CanOperationError("transmit line cut")
        self.inner.send(msg, timeout)

    def _recv_internal(self, timeout: float | None):
        return self.inner.recv(timeout), False

    def shutdown(self) -> None:
        self.inner.shutdown()
        super().shutdown()


def _wait(predicate, timeout: float = 10.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.02)
    return predicate()


def test_virtual_buses_on_one_channel_see_each_other() -> None:
    name = f"test-bus-{uuid.uuid4().hex[:8]}"
    a, b = open_bus("virtual", name, 500000), open_bus("virtual", name)
    try:
        a.send(P.encode_track_cmd(0.1, 0.1, TrackMode.DRIVE, 0))
        msg = b.recv(1.0)
        assert msg is not None and msg.arbitration_id == 0x101
        assert a.recv(0) is None   # a bus never sees its own frames
    finally:
        a.shutdown()
        b.shutdown()


def test_factory_from_config_and_bad_input() -> None:
    bus = open_bus_from_config(load_config().can, channel=f"test-{uuid.uuid4().hex[:6]}")
    bus.shutdown()
    with pytest.raises(ValueError, match="interface"):
        open_bus("", "x")
    with pytest.raises(ValueError, match="channel"):
        open_bus("virtual", "")
    with pytest.raises(ValueError, match="bitrate"):
        open_bus("virtual", "x", bitrate=0)
    with pytest.raises(Exception, match="no_such_interface|not implemented|Unknown"):
        open_bus("no_such_interface", "x")


@pytest.mark.skipif(SOCKETCAN_OK, reason="SocketCAN is available here")
def test_socketcan_unavailable_is_a_clear_error() -> None:
    with pytest.raises(BusUnavailable, match="AF_CAN|vcan0|SocketCAN"):
        open_bus("socketcan", "vcan0")


@pytest.mark.socketcan
@pytest.mark.skipif(not SOCKETCAN_OK, reason=f"no SocketCAN vcan0: {SOCKETCAN_WHY}")
def test_link_and_ecu_over_vcan0() -> None:
    carrier, ugv = open_bus("socketcan", "vcan0"), open_bus("socketcan", "vcan0")
    ecu = UgvEcu(ugv).start()
    link = CommandLink(carrier).start()
    try:
        assert _wait(lambda: (link.set_command(0.3, 0.3) or True) and link.ugv_status is not None
                     and link.ugv_status.left > 0.25)
    finally:
        link.close()
        ecu.close()
        carrier.shutdown()
        ugv.shutdown()


def test_hil_cli_reports_an_unavailable_bus() -> None:
    from recovery.cli import main

    code = main(["hil", "ugv", "--interface", "socketcan", "--channel", "no-such-can9"])
    assert code == 1   # no such interface, with or without SocketCAN


def test_remote_bridge_in_process() -> None:
    name = f"test-remote-{uuid.uuid4().hex[:8]}"
    bridge = serve_remote("virtual", name)
    ecu_bus = open_bus("virtual", name)
    carrier = open_bus("remote", bridge.url)
    ecu = UgvEcu(ecu_bus).start()
    link = CommandLink(carrier).start()
    try:
        assert _wait(lambda: (link.set_command(0.2, 0.3) or True) and
                     link.ugv_status is not None and link.ugv_status.right > 0.25)
        assert ecu.rejected() == 0
    finally:
        link.close()
        ecu.close()
        carrier.shutdown()
        ecu_bus.shutdown()
        bridge.close()


def test_carrier_and_ecu_in_two_processes_over_the_remote_bridge(tmp_path) -> None:
    """`ugv-recovery hil ugv --serve` in its own process; the carrier joins over 127.0.0.1.
    The UGV's watchdog is set to the configuration's longest (0.5 s): a loaded 2-core machine
    can hold either process off the CPU for more than the default 100 ms, which latches the
    watchdog before the first command (the 100 ms timing is tested on simulated clocks)."""
    config = tomllib.loads(default_config_path().read_text())
    config["can"]["watchdog_s"] = 0.5
    config_path = tmp_path / "ugv.toml"
    config_path.write_text(tomli_w.dumps(config))
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(
        [sys.executable, "-m", "recovery", "hil", "ugv", "--config", str(config_path),
         "--interface", "virtual",
         "--channel", f"test-xproc-{uuid.uuid4().hex[:6]}", "--serve", "0", "--duration", "60"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    link = cuttable = None
    try:
        line = proc.stdout.readline()
        assert line.startswith("READY ws://127.0.0.1:"), (line, proc.stderr.read()
                                                           if proc.poll() is not None else "")
        url = line.split()[1]
        carrier = open_bus("remote", url)
        cuttable = _Cuttable(carrier)
        link = CommandLink(cuttable, max_consecutive_errors=3).start()
        assert _wait(lambda: (link.set_command(0.3, 0.4) or True) and
                     link.ugv_status is not None and link.ugv_status.right > 0.35
                     and link.ugv_status.mode is TrackMode.DRIVE)
        assert link.health().state is LinkState.OK
        # the carrier's transmit path is cut (no STOP can get out): the ECU in the other
        # process stops on its own and says so; the link sees both
        cuttable.cut = True
        assert _wait(lambda: link.ugv_status.mode is TrackMode.STOP
                     and link.ugv_status.faults & Fault.WATCHDOG
                     and link.ugv_status.right == 0.0)
        assert link.health().state is LinkState.ERROR
        # the outage ends: the carrier side recovers; the UGV's watchdog stays latched until
        # the carrier re-arms it (issue 14), then the UGV follows again
        cuttable.cut = False
        assert _wait(lambda: link.health().holding)
        link.request_rearm()
        assert _wait(lambda: (link.set_command(0.3, 0.4) or True) and
                     link.health().state is LinkState.OK and
                     link.ugv_status.mode is TrackMode.DRIVE)
    finally:
        if link is not None:
            link.close()
        if cuttable is not None:
            cuttable.shutdown()
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=20)
    assert proc.returncode == 0, err
