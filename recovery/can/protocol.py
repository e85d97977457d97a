"""The carrier <-> UGV CAN protocol: ``recovery/data/ugv.dbc`` through cantools, with E2E.

Messages (default ids; the configuration may move them, the data ids stay per message name):

* TRACK_CMD (0x101, carrier, 50 Hz): CRC, Counter, Mode (IDLE/DRIVE/STOP), LeftSpeed,
  RightSpeed (m/s set-points);
* CARRIER_HEARTBEAT (0x100, carrier, 10 Hz): CRC, Counter, State (STANDBY/ACTIVE/DEGRADED/FAULT),
  LinkErrors;
* UGV_STATUS (0x201, UGV, 50 Hz): CRC, Counter, Mode, LeftSpeed, RightSpeed (measured),
  Fault* bits (FaultSecondSender since issue 14), RearmRequired, Battery (%);
* CARRIER_REARM (0x102, carrier, on demand): CRC, Counter, Key (0x5AA5): the explicit re-arm
  that clears the UGV's latched faults after a STOP hold (see docs/can.md);
* UGV_DIAG (0x202, UGV, 10 Hz): CRC, Counter, the ECU's TRACK_CMD rejection counts, errors in
  the current window, second-sender evidence, re-arms (UGV_STATUS's 8 bytes are full).

Encoding goes through cantools with ``strict=True`` (a value outside its DBC range raises
:class:`RangeError`); the CRC byte is computed by :mod:`recovery.can.e2e` and encoded through
cantools as well. Decoding checks the DLC, the CRC and then every signal against its DBC range
(cantools itself does not), so a frame carrying e.g. a raw 10 m/s is rejected, never applied.
The alive counter is checked by the receiver (:mod:`recovery.can.receiver`), not here.
"""

from __future__ import annotations

import dataclasses
import enum
import functools
from collections.abc import Mapping
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import can
import cantools

from recovery.can.e2e import e2e_crc

DBC_NAME = "ugv.dbc"
TRACK_CMD = "TRACK_CMD"
CARRIER_HEARTBEAT = "CARRIER_HEARTBEAT"
UGV_STATUS = "UGV_STATUS"
CARRIER_REARM = "CARRIER_REARM"
UGV_DIAG = "UGV_DIAG"
MESSAGE_NAMES = (TRACK_CMD, CARRIER_HEARTBEAT, UGV_STATUS, CARRIER_REARM, UGV_DIAG)
#: the only CARRIER_REARM.Key the UGV accepts
REARM_KEY = 0x5AA5


class TrackMode(enum.IntEnum):
    """TRACK_CMD / UGV_STATUS ``Mode``.

    IDLE: no drive request, the ECU ramps to zero at the normal acceleration limit.
    DRIVE: follow LeftSpeed / RightSpeed (rate limited).
    STOP: controlled stop at the ECU's fault deceleration; speeds are sent as 0.
    """

    IDLE = 0
    DRIVE = 1
    STOP = 2


class CarrierState(enum.IntEnum):
    """CARRIER_HEARTBEAT ``State``. The UGV stops on FAULT."""

    STANDBY = 0
    ACTIVE = 1
    DEGRADED = 2
    FAULT = 3


class Fault(enum.IntFlag):
    """UGV_STATUS fault bits (``Fault*`` signals). All but BATTERY_LOW make the UGV stop.

    WATCHDOG, E2E, RANGE and SECOND_SENDER latch (:data:`LATCHED_FAULTS`): they stay set until
    the carrier re-arms (CARRIER_REARM after a STOP hold); HEARTBEAT and CARRIER clear when the
    heartbeat has been fresh and not FAULT for a while.
    """

    NONE = 0
    WATCHDOG = 1
    E2E = 2
    RANGE = 4
    HEARTBEAT = 8
    CARRIER = 16
    BATTERY_LOW = 32
    SECOND_SENDER = 64


BLOCKING_FAULTS = (Fault.WATCHDOG | Fault.E2E | Fault.RANGE | Fault.HEARTBEAT | Fault.CARRIER
                   | Fault.SECOND_SENDER)
LATCHED_FAULTS = Fault.WATCHDOG | Fault.E2E | Fault.RANGE | Fault.SECOND_SENDER
FAULT_SIGNALS: dict[Fault, str] = {
    Fault.WATCHDOG: "FaultWatchdog",
    Fault.E2E: "FaultE2E",
    Fault.RANGE: "FaultRange",
    Fault.HEARTBEAT: "FaultHeartbeat",
    Fault.CARRIER: "FaultCarrier",
    Fault.BATTERY_LOW: "FaultBatteryLow",
    Fault.SECOND_SENDER: "FaultSecondSender",
}


