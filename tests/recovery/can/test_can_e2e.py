"""E2E protection: CRC-8 SAE J1850 against published vectors, data id, alive counter."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from recovery.can.e2e import (
    CounterChecker,
    CounterStatus,
    crc8_sae_j1850,
    e2e_crc,
    next_counter,
)

# AUTOSAR "Specification of CRC Routines", CRC-8 SAE J1850 (Crc_CalculateCRC8) test table.
AUTOSAR_VECTORS = [
    ("00000000", 0x59),
    ("F20183", 0x37),
    ("0FAA0055", 0x79),
    ("00FF5511", 0xB8),
    ("332255AABBCCDDEEFF", 0xCB),
    ("926B55", 0x8C),
    ("FFFFFFFF", 0x74),
]


@pytest.mark.parametrize("hexdata,expected", AUTOSAR_VECTORS)
def test_crc8_autosar_vectors(hexdata: str, expected: int) -> None:
    assert crc8_sae_j1850(bytes.fromhex(hexdata)) == expected


def test_crc8_catalogue_check_value() -> None:
    # reveng catalogue CRC-8/SAE-J1850: check = 0x4B for "123456789"
    assert crc8_sae_j1850(b"123456789") == 0x4B


def test_crc8_refuses_non_bytes() -> None:
    with pytest.raises(ValueError, match="byte out of range"):
        crc8_sae_j1850([1, 256])


def test_e2e_crc_depends_on_data_id_and_skips_crc_byte() -> None:
    payload = bytes([0x00, 0x13, 0xF4, 0x01, 0xD4, 0xFE, 0x00, 0x00])
    a = e2e_crc(0x1101, payload, 0)
    assert a != e2e_crc(0x1100, payload, 0)
    # the CRC byte itself is not covered
    assert a == e2e_crc(0x1101, bytes([0xAB]) + payload[1:], 0)
    # data id low byte first, then high byte, then payload without the CRC byte
    assert a == crc8_sae_j1850(bytes([0x01, 0x11]) + payload[1:])
    with pytest.raises(ValueError, match="16-bit"):
        e2e_crc(0x10000, payload, 0)
    with pytest.raises(ValueError, match="crc_index"):
        e2e_crc(1, payload, 8)


@given(st.binary(min_size=2, max_size=8), st.integers(0, 63), st.integers(0, 0xFFFF))
def test_every_single_bit_error_is_detected(payload: bytes, bit: int, data_id: int) -> None:
    bit %= 8 * (len(payload) - 1)
    corrupted = bytearray(payload)
    corrupted[1 + bit // 8] ^= 1 << (bit % 8)
    assert e2e_crc(data_id, payload, 0) != e2e_crc(data_id, bytes(corrupted), 0)


def test_counter_sequence_and_tolerance() -> None:
    c = CounterChecker(max_delta=2)
    assert c.check(14) is CounterStatus.INITIAL
    assert c.check(15) is CounterStatus.OK
    assert c.check(0) is CounterStatus.OK          # wraps mod 16
    assert c.check(0) is CounterStatus.REPEATED    # stuck / replay
    assert c.check(2) is CounterStatus.OK          # one lost frame tolerated
    assert c.lost_frames == 1
    assert c.check(6) is CounterStatus.SEQUENCE    # jump beyond tolerance
    assert c.check(7) is CounterStatus.OK          # re-synchronised on 6
    assert c.check(5) is CounterStatus.SEQUENCE    # a late frame from behind: rejected ...
    assert c.check(8) is CounterStatus.OK          # ... and the sync on 7 is kept
    c.reset()
    assert c.check(9) is CounterStatus.INITIAL
    assert not CounterStatus.REPEATED.accepted and CounterStatus.INITIAL.accepted


def test_counter_strict_tolerance_and_bad_input() -> None:
    c = CounterChecker(max_delta=1)
    c.check(3)
    assert c.check(5) is CounterStatus.SEQUENCE
    with pytest.raises(ValueError, match="max_delta"):
        CounterChecker(0)
    with pytest.raises(ValueError, match="0..15"):
        c.check(16)
    assert next_counter(15) == 0 and next_counter(3) == 4
