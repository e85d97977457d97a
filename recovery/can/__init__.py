"""The carrier <-> UGV CAN link: DBC protocol (cantools), E2E protection, CommandLink.

Public API::

    from recovery.can import (Protocol, TrackMode, CarrierState, Fault, UgvStatus, TrackCmdFrame,
                              CommandLink, LinkState, LinkHealth, E2EReceiver, CommandGuard,
                              RearmPolicy, RearmParams, open_bus, open_bus_from_config,
                              crc8_sae_j1850)

See docs/can.md for the protocol table and how to bring up vcan0.
"""

from recovery.can.bus import BusUnavailable, open_bus, open_bus_from_config, socketcan_available
from recovery.can.e2e import CounterChecker, CounterStatus, crc8_sae_j1850, e2e_crc
from recovery.can.guard import CommandGuard, GuardParams
from recovery.can.link import CommandLink, LinkHealth, LinkState
from recovery.can.protocol import (
    BLOCKING_FAULTS,
    CARRIER_HEARTBEAT,
    CARRIER_REARM,
    LATCHED_FAULTS,
    REARM_KEY,
    TRACK_CMD,
    UGV_DIAG,
    UGV_STATUS,
    CarrierState,
    CrcError,
    DlcError,
    Fault,
    Heartbeat,
    Protocol,
    ProtocolError,
    RangeError,
    Rejection,
    TrackCmdFrame,
    TrackMode,
    UgvDiag,
    UgvStatus,
    dbc_path,
)
from recovery.can.rearm import RearmAttempt, RearmParams, RearmPolicy, RearmState
from recovery.can.receiver import Accepted, E2EReceiver

__all__ = [
    "Accepted", "BLOCKING_FAULTS", "BusUnavailable", "CARRIER_HEARTBEAT", "CARRIER_REARM",
    "CarrierState", "CommandGuard", "CommandLink", "CounterChecker", "CounterStatus",
    "CrcError", "DlcError", "E2EReceiver", "Fault", "GuardParams", "Heartbeat",
    "LATCHED_FAULTS", "LinkHealth", "LinkState", "Protocol", "ProtocolError", "REARM_KEY",
    "RangeError", "RearmAttempt", "RearmParams", "RearmPolicy", "RearmState", "Rejection",
    "TRACK_CMD", "TrackCmdFrame", "TrackMode", "UGV_DIAG",
    "UGV_STATUS", "UgvDiag", "UgvStatus", "crc8_sae_j1850", "dbc_path", "e2e_crc", "open_bus",
    "open_bus_from_config", "socketcan_available",
]