class Rejection(enum.Enum):
    """Why a received frame was rejected (each is counted by receivers)."""

    DLC = "dlc"              #: wrong length
    CRC = "crc"              #: CRC mismatch (corrupted, or a frame of another data id)
    RANGE = "range"          #: a signal outside its DBC range
    REPEATED = "repeated"    #: alive counter did not advance (stuck sender, replay)
    SEQUENCE = "sequence"    #: alive counter jumped beyond the tolerance
    DECODE = "decode"        #: cantools could not decode the payload
    REARM = "rearm"          #: CARRIER_REARM refused (bad key, or the re-arm conditions unmet)


class ProtocolError(ValueError):
    """A frame cannot be encoded or decoded; ``rejection`` says why."""

    rejection: Rejection = Rejection.DECODE

    def __init__(self, message: str, rejection: Rejection | None = None) -> None:
        super().__init__(message)
        if rejection is not None:
            self.rejection = rejection


class RangeError(ProtocolError):
    """A value lies outside its DBC range (on encode: refused; on decode: rejected)."""

    rejection = Rejection.RANGE


class CrcError(ProtocolError):
    rejection = Rejection.CRC


class DlcError(ProtocolError):
    rejection = Rejection.DLC


@dataclass(frozen=True)
class TrackCmdFrame:
    """A decoded TRACK_CMD: track speed set-points (m/s, forward positive) and mode."""

    left: float
    right: float
    mode: TrackMode
    counter: int


@dataclass(frozen=True)
class Heartbeat:
    """A decoded CARRIER_HEARTBEAT."""

    state: CarrierState
    link_errors: int
    counter: int


@dataclass(frozen=True)
class UgvStatus:
    """A decoded UGV_STATUS: measured track speeds (m/s), applied mode, faults, battery (%).

    ``stamp`` is the receiver's clock (s) when the frame was accepted (0 from :meth:`decode`).
    """

    left: float
    right: float
    mode: TrackMode
    faults: Fault
    battery_pct: float
    counter: int
    stamp: float = 0.0
    rearm_required: bool = False   #: a latched fault is active (RearmRequired)

    @property
    def stopped_by_fault(self) -> bool:
        return bool(self.faults & BLOCKING_FAULTS)

    @property
    def latched(self) -> Fault:
        """The latched faults among ``faults`` (they need the re-arm)."""
        return self.faults & LATCHED_FAULTS


#: UGV_DIAG counters, in signal order
DIAG_SIGNALS = ("WindowErrors", "RejectedCrc", "RejectedCounter", "RejectedRange", "RejectedDlc",
                "SecondSender", "RearmRefused", "Rearms")


@dataclass(frozen=True)
class UgvDiag:
    """A decoded UGV_DIAG: the ECU's TRACK_CMD rejection counts (each saturating)."""

    window_errors: int
    rejected_crc: int
    rejected_counter: int
    rejected_range: int
    rejected_dlc: int
    second_sender: int
    rearm_refused: int
    rearms: int
    counter: int
    stamp: float = 0.0


def signal_range(message: str, signal: str, dbc: str | Path | None = None
                 ) -> tuple[float, float]:
    """(minimum, maximum) of a signal in the DBC (default: the shipped one)."""
    db = _load_database(str(dbc_path() if dbc is None else Path(dbc)))
    sig = db.get_message_by_name(message).get_signal_by_name(signal)
    return float(sig.minimum), float(sig.maximum)


def dbc_path() -> Path:
    """Path of the shipped DBC file inside the installed package."""
    return Path(str(resources.files("recovery") / "data" / DBC_NAME))


@functools.lru_cache(maxsize=4)
def _load_database(path: str) -> cantools.database.can.Database:
    db = cantools.database.load_file(path, strict=True)
    if not isinstance(db, cantools.database.can.Database):
        raise ProtocolError(f"{path}: not a CAN database")
    return db


@dataclass(frozen=True)
class _MessageSpec:
    name: str
    frame_id: int
    data_id: int
    crc_index: int
    length: int
    message: Any  # cantools Message
    ranges: tuple[tuple[str, float, float, float], ...]  # name, min, max, tolerance


