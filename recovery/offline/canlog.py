"""CAN logs of runs (real or HIL): record all traffic with python-can's writers, replay at
recorded timing.

The format follows the file suffix (python-can's ``can.Logger``): ``.log`` (candump -l, what
can-utils reads), ``.asc`` (Vector ASCII), ``.blf`` (Vector binary), ``.csv``. The recorder
listens on its *own* bus on the run's channel (a third party on the bus, like a CAN logger), so
it sees the carrier's and the ECU's frames alike.

A channel name whose trailing digits do not fit BLF's 16-bit channel field (e.g. a virtual
channel ``run-20261213``) is written as BLF's default channel 1 instead of failing every frame.

Durability: for the text formats (``.log``, ``.asc``, ``.csv``) every frame is flushed to the OS
as it is written (``flush_every=1``), so a run stopped abruptly, even a killed process, leaves
every frame the recorder had received in the file, each line complete. BLF compresses frames
into containers and writes its header statistics on ``stop``: a BLF file is complete only after
``stop`` (or leaving the ``with`` block, also on an exception); use ``.log`` where a hard kill is
possible.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import can

log = logging.getLogger(__name__)

TEXT_SUFFIXES = (".log", ".asc", ".csv")


class CanRecorder(can.Listener):
    """Writes every frame received on ``bus`` to ``path`` (format from the suffix).

    Args:
        bus: a bus dedicated to the recorder (it gets a Notifier of its own).
        path: output file; ``.log`` / ``.asc`` / ``.blf`` / ``.csv``.
        channel_name: channel written for each frame (default: the frame's own, e.g. the
            virtual channel name); candump/can-utils tools expect an interface name like
            ``vcan0`` or ``can0``.
        flush_every: flush text formats to the OS after this many frames (1 = every frame).
        own_bus: shut the bus down on ``stop``.
    """

    def __init__(self, bus: can.BusABC, path: str | Path, *, channel_name: str | None = None,
                 flush_every: int = 1, own_bus: bool = False) -> None:
        if flush_every < 1:
            raise ValueError(f"CanRecorder: flush_every must be >= 1, got {flush_every!r}")
        self.path = Path(path)
        self.bus = bus
        self.channel_name = channel_name
        self.flush_every = flush_every
        self.own_bus = own_bus
        self.count = 0
        self.errors = 0
        self._lock = threading.Lock()
        self._writer = can.Logger(str(self.path))
        self._text = self.path.suffix.lower() in TEXT_SUFFIXES
        self._blf = self.path.suffix.lower() == ".blf"
        self._notifier: can.Notifier | None = None
        self._stopped = False

    def start(self) -> CanRecorder:
        """Start recording (a Notifier thread on the recorder's bus)."""
        if self._notifier is None:
            self._notifier = can.Notifier(self.bus, [self], timeout=0.05)
        return self

    def on_message_received(self, msg: can.Message) -> None:
        with self._lock:
            if self._stopped:
                return
            channel = msg.channel if self.channel_name is None else self.channel_name
            if self._blf and not _blf_channel_ok(channel):
                channel = None  # BLF stores a uint16 channel; the writer's default (1) then
            if channel is not msg.channel:
                msg = can.Message(timestamp=msg.timestamp, arbitration_id=msg.arbitration_id,
                                  is_extended_id=msg.is_extended_id,
                                  is_remote_frame=msg.is_remote_frame,
                                  is_error_frame=msg.is_error_frame, dlc=msg.dlc,
                                  data=msg.data, is_rx=msg.is_rx, channel=channel)
            self._writer.on_message_received(msg)
            self.count += 1
            if self._text and self.count % self.flush_every == 0:
                file = getattr(self._writer, "file", None)
                if file is not None:
                    file.flush()

    def on_error(self, exc: Exception) -> None:
        self.errors += 1
        log.warning("CAN recorder receive error: %s", exc)

    def stop(self) -> None:
        """Stop and close the file (idempotent). Called by the Notifier on its stop too."""
        notifier, self._notifier = self._notifier, None
        if notifier is not None:
            notifier.stop(timeout=1.0)  # calls our stop() again: guarded below
        with self._lock:
            if self._stopped:
                return
            self._stopped = True
            self._writer.stop()
        if self.own_bus:
            self.bus.shutdown()

    def __enter__(self) -> CanRecorder:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


def _blf_channel_ok(channel: object) -> bool:
    """Whether python-can's BLF writer can store ``channel`` (it keeps the trailing digits of a
    name, plus one, as a uint16: a virtual channel like ``run-20260101`` would overflow)."""
    number = can.util.channel2int(channel)  # type: ignore[arg-type]
    return number is None or 0 <= number < 0xFFFF


def record(interface: str, channel: str, path: str | Path, **kwargs: Any) -> CanRecorder:
    """Open a recorder bus on (interface, channel) and start recording into ``path``."""
    from recovery.can.bus import open_bus

    bus = open_bus(interface, channel)
    return CanRecorder(bus, path, own_bus=True, **kwargs).start()


def read_log(path: str | Path) -> list[can.Message]:
    """All frames of a log file (any format python-can reads), in file order."""
    with can.LogReader(str(path)) as reader:
        return list(reader)


def iter_log(path: str | Path, realtime: bool = True, skip: float = 60.0
             ) -> Iterator[can.Message]:
    """Frames of a log; with ``realtime`` paced at their recorded timing (can.MessageSync),
    gaps longer than ``skip`` seconds shortened to ``skip``."""
    reader = can.LogReader(str(path))
    try:
        source = can.MessageSync(reader, timestamps=True, skip=skip) if realtime else reader
        yield from source
    finally:
        reader.stop()


def replay(path: str | Path, bus: can.BusABC, realtime: bool = True, skip: float = 60.0,
           send_timeout_s: float = 0.1) -> int:
    """Send every frame of a log onto ``bus`` (at recorded timing); returns the count."""
    n = 0
    for msg in iter_log(path, realtime=realtime, skip=skip):
        out = can.Message(arbitration_id=msg.arbitration_id, is_extended_id=msg.is_extended_id,
                          is_remote_frame=msg.is_remote_frame, dlc=msg.dlc, data=msg.data)
        bus.send(out, timeout=send_timeout_s)
        n += 1
    return n
