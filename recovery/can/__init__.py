"""The carrier <-> UGV CAN link: DBC protocol (cantools), E2E protection, CommandLink.

Public API::

    from recovery.can import (Protocol, TrackMode, CarrierState, Fault, UgvStatus, TrackCommand,
                              CommandLink, LinkState, LinkHealth, E2EReceiver, open_bus,
                              open_bus_from_config, crc8_sae_j1850)

See docs/can.md for the protocol table and how to bring up vcan0.
"""

from recovery.can.bus import BusUnavailable, open_bus, open_bus_from_config, socketcan_available
from recovery.can.e2e import CounterChecker, CounterStatus, crc8_sae_j1850, e2e_crc
from recovery.can.link import CommandLink, LinkHealth, LinkState
from recovery.can.protocol import (
    BLOCKING_FAULTS,
    CARRIER_HEARTBEAT,
    TRACK_CMD,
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
    TrackCommand,
    TrackMode,
    UgvStatus,
    dbc_path,
)
from recovery.can.receiver import Accepted, E2EReceiver

__all__ = [
    "Accepted", "BLOCKING_FAULTS", "BusUnavailable", "CARRIER_HEARTBEAT", "CarrierState",
    "CommandLink", "CounterChecker", "CounterStatus", "CrcError", "DlcError", "E2EReceiver",
    "Fault", "Heartbeat", "LinkHealth", "LinkState", "Protocol", "ProtocolError", "RangeError",
    "Rejection", "TRACK_CMD", "TrackCommand", "TrackMode", "UGV_STATUS", "UgvStatus",
    "crc8_sae_j1850", "dbc_path", "e2e_crc", "open_bus", "open_bus_from_config",
    "socketcan_available",
]
