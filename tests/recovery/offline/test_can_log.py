"""CAN logs of HIL runs: record (.log/.asc/.blf), replay in order and at recorded timing,
durability when a run stops abruptly, and interop with can-utils' log2asc and cantools decode."""

from __future__ import annotations

import shutil
import signal
import subprocess
import sys
import textwrap
import time
import uuid
from pathlib import Path

import can
import pytest

from hil.ecu import UgvEcu
from recovery.can import TRACK_CMD, CommandLink, Protocol, TrackMode, dbc_path
from recovery.can.bus import open_bus
from recovery.offline.canlog import CanRecorder, read_log, replay

P = Protocol()


def _key(m: can.Message) -> tuple[int, bytes]:
    return m.arbitration_id, bytes(m.data)


def _wait(predicate, timeout: float = 5.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.01)
    return predicate()


def _record_run(tmp_path: Path, suffixes: tuple[str, ...], channel_name: str | None = None
                ) -> tuple[list[can.Message], dict[str, Path]]:
    """A stepped 0.6 s HIL run (link + ECU) recorded in each format; the reference sequence."""
    name = f"test-log-{uuid.uuid4().int % 10**9}"   # trailing digits: BLF's channel pitfall
    carrier, ugv, reference = (open_bus("virtual", name) for _ in range(3))
    recorders = {s: CanRecorder(open_bus("virtual", name), tmp_path / f"run{s}",
                                channel_name=channel_name, own_bus=True).start()
                 for s in suffixes}
    link, ecu = CommandLink(carrier), UgvEcu(ugv)
    t = 0.0
    try:
        while t < 0.6:
            link.set_command(0.3, 0.35, stamp=t)
            link.service(t)
            ecu.step(t)
            t += 0.005
            time.sleep(0.0005)  # real time passes too: distinct timestamps
        sent = []
        while (m := reference.recv(0)) is not None:
            sent.append(m)
        for suffix, rec in recorders.items():
            assert _wait(lambda rec=rec: rec.count >= len(sent), timeout=20.0), \
                (suffix, rec.count, len(sent), rec.errors)
            assert rec.count == len(sent) and rec.errors == 0, (suffix, rec.count, len(sent))
    finally:
        for rec in recorders.values():
            rec.stop()
        for b in (carrier, ugv, reference):
            b.shutdown()
    return sent, {s: r.path for s, r in recorders.items()}


def test_every_format_holds_the_same_messages_in_the_same_order(tmp_path: Path) -> None:
    sent, paths = _record_run(tmp_path, (".log", ".asc", ".blf"))
    assert len(sent) > 60
    ids = {m.arbitration_id for m in sent}
    assert ids == {0x100, 0x101, 0x201, 0x202}   # 0x202: UGV_DIAG (issue 14)
    for suffix, path in paths.items():
        got = read_log(path)
        assert [_key(m) for m in got] == [_key(m) for m in sent], suffix
        # same timing (ASC stores times relative to the start)
        assert [m.timestamp - got[0].timestamp for m in got] == pytest.approx(
            [m.timestamp - sent[0].timestamp for m in sent], abs=1e-4), suffix


def test_replay_sends_the_log_in_order_at_recorded_timing_and_drives_an_ecu(tmp_path) -> None:
    sent, paths = _record_run(tmp_path, (".log",))
    name = f"test-replay-{uuid.uuid4().hex[:8]}"
    src, dst = open_bus("virtual", name), open_bus("virtual", name)
    ecu = UgvEcu(dst)
    try:
        t0 = time.monotonic()
        n = replay(paths[".log"], src, realtime=True)
        elapsed = time.monotonic() - t0
        got = []
        while (m := dst.recv(0)) is not None:
            got.append(m)
        assert n == len(sent) and [_key(m) for m in got] == [_key(m) for m in sent]
        span = sent[-1].timestamp - sent[0].timestamp
        assert elapsed >= 0.8 * span   # paced by MessageSync, not dumped at once
        # the replayed carrier frames pass every E2E check of a fresh ECU
        for k, m in enumerate(got):
            ecu.handle_frame(m, k * 0.005)
        assert ecu.rejected() == 0
        assert ecu.receiver.accepted[TRACK_CMD] == sum(m.arbitration_id == 0x101 for m in sent)
    finally:
        src.shutdown()
        dst.shutdown()


def test_a_killed_recorder_loses_nothing_in_a_candump_log(tmp_path: Path) -> None:
    path = tmp_path / "killed.log"
    script = textwrap.dedent(f"""
        import sys, time, can
        from recovery.offline.canlog import CanRecorder
        from recovery.can import Protocol, TrackMode
        P = Protocol()
        tx = can.Bus(channel="k", interface="virtual")
        rec = CanRecorder(can.Bus(channel="k", interface="virtual"), {str(path)!r}).start()
        for i in range(200):
            tx.send(P.encode_track_cmd(0.001 * i, 0.0, TrackMode.DRIVE, i % 16))
        while rec.count < 200:
            time.sleep(0.001)
        print("WRITTEN", rec.count, flush=True)
        time.sleep(60)
    """)
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline()
        assert line.strip() == "WRITTEN 200"
    finally:
        proc.send_signal(signal.SIGKILL)   # no flush, no close, no atexit
        proc.wait(timeout=10)
    text = path.read_text()
    assert text.endswith("\n") and len(text.splitlines()) == 200
    got = read_log(path)
    assert [P.track_command(P.decode(m)[1]).left for m in got] == \
        pytest.approx([0.001 * i for i in range(200)])


def test_an_exception_mid_run_still_closes_a_complete_blf(tmp_path: Path) -> None:
    name = f"test-blf-{uuid.uuid4().int % 10**9}"
    tx = open_bus("virtual", name)
    path = tmp_path / "crash.blf"
    try:
        with pytest.raises(RuntimeError, match="boom"):
            with CanRecorder(open_bus("virtual", name), path, own_bus=True) as rec:
                for i in range(50):
                    tx.send(P.encode_track_cmd(0.0, 0.0, TrackMode.STOP, i % 16))
                assert _wait(lambda: rec.count == 50)
                raise RuntimeError("boom")
    finally:
        tx.shutdown()
    assert len(read_log(path)) == 50


@pytest.mark.skipif(shutil.which("log2asc") is None,
                    reason="can-utils' log2asc not installed (apt-get install -y can-utils)")
def test_can_utils_log2asc_and_cantools_decode_read_our_log(tmp_path: Path) -> None:
    sent, paths = _record_run(tmp_path, (".log",), channel_name="can0")
    asc = tmp_path / "converted.asc"
    subprocess.run(["log2asc", "-I", str(paths[".log"]), "-O", str(asc), "can0"], check=True,
                   timeout=60)
    got = list(can.ASCReader(str(asc)))
    assert [_key(m) for m in got] == [_key(m) for m in sent]
    exe = shutil.which("cantools") or f"{sys.executable} -m cantools"
    decoded = subprocess.run([*exe.split(), "decode", str(dbc_path())],
                             stdin=paths[".log"].open(), capture_output=True, text=True,
                             timeout=60, check=True).stdout
    assert decoded.count("TRACK_CMD(") == sum(m.arbitration_id == 0x101 for m in sent)
    assert "LeftSpeed: 0.3 m/s" in decoded and "Mode: DRIVE" in decoded
    assert "UGV_STATUS(" in decoded and "CARRIER_HEARTBEAT(" in decoded
