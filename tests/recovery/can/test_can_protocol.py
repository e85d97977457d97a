"""The DBC protocol through cantools: encode/decode, strict ranges both ways, ids, receiver."""

from __future__ import annotations

import shutil
import subprocess
import sys

import can
import pytest
from hypothesis import given
from hypothesis import strategies as st

from recovery.can import (
    CARRIER_HEARTBEAT,
    TRACK_CMD,
    UGV_STATUS,
    CarrierState,
    CrcError,
    DlcError,
    E2EReceiver,
    Fault,
    Protocol,
    ProtocolError,
    RangeError,
    Rejection,
    TrackMode,
    dbc_path,
    e2e_crc,
)
from recovery.config import load_config

P = Protocol()


def _frame_with_valid_crc(name: str, values: dict, counter: int = 0) -> can.Message:
    """A frame encoded *without* range checks but with a valid CRC (what a buggy sender emits)."""
    msg = P.db.get_message_by_name(name)
    data = dict(values, Counter=counter, CRC=0)
    raw = bytearray(msg.encode(data, strict=False))
    raw[0] = e2e_crc(P.data_id(name), raw, 0)
    return can.Message(arbitration_id=P.frame_id(name), data=raw, is_extended_id=False)


def test_cantools_dump_reads_the_shipped_dbc() -> None:
    exe = shutil.which("cantools") or f"{sys.executable} -m cantools"
    out = subprocess.run([*exe.split(), "dump", str(dbc_path())], capture_output=True,
                         text=True, timeout=60, check=True).stdout
    for name in (TRACK_CMD, CARRIER_HEARTBEAT, UGV_STATUS, "LeftSpeed", "FaultWatchdog"):
        assert name in out


def test_default_ids_match_the_config() -> None:
    can_cfg = load_config().can
    assert P.frame_id(TRACK_CMD) == can_cfg.track_cmd_id == 0x101
    assert P.frame_id(CARRIER_HEARTBEAT) == can_cfg.heartbeat_id == 0x100
    assert P.frame_id(UGV_STATUS) == can_cfg.status_id == 0x201
    assert len({P.data_id(n) for n in (TRACK_CMD, CARRIER_HEARTBEAT, UGV_STATUS)}) == 3


@given(st.floats(-1.0, 1.0), st.floats(-1.0, 1.0), st.sampled_from(list(TrackMode)),
       st.integers(0, 15))
def test_track_cmd_round_trip(left: float, right: float, mode: TrackMode, counter: int) -> None:
    name, values = P.decode(P.encode_track_cmd(left, right, mode, counter))
    cmd = P.track_command(values)
    assert name == TRACK_CMD and cmd.mode is mode and cmd.counter == counter
    if mode is TrackMode.DRIVE:
        assert cmd.left == pytest.approx(left, abs=0.0006)
        assert cmd.right == pytest.approx(right, abs=0.0006)
    else:
        assert cmd.left == 0.0 and cmd.right == 0.0


def test_status_and_heartbeat_round_trip() -> None:
    faults = Fault.WATCHDOG | Fault.BATTERY_LOW
    status = P.ugv_status(P.decode(P.encode_status(0.25, -0.5, TrackMode.STOP, faults, 73.5,
                                                   9))[1])
    assert (status.left, status.right, status.mode, status.faults, status.battery_pct) == \
        (0.25, -0.5, TrackMode.STOP, faults, 73.5)
    assert status.stopped_by_fault
    hb = P.heartbeat(P.decode(P.encode_heartbeat(CarrierState.DEGRADED, 999, 4))[1])
    assert hb.state is CarrierState.DEGRADED and hb.link_errors == 255 and hb.counter == 4


def test_encoding_out_of_range_is_refused() -> None:
    with pytest.raises(RangeError, match="LeftSpeed"):
        P.encode_track_cmd(1.2, 0.0, TrackMode.DRIVE, 0)
    with pytest.raises(RangeError, match="Counter"):
        P.encode_track_cmd(0.0, 0.0, TrackMode.DRIVE, 16)
    with pytest.raises(RangeError):
        P.encode_status(0, 0, TrackMode.IDLE, Fault.NONE, 120.0, 0)