class Protocol:
    """Encoder/decoder of the three messages with E2E protection.

    Args:
        frame_ids: optional override ``{message name: 11-bit id}`` (from ``CanConfig``); the
            DBC's ids are the defaults. Data ids always come from the DBC (``E2EDataId``).
        dbc: path of another DBC file with the same messages (default: the shipped one).
    """

    def __init__(self, frame_ids: Mapping[str, int] | None = None,
                 dbc: str | Path | None = None) -> None:
        self.db = _load_database(str(dbc_path() if dbc is None else Path(dbc)))
        overrides = dict(frame_ids or {})
        for name in overrides:
            if name not in MESSAGE_NAMES:
                raise ValueError(f"Protocol: unknown message name {name!r} in frame_ids")
        self._specs: dict[str, _MessageSpec] = {}
        for name in MESSAGE_NAMES:
            self._specs[name] = self._spec(name, overrides.get(name))
        ids = [s.frame_id for s in self._specs.values()]
        if len(set(ids)) != len(ids):
            raise ValueError(f"Protocol: frame ids must differ, got {ids}")
        self._by_id = {s.frame_id: s for s in self._specs.values()}

    @classmethod
    def from_config(cls, can_config: Any) -> Protocol:
        """Protocol with the ids of a ``recovery.config.CanConfig``."""
        return cls({TRACK_CMD: can_config.track_cmd_id,
                    CARRIER_HEARTBEAT: can_config.heartbeat_id,
                    UGV_STATUS: can_config.status_id})

    def _spec(self, name: str, frame_id: int | None) -> _MessageSpec:
        try:
            message = self.db.get_message_by_name(name)
        except KeyError:
            raise ProtocolError(f"DBC has no message {name}") from None
        attrs = message.dbc.attributes if message.dbc is not None else {}
        if "E2EDataId" not in attrs:
            raise ProtocolError(f"DBC message {name}: E2EDataId attribute missing")
        crc = message.get_signal_by_name("CRC")
        if crc.length != 8 or crc.start % 8 != 0 or crc.byte_order != "little_endian":
            raise ProtocolError(f"DBC message {name}: CRC must be one whole byte")
        fid = message.frame_id if frame_id is None else int(frame_id)
        if not 0 <= fid <= 0x7FF:
            raise ValueError(f"Protocol: {name} id must be 11-bit, got {fid:#x}")
        ranges = tuple((s.name, float(s.minimum), float(s.maximum), abs(float(s.scale)) / 2)
                       for s in message.signals
                       if s.minimum is not None and s.maximum is not None)
        return _MessageSpec(name, fid, int(attrs["E2EDataId"].value), crc.start // 8,
                            message.length, message, ranges)

    def frame_id(self, name: str) -> int:
        """Arbitration id of message ``name``."""
        return self._specs[name].frame_id

    def data_id(self, name: str) -> int:
        """E2E data id of message ``name`` (not transmitted)."""
        return self._specs[name].data_id

    def name_of(self, arbitration_id: int) -> str | None:
        """Message name for an arbitration id, None for a frame not in the protocol."""
        spec = self._by_id.get(arbitration_id)
        return spec.name if spec else None

    # ---------------------------------------------------------------- encoding
    def encode(self, name: str, values: Mapping[str, float | int], counter: int) -> can.Message:
        """Encode message ``name`` with E2E counter and CRC into a standard-id ``can.Message``.

        Raises:
            RangeError: a value outside its DBC range (cantools strict encoding).
            ProtocolError: a missing or unknown signal.
        """
        spec = self._specs[name]
        if not 0 <= counter <= 15:
            raise RangeError(f"{name}.Counter: must lie in 0..15, got {counter!r}")
        data = dict(values)
        data["Counter"] = int(counter)
        data["CRC"] = 0
        try:
            raw = spec.message.encode(data, strict=True)
            data["CRC"] = e2e_crc(spec.data_id, raw, spec.crc_index)
            raw = spec.message.encode(data, strict=True)
        except cantools.database.errors.EncodeError as exc:
            raise RangeError(f"{name}: {exc}") from None
        except (KeyError, ValueError) as exc:
            raise ProtocolError(f"{name}: cannot encode {values!r}: {exc}") from None
        return can.Message(arbitration_id=spec.frame_id, data=raw, is_extended_id=False)

    def encode_track_cmd(self, left: float, right: float, mode: TrackMode, counter: int
                         ) -> can.Message:
        """TRACK_CMD frame; speeds in m/s (forced to 0 unless ``mode`` is DRIVE)."""
        mode = TrackMode(mode)
        if mode is not TrackMode.DRIVE:
            left = right = 0.0
        return self.encode(TRACK_CMD, {"Mode": int(mode), "LeftSpeed": float(left),
                                       "RightSpeed": float(right)}, counter)

    def encode_heartbeat(self, state: CarrierState, link_errors: int, counter: int
                         ) -> can.Message:
        """CARRIER_HEARTBEAT frame (``link_errors`` saturates at 255)."""
        return self.encode(CARRIER_HEARTBEAT, {"State": int(CarrierState(state)),
                                               "LinkErrors": min(int(link_errors), 255)},
                           counter)

    def encode_status(self, left: float, right: float, mode: TrackMode, faults: Fault,
                      battery_pct: float, counter: int, rearm_required: bool | None = None
                      ) -> can.Message:
        """UGV_STATUS frame: measured speeds (m/s), mode, fault bits, battery (%).

        ``rearm_required`` defaults to whether ``faults`` holds a latched fault.
        """
        values: dict[str, float | int] = {"Mode": int(TrackMode(mode)), "LeftSpeed": float(left),
                                          "RightSpeed": float(right),
                                          "Battery": float(battery_pct)}
        for bit, signal in FAULT_SIGNALS.items():
            values[signal] = 1 if faults & bit else 0
        if rearm_required is None:
            rearm_required = bool(Fault(faults) & LATCHED_FAULTS)
        values["RearmRequired"] = int(bool(rearm_required))
        return self.encode(UGV_STATUS, values, counter)

    def encode_rearm(self, counter: int, key: int = REARM_KEY) -> can.Message:
        """CARRIER_REARM frame (the explicit re-arm request; see docs/can.md)."""
        return self.encode(CARRIER_REARM, {"Key": int(key)}, counter)

    def encode_diag(self, counts: Mapping[str, int], counter: int) -> can.Message:
        """UGV_DIAG frame from ``{signal: count}`` (:data:`DIAG_SIGNALS`; each saturates)."""
        values: dict[str, float | int] = {}
        for signal in DIAG_SIGNALS:
            hi = 15 if signal in ("WindowErrors", "RearmRefused", "Rearms") else 255
            values[signal] = min(max(int(counts.get(signal, 0)), 0), hi)
        return self.encode(UGV_DIAG, values, counter)

    # ---------------------------------------------------------------- decoding
    def decode(self, msg: can.Message) -> tuple[str, dict[str, float | int]]:
        """Check DLC, CRC and every signal's DBC range; return (message name, values).

        Raises:
            ProtocolError (or DlcError / CrcError / RangeError): the frame is rejected.
        """
        spec = self._by_id.get(msg.arbitration_id)
        if spec is None or msg.is_extended_id:
            raise ProtocolError(f"frame id {msg.arbitration_id:#x} is not in the protocol")
        data = bytes(msg.data)
        if len(data) != spec.length:
            raise DlcError(f"{spec.name}: DLC {len(data)}, expected {spec.length}")
        expected = e2e_crc(spec.data_id, data, spec.crc_index)
        if data[spec.crc_index] != expected:
            raise CrcError(f"{spec.name}: CRC {data[spec.crc_index]:#04x}, expected "
                           f"{expected:#04x}")
        try:
            values = spec.message.decode(data, decode_choices=False, scaling=True)
        except Exception as exc:  # cantools raises several types for a bad payload
            raise ProtocolError(f"{spec.name}: cannot decode: {exc}") from None
        for signal, lo, hi, tol in spec.ranges:
            v = float(values[signal])
            if not lo - tol <= v <= hi + tol:
                raise RangeError(f"{spec.name}.{signal}: {v:g} outside [{lo:g}, {hi:g}]")
        return spec.name, dict(values)

    @staticmethod
    def track_command(values: Mapping[str, float | int]) -> TrackCmdFrame:
        """TrackCmdFrame from decoded TRACK_CMD values."""
        return TrackCmdFrame(float(values["LeftSpeed"]), float(values["RightSpeed"]),
                            TrackMode(int(values["Mode"])), int(values["Counter"]))

    @staticmethod
    def heartbeat(values: Mapping[str, float | int]) -> Heartbeat:
        """Heartbeat from decoded CARRIER_HEARTBEAT values."""
        return Heartbeat(CarrierState(int(values["State"])), int(values["LinkErrors"]),
                         int(values["Counter"]))

    @staticmethod
    def ugv_status(values: Mapping[str, float | int], stamp: float = 0.0) -> UgvStatus:
        """UgvStatus from decoded UGV_STATUS values."""
        faults = Fault.NONE
        for bit, signal in FAULT_SIGNALS.items():
            if int(values[signal]):
                faults |= bit
        return UgvStatus(float(values["LeftSpeed"]), float(values["RightSpeed"]),
                         TrackMode(int(values["Mode"])), faults, float(values["Battery"]),
                         int(values["Counter"]), stamp,
                         bool(int(values.get("RearmRequired", 0))))

    @staticmethod
    def ugv_diag(values: Mapping[str, float | int], stamp: float = 0.0) -> UgvDiag:
        """UgvDiag from decoded UGV_DIAG values."""
        return UgvDiag(*(int(values[s]) for s in DIAG_SIGNALS), int(values["Counter"]), stamp)


def with_stamp(status: UgvStatus, stamp: float) -> UgvStatus:
    """Copy of ``status`` stamped with the receiver's clock ``stamp`` (s)."""
    return dataclasses.replace(status, stamp=stamp)
