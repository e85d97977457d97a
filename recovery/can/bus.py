"""Open a python-can bus from (interface, channel, bitrate), e.g. from ``CanConfig``.

``virtual`` is in-process (every bus on the same channel in one process sees the others' frames;
a bus never sees its own). ``socketcan`` needs a Linux kernel with AF_CAN and the interface up
(``vcan0``: see docs/can.md). ``remote`` is python-can-remote's websocket bridge; its channel is
``ws://host:port/`` (hil.bus.serve_remote runs the server side). Any other python-can interface
name is passed through to ``can.Bus``. Configuration files of python-can (``~/.canrc``) are
ignored, so what the caller passes is what opens.

This module lives in ``recovery`` (not ``hil``) because the carrier opens its real bus with it;
``hil.bus`` re-exports it and adds the HIL helpers.
"""

from __future__ import annotations

import socket
from typing import Any

import can

VIRTUAL = "virtual"
SOCKETCAN = "socketcan"
REMOTE = "remote"


class BusUnavailable(RuntimeError):
    """The requested bus cannot be opened here; the message says why."""


def socketcan_available(channel: str | None = None) -> tuple[bool, str]:
    """Whether SocketCAN can be used here (and ``channel`` exists); (ok, reason if not)."""
    if not hasattr(socket, "AF_CAN"):
        return False, "this Python/OS has no socket.AF_CAN (SocketCAN needs Linux)"
    try:
        s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
    except OSError as exc:
        return False, f"the kernel has no AF_CAN (SocketCAN) support: {exc.strerror or exc}"
    try:
        if channel is not None:
            try:
                s.bind((channel,))
            except OSError as exc:
                return False, f"CAN interface {channel!r} is not available: " \
                              f"{exc.strerror or exc} (see docs/can.md to bring up vcan0)"
    finally:
        s.close()
    return True, ""


def open_bus(interface: str, channel: str, bitrate: int | None = None,
             **kwargs: Any) -> can.BusABC:
    """Open a python-can bus.

    Args:
        interface: python-can interface name (``virtual``, ``socketcan``, ``remote``, ...).
        channel: interface channel (virtual: any name; socketcan: ``vcan0``/``can0``;
            remote: ``ws://127.0.0.1:54701/``).
        bitrate: bit/s; ignored by ``virtual`` and ``socketcan`` (set on the host with
            ``ip link``), passed to the others.
        kwargs: extra interface arguments (e.g. ``rx_queue_size`` for virtual).

    Raises:
        ValueError: empty interface or channel, or a non-positive bitrate.
        BusUnavailable: the interface cannot be opened here (reason in the message).
    """
    if not interface:
        raise ValueError("open_bus: interface must be a python-can interface name, got ''")
    if not channel:
        raise ValueError(f"open_bus: channel must not be empty (interface {interface!r})")
    if bitrate is not None and bitrate <= 0:
        raise ValueError(f"open_bus: bitrate must be > 0, got {bitrate!r}")
    args: dict[str, Any] = dict(kwargs)
    if interface == SOCKETCAN:
        ok, reason = socketcan_available(channel)
        if not ok:
            raise BusUnavailable(f"socketcan {channel}: {reason}")
    elif interface == REMOTE:
        if "://" not in channel:
            channel = "ws://" + channel
        if bitrate is not None:
            args.setdefault("bitrate", bitrate)
    elif interface != VIRTUAL and bitrate is not None:
        args.setdefault("bitrate", bitrate)
    try:
        return can.Bus(channel=channel, interface=interface, ignore_config=True, **args)
    except (can.CanError, OSError, ImportError) as exc:
        raise BusUnavailable(f"cannot open {interface} bus {channel!r}: {exc}") from exc
    except Exception as exc:  # a backend's own error type (e.g. the remote bridge)
        if type(exc).__name__ in ("RemoteError", "WebsocketClosed", "ConnectionRefusedError"):
            raise BusUnavailable(f"cannot open {interface} bus {channel!r}: {exc}") from exc
        raise


def open_bus_from_config(can_config: Any, **overrides: Any) -> can.BusABC:
    """Open the bus a ``recovery.config.CanConfig`` names; ``overrides`` replace its fields
    (``interface``, ``channel``, ``bitrate``) or add interface arguments."""
    interface = overrides.pop("interface", can_config.interface)
    channel = overrides.pop("channel", can_config.channel)
    bitrate = overrides.pop("bitrate", can_config.bitrate)
    return open_bus(interface, channel, bitrate, **overrides)
