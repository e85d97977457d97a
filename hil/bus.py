"""HIL buses: the bus factory (from ``recovery.can.bus``) and the cross-process bridge.

``open_bus(interface, channel, bitrate)`` opens any python-can interface; the default
``virtual`` joins carrier and ECU inside one process (separate threads). To put the ECU in its
own process without SocketCAN, the ECU process serves its virtual channel over websockets with
python-can-remote (:func:`serve_remote`), and the carrier opens
``open_bus("remote", "ws://127.0.0.1:PORT/")``. Everything stays on 127.0.0.1 by default.
"""

from __future__ import annotations

import logging
import socket
import threading
from typing import Any

from recovery.can.bus import (
    REMOTE,
    SOCKETCAN,
    VIRTUAL,
    BusUnavailable,
    open_bus,
    open_bus_from_config,
    socketcan_available,
)

log = logging.getLogger(__name__)

__all__ = ["REMOTE", "SOCKETCAN", "VIRTUAL", "BusUnavailable", "RemoteBridge", "free_port",
           "open_bus", "open_bus_from_config", "remote_url", "serve_remote",
           "socketcan_available"]


def remote_url(host: str, port: int) -> str:
    """Channel string of a python-can-remote server for ``open_bus("remote", ...)``."""
    return f"ws://{host}:{int(port)}/"


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port that is free on ``host`` right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


class RemoteBridge:
    """A python-can-remote server in a background thread, serving one local python-can bus.

    Every websocket client gets its own bus on (``interface``, ``channel``) inside this
    process, so with ``virtual`` the clients and any local virtual bus on that channel (the ECU)
    see each other's frames.
    """

    def __init__(self, interface: str = VIRTUAL, channel: str = "ugv-recovery",
                 host: str = "127.0.0.1", port: int = 0, **bus_kwargs: Any) -> None:
        from can_remote import RemoteServer

        config: dict[str, Any] = {"interface": interface, "channel": channel, **bus_kwargs}
        self._server = RemoteServer(host, port, **config)
        self.host = host
        self.port = int(self._server.server_address[1])
        self._thread = threading.Thread(target=self._server.serve_forever,
                                        kwargs={"poll_interval": 0.1}, name="RemoteBridge",
                                        daemon=True)
        self._thread.start()
        log.info("python-can-remote bridge for %s %s on %s", interface, channel, self.url)

    @property
    def url(self) -> str:
        """Channel string for the clients (``ws://host:port/``)."""
        return remote_url(self.host, self.port)

    def close(self) -> None:
        """Stop serving and close the listening socket."""
        self._server.shutdown()
        self._server.server_close()
        self._thread.join(timeout=2.0)

    def __enter__(self) -> RemoteBridge:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def serve_remote(interface: str = VIRTUAL, channel: str = "ugv-recovery",
                 host: str = "127.0.0.1", port: int = 0, **bus_kwargs: Any) -> RemoteBridge:
    """Start a :class:`RemoteBridge` (``port=0``: pick a free one; see ``.port``)."""
    return RemoteBridge(interface, channel, host, port, **bus_kwargs)