def test_decoding_checks_ranges_that_cantools_does_not() -> None:
    # a raw 10 m/s (10000 * 0.001) with a valid CRC: cantools decodes it silently ...
    bad = _frame_with_valid_crc(TRACK_CMD, {"Mode": 1, "LeftSpeed": 10.0, "RightSpeed": 0.0})
    assert P.db.get_message_by_name(TRACK_CMD).decode(bad.data)["LeftSpeed"] == 10.0
    # ... we reject it
    with pytest.raises(RangeError, match="LeftSpeed"):
        P.decode(bad)
    mode3 = _frame_with_valid_crc(TRACK_CMD, {"Mode": 3, "LeftSpeed": 0.0, "RightSpeed": 0.0})
    with pytest.raises(RangeError, match="Mode"):
        P.decode(mode3)


def test_decoding_rejects_crc_dlc_and_foreign_frames() -> None:
    good = P.encode_track_cmd(0.3, 0.3, TrackMode.DRIVE, 1)
    flipped = can.Message(arbitration_id=good.arbitration_id, data=bytearray(good.data),
                          is_extended_id=False)
    flipped.data[4] ^= 0x10
    with pytest.raises(CrcError):
        P.decode(flipped)
    short = can.Message(arbitration_id=good.arbitration_id, data=good.data[:6],
                        is_extended_id=False)
    with pytest.raises(DlcError):
        P.decode(short)
    # a valid UGV_STATUS payload sent under the TRACK_CMD id fails the data-id CRC
    status = P.encode_status(0.0, 0.0, TrackMode.IDLE, Fault.NONE, 100.0, 0)
    as_cmd = can.Message(arbitration_id=good.arbitration_id, data=status.data,
                         is_extended_id=False)
    with pytest.raises(CrcError):
        P.decode(as_cmd)
    with pytest.raises(ProtocolError, match="not in the protocol"):
        P.decode(can.Message(arbitration_id=0x7FF, data=good.data, is_extended_id=False))


def test_ids_follow_the_config_but_data_ids_stay() -> None:
    moved = Protocol({TRACK_CMD: 0x301, UGV_STATUS: 0x302})
    msg = moved.encode_track_cmd(0.1, 0.1, TrackMode.DRIVE, 0)
    assert msg.arbitration_id == 0x301 and not msg.is_extended_id
    assert moved.decode(msg)[0] == TRACK_CMD
    assert moved.data_id(TRACK_CMD) == P.data_id(TRACK_CMD)
    with pytest.raises(ValueError, match="must differ"):
        Protocol({TRACK_CMD: 0x201})
    with pytest.raises(ValueError, match="unknown message"):
        Protocol({"NOPE": 0x1})


def test_receiver_counts_each_rejection() -> None:
    seen = []
    rx = E2EReceiver(P, [TRACK_CMD], max_delta=2, on_reject=lambda n, r, d: seen.append(r))
    frames = [P.encode_track_cmd(0.1, 0.1, TrackMode.DRIVE, c) for c in (0, 1, 1, 3, 9, 10)]
    results = [rx.receive(f) for f in frames]
    assert [r is not None for r in results] == [True, True, False, True, False, True]
    assert results[3].lost_before == 1
    assert seen == [Rejection.REPEATED, Rejection.SEQUENCE]
    bad = _frame_with_valid_crc(TRACK_CMD, {"Mode": 1, "LeftSpeed": 5.0, "RightSpeed": 0.0}, 11)
    assert rx.receive(bad) is None
    assert rx.rejected(TRACK_CMD, Rejection.RANGE) == 1 and rx.rejected() == 3
    assert rx.accepted[TRACK_CMD] == 4
    # frames of other ids are ignored, not rejected
    assert rx.receive(P.encode_heartbeat(CarrierState.ACTIVE, 0, 0)) is None
    assert rx.ignored == 1 and rx.rejected() == 3
