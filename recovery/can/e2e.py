"""End-to-end protection: CRC-8 SAE J1850 and the 4-bit alive counter check.

The CRC is CRC-8/SAE-J1850 as used by AUTOSAR's ``Crc_CalculateCRC8`` (E2E Profile 1/11):
polynomial 0x1D, initial value 0xFF, final XOR 0xFF, no reflection (check value of the ASCII
bytes ``"123456789"`` is 0x4B). Each protected message has a 16-bit *data id* that is not
transmitted: the CRC covers the data id (low byte, then high byte) and then every payload byte
except the CRC byte itself, so a frame that is valid for one message never passes as another.

The counter check follows AUTOSAR's ``MaxDeltaCounter`` idea: a received counter must advance by
1..``max_delta`` (mod 16) over the last accepted one. ``delta == 0`` is a repeated frame (stuck
sender or replay); a larger jump is a sequence error. A forward jump (delta up to 8) re-synchronises
the checker on the received counter, so the next in-order frame is accepted again; a frame that
lies behind (delta 9..15: late, delayed or replayed) is rejected without touching the sync.
"""

from __future__ import annotations

import enum
from collections.abc import Iterable

CRC8_POLY = 0x1D
CRC8_INIT = 0xFF
CRC8_XOR_OUT = 0xFF
COUNTER_MODULO = 16


def _make_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ CRC8_POLY) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return tuple(table)


_TABLE = _make_table()


def crc8_sae_j1850(data: bytes | bytearray | Iterable[int]) -> int:
    """CRC-8 SAE J1850 (poly 0x1D, init 0xFF, xorout 0xFF) of ``data``; returns 0..255."""
    crc = CRC8_INIT
    for byte in data:
        if not 0 <= byte <= 0xFF:
            raise ValueError(f"crc8_sae_j1850: byte out of range: {byte!r}")
        crc = _TABLE[crc ^ byte]
    return crc ^ CRC8_XOR_OUT


def e2e_crc(data_id: int, payload: bytes | bytearray, crc_index: int) -> int:
    """CRC of one protected frame: data id (LE, 2 bytes) + payload without byte ``crc_index``."""
    if not 0 <= data_id <= 0xFFFF:
        raise ValueError(f"e2e_crc: data id must be 16-bit, got {data_id!r}")
    if not 0 <= crc_index < len(payload):
        raise ValueError(f"e2e_crc: crc_index {crc_index} outside a {len(payload)}-byte payload")
    covered = bytes((data_id & 0xFF, data_id >> 8)) + bytes(payload[:crc_index]) + bytes(
        payload[crc_index + 1:])
    return crc8_sae_j1850(covered)


class CounterStatus(enum.Enum):
    """Outcome of one alive-counter check."""

    INITIAL = "initial"          #: first frame after start or reset: accepted
    OK = "ok"                    #: advanced by 1..max_delta: accepted
    REPEATED = "repeated"        #: same counter as the last accepted frame: rejected
    SEQUENCE = "sequence"        #: jumped beyond max_delta (or backwards): rejected

    @property
    def accepted(self) -> bool:
        return self in (CounterStatus.INITIAL, CounterStatus.OK)


class CounterChecker:
    """Alive-counter check of one message stream (not thread-safe; one per receiver).

    Args:
        max_delta: largest accepted advance (1 = no frame may be lost; 2 = one lost frame
            tolerated, AUTOSAR's usual setting). Must lie in 1..14.
    """

    def __init__(self, max_delta: int = 2) -> None:
        if not 1 <= max_delta <= COUNTER_MODULO - 2:
            raise ValueError(f"CounterChecker: max_delta must lie in 1..14, got {max_delta!r}")
        self.max_delta = max_delta
        self._last: int | None = None
        self.lost_frames = 0

    def reset(self) -> None:
        """Forget the last counter: the next frame is accepted as INITIAL."""
        self._last = None

    @property
    def last(self) -> int | None:
        """Last accepted (or re-synchronised) counter, None after reset."""
        return self._last

    def check(self, counter: int) -> CounterStatus:
        """Check (and on acceptance record) a received counter value 0..15."""
        if not 0 <= counter < COUNTER_MODULO:
            raise ValueError(f"CounterChecker: counter must lie in 0..15, got {counter!r}")
        if self._last is None:
            self._last = counter
            return CounterStatus.INITIAL
        delta = (counter - self._last) % COUNTER_MODULO
        if delta == 0:
            return CounterStatus.REPEATED
        if delta > COUNTER_MODULO // 2:
            # behind the last accepted frame: a late (delayed) or replayed frame; keep sync
            return CounterStatus.SEQUENCE
        self._last = counter
        if delta > self.max_delta:
            return CounterStatus.SEQUENCE
        self.lost_frames += delta - 1
        return CounterStatus.OK


def next_counter(counter: int) -> int:
    """The alive counter that follows ``counter`` (mod 16)."""
    return (counter + 1) % COUNTER_MODULO
