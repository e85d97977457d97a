"""CommandLink: the carrier's side of the CAN link to the UGV.

It sends the latest track command (TRACK_CMD) at a fixed rate (default 50 Hz) and the carrier
heartbeat (default 10 Hz) whatever the control loop's rate, replaces a command older than
``command_stale_s`` by STOP, reads UGV_STATUS (E2E checked), survives bus errors with bounded
retries and an error state the supervisor can read (:meth:`CommandLink.health`), and sends STOP
before it shuts down.

Two ways to run it (pick one per link):

* **thread mode** (HIL, the real vehicle): :meth:`CommandLink.start` starts a sender thread on
  the link's ``clock`` (default ``time.monotonic``) and reads UGV_STATUS through a
  ``can.Notifier``. Command stamps must then be on that clock (``stamp=None`` = now).
* **manual mode** (simulation, deterministic, faster than real time): never call ``start``;
  call :meth:`CommandLink.service` with the simulation time ``now`` (s) as often as you like;
  it drains received frames (``bus.recv(0)``) and sends whatever is due at ``now``. Stamps are
  simulation seconds.

The send loop is our own, not ``bus.send_periodic``: in python-can 4.6.1 a periodic task stops
for good after a single send error (see tests). A full virtual-bus receive queue makes ``send``
block; every send here has a timeout (``send_timeout_s``).

Safety rules (issue 14):

* **Stamps are clamped to the link's own clock.** A command's age is measured by the link
  (``clock`` in thread mode, the ``service`` times in manual mode) from when ``set_command`` was
  called: a caller stamp more than one command period ahead of the link's clock is replaced by
  the link's now (counted in ``stamps_clamped``), so a stamp far in the future cannot keep DRIVE
  alive after the control loop dies. Manual-mode time that steps back re-schedules the sends.
* **A dropped send is an ERROR at once** (``max_consecutive_errors`` = 1 by default): an
  exception from ``bus.send`` (CanError, bus-off, a full buffer) or a transport that reports it
  dropped the frame without raising (python-can-remote after its websocket closed, a bus in the
  ERROR state) makes :meth:`health` say ERROR with the reason.
* **Latched UGV faults hold the link**: while UGV_STATUS reports a latched fault (RearmRequired),
  TRACK_CMD goes out as STOP whatever the caller set. :meth:`request_rearm` then sends the
  explicit re-arm (CARRIER_REARM) until the UGV reports the latch cleared (see docs/can.md).
* ``set_command`` after ``close()`` raises.
"""

from __future__ import annotations

import enum
import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import can

from recovery.can.e2e import next_counter
from recovery.can.protocol import (
    BLOCKING_FAULTS,
    CARRIER_HEARTBEAT,
    CARRIER_REARM,
    LATCHED_FAULTS,
    TRACK_CMD,
    UGV_DIAG,
    UGV_STATUS,
    CarrierState,
    Fault,
    Protocol,
    ProtocolError,
    Rejection,
    TrackMode,
    UgvDiag,
    UgvStatus,
    signal_range,
    with_stamp,
)
from recovery.can.receiver import E2EReceiver

log = logging.getLogger(__name__)

TransmitCallback = Callable[[str, can.Message, float], None]


class LinkState(enum.Enum):
    """State of the link as the supervisor sees it."""

    STARTING = "starting"    #: running, no UGV_STATUS yet (within status_timeout_s of start)
    OK = "ok"                #: sending, UGV_STATUS fresh, no UGV fault
    DEGRADED = "degraded"    #: sending, but see ``reasons`` (stale status, UGV fault, errors)
    ERROR = "error"          #: max_consecutive_errors sends failed; retrying / reopening
    FAILED = "failed"        #: reopening gave up after max_reopen_attempts (terminal)
    CLOSED = "closed"        #: close() was called


@dataclass(frozen=True)
class LinkHealth:
    """Snapshot of the link at ``now`` (link clock, s)."""

    state: LinkState
    reasons: tuple[str, ...]
    now: float
    ugv_status: UgvStatus | None
    status_age_s: float | None
    sent_mode: TrackMode | None      #: mode of the last TRACK_CMD sent
    command_stale: bool              #: the last TRACK_CMD was a STOP replacing a stale command
    tx_frames: int
    tx_errors: int
    consecutive_errors: int
    reopen_attempts: int
    reopens: int
    rx_rejected: dict[str, int]      #: UGV_STATUS rejections by reason
    rx_errors: int
    last_error: str | None
    ugv_diag: UgvDiag | None = None  #: latest UGV_DIAG (the ECU's rejection counts)
    rearm_pending: bool = False      #: request_rearm() is sending CARRIER_REARM
    stamps_clamped: int = 0          #: caller stamps ahead of the link clock, clamped
    holding: bool = False            #: TRACK_CMD forced to STOP by a latched UGV fault

    @property
    def ok(self) -> bool:
        return self.state is LinkState.OK

    @property
    def ugv_faults(self) -> Fault:
        return self.ugv_status.faults if self.ugv_status is not None else Fault.NONE

    @property
    def ugv_latched(self) -> Fault:
        """Latched UGV faults (they need :meth:`CommandLink.request_rearm`)."""
        return self.ugv_faults & LATCHED_FAULTS


class _StatusListener(can.Listener):
    """Notifier listener; has ``on_error`` so the Notifier thread survives bus errors."""

    def __init__(self, link: CommandLink) -> None:
        self._link = link

    def on_message_received(self, msg: can.Message) -> None:
        try:
            self._link._on_frame(msg, self._link.clock())
        except Exception as exc:  # never let a bug kill the Notifier thread
            self._link._on_rx_error(exc)

    def on_error(self, exc: Exception) -> None:
        self._link._on_rx_error(exc)
        time.sleep(0.01)  # a dead bus raises at once on every recv: don't spin

    def stop(self) -> None:
        pass


class CommandLink:
    """Carrier-side CAN link (see the module docstring for thread vs manual mode).

    Args:
        bus: an open python-can bus (e.g. ``recovery.can.bus.open_bus_from_config``).
        protocol: the protocol (default: shipped DBC and ids).
        command_rate_hz, heartbeat_rate_hz: send rates (Hz).
        command_stale_s: a command older than this (s) is replaced by STOP.
        speed_max: largest accepted |track speed| (m/s); ``set_command`` refuses more.
        status_timeout_s: UGV_STATUS older than this makes the link DEGRADED.
        send_timeout_s: timeout of each ``bus.send`` (s), so a full queue never blocks.
        send_retries: immediate retries of one failed frame (bounded).
        max_consecutive_errors: this many failed frames in a row -> ERROR (and reopen);
            1 (default): the first dropped frame.
        reopen: optional ``() -> can.BusABC`` to reopen a bus that went away; tried every
            ``reopen_interval_s`` while in ERROR, at most ``max_reopen_attempts`` times in a row
            (then FAILED).
        counter_tolerance: UGV_STATUS alive-counter tolerance (max delta).
        stop_frames_on_close: STOP frames sent by ``close``.
        rearm_interval_s, rearm_timeout_s: :meth:`request_rearm` sends CARRIER_REARM every
            ``rearm_interval_s`` until the UGV reports the latch cleared or the timeout passes.
        clock: the link clock of thread mode (s).
        on_transmit: called with (message name, frame, now) after each successful send.
        own_bus: shut the bus down on close.
    """

    def __init__(self, bus: can.BusABC, protocol: Protocol | None = None, *,
                 command_rate_hz: float = 50.0, heartbeat_rate_hz: float = 10.0,
                 command_stale_s: float = 0.2, speed_max: float = 0.6,
                 status_timeout_s: float = 0.25, send_timeout_s: float = 0.01,
                 send_retries: int = 1, max_consecutive_errors: int = 1,
                 reopen: Callable[[], can.BusABC] | None = None,
                 reopen_interval_s: float = 0.5, max_reopen_attempts: int = 20,
                 counter_tolerance: int = 2, stop_frames_on_close: int = 3,
                 rearm_interval_s: float = 0.1, rearm_timeout_s: float = 2.0,
                 clock: Callable[[], float] = time.monotonic,
                 on_transmit: TransmitCallback | None = None, own_bus: bool = False) -> None:
        for name, value in (("command_rate_hz", command_rate_hz),
                            ("heartbeat_rate_hz", heartbeat_rate_hz),
                            ("command_stale_s", command_stale_s), ("speed_max", speed_max),
                            ("status_timeout_s", status_timeout_s),
                            ("send_timeout_s", send_timeout_s),
                            ("reopen_interval_s", reopen_interval_s),
                            ("rearm_interval_s", rearm_interval_s),
                            ("rearm_timeout_s", rearm_timeout_s)):
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"CommandLink: {name} must be finite and > 0, got {value!r}")
        if send_retries < 0 or max_consecutive_errors < 1 or max_reopen_attempts < 1 \
                or stop_frames_on_close < 0:
            raise ValueError("CommandLink: send_retries >= 0, max_consecutive_errors >= 1, "
                             "max_reopen_attempts >= 1, stop_frames_on_close >= 0 required")
        self.bus: can.BusABC | None = bus
        self.protocol = protocol or Protocol()
        lo, hi = signal_range(TRACK_CMD, "LeftSpeed")
        if speed_max > min(-lo, hi):
            raise ValueError(f"CommandLink: speed_max {speed_max} m/s exceeds the DBC's "
                             f"TRACK_CMD speed range [{lo:g}, {hi:g}] m/s")
        self.command_period = 1.0 / command_rate_hz
        self.heartbeat_period = 1.0 / heartbeat_rate_hz
        self.command_stale_s = command_stale_s
        self.speed_max = speed_max
        self.status_timeout_s = status_timeout_s
        self.send_timeout_s = send_timeout_s
        self.send_retries = send_retries
        self.max_consecutive_errors = max_consecutive_errors
        self.reopen = reopen
        self.reopen_interval_s = reopen_interval_s
        self.max_reopen_attempts = max_reopen_attempts
        self.stop_frames_on_close = stop_frames_on_close
        self.rearm_interval_s = rearm_interval_s
        self.rearm_timeout_s = rearm_timeout_s
        self.clock = clock
        self.on_transmit = on_transmit
        self.own_bus = own_bus

        self._lock = threading.RLock()
        self._send_lock = threading.Lock()
        self._receiver = E2EReceiver(self.protocol, [UGV_STATUS, UGV_DIAG], counter_tolerance)
        self._command: tuple[float, float, TrackMode, float] | None = None
        self._diag: UgvDiag | None = None
        self._rearm_counter = 0
        self._rearm_until: float | None = None
        self._rearm_requested = False
        self._rearm_base: int | None = None
        self._next_rearm: float | None = None
        self._holding = False
        self.stamps_clamped = 0
        self.clock_steps_back = 0
        self.rearms_sent = 0
        self._carrier_state = CarrierState.ACTIVE
        self._cmd_counter = 0
        self._hb_counter = 0
        self._next_cmd: float | None = None
        self._next_hb: float | None = None
        self._next_reopen: float | None = None
        self._started_at: float | None = None
        self._last_now = 0.0
        self._status: UgvStatus | None = None
        self._sent_mode: TrackMode | None = None
        self._command_stale = False
        self.stale_stops = 0
        self._tx_frames = 0
        self._tx_errors = 0
        self._consecutive = 0
        self._reopen_attempts = 0
        self._reopens = 0
        self._rx_errors = 0
        self._last_error: str | None = None
        self._terminal: LinkState | None = None
        self._thread: threading.Thread | None = None
        self._stop_event = threading.Event()
        self._notifier: can.Notifier | None = None
        self._notifier_owned = False
        self._listener = _StatusListener(self)

    @classmethod
    def from_config(cls, bus: can.BusABC, can_config: Any, limits: Any, **kwargs: Any
                    ) -> CommandLink:
        """Link with the rates, ids and stale age of ``CanConfig`` and ``LimitsConfig``."""
        kwargs.setdefault("command_rate_hz", can_config.command_rate_hz)
        kwargs.setdefault("heartbeat_rate_hz", can_config.heartbeat_rate_hz)
        kwargs.setdefault("command_stale_s", can_config.command_stale_s)
        kwargs.setdefault("speed_max", limits.track_speed_max)
        return cls(bus, Protocol.from_config(can_config), **kwargs)

    # ------------------------------------------------------------------ inputs
    def set_command(self, left: float, right: float, mode: TrackMode = TrackMode.DRIVE,
                    stamp: float | None = None) -> None:
        """Latest track command: speeds (m/s, forward positive), mode, stamp (link clock, s).

        The stamp only ever makes a command older: one more than a command period ahead of the
        link's clock is clamped to the link's now (see the module docstring).

        Raises:
            ValueError: non-finite values or |speed| > speed_max.
            RuntimeError: the link is closed.
        """
        if self._terminal is LinkState.CLOSED:
            raise RuntimeError("CommandLink.set_command: the link is closed (close() was "
                               "called); open a new link")
        mode = TrackMode(mode)
        for side, v in (("left", left), ("right", right)):
            if not math.isfinite(v):
                raise ValueError(f"set_command: {side} speed must be finite, got {v!r}")
            if abs(v) > self.speed_max + 1e-9:
                raise ValueError(f"set_command: |{side}| = {abs(v):.3f} m/s exceeds speed_max "
                                 f"{self.speed_max} m/s")
        with self._lock:
            if self._thread is not None:
                ref: float | None = self.clock()
            else:
                ref = self._last_now if self._started_at is not None else None
        stamp = (self.clock() if ref is None else ref) if stamp is None else float(stamp)
        if not math.isfinite(stamp):
            raise ValueError(f"set_command: stamp must be finite, got {stamp!r}")
        with self._lock:
            if ref is not None and stamp > ref + self.command_period:
                stamp = self._clamp(stamp, ref)
            self._command = (float(left), float(right), mode, stamp)

    def stop(self, stamp: float | None = None) -> None:
        """Command a controlled STOP (the UGV decelerates at its fault deceleration); after
        ``close()`` a no-op (close already sent STOP)."""
        if self._terminal is LinkState.CLOSED:
            return
        self.set_command(0.0, 0.0, TrackMode.STOP, stamp)

    def request_rearm(self) -> None:
        """Ask the UGV to clear its latched faults: CARRIER_REARM every ``rearm_interval_s``
        until UGV_STATUS shows no latched fault, at most ``rearm_timeout_s``.

        The UGV accepts it only after ``rearm_hold_s`` (0.5 s) of clean STOP frames; the link
        sends STOP by itself while the UGV reports a latched fault, so the hold is usually
        complete by the time this is called (else a later CARRIER_REARM of the series succeeds).
        One request gets at most one grant: the series also ends when UGV_DIAG's ``Rearms``
        count rises (a fault that latches again before the clear was seen is not re-armed by
        the same series). When to call it: :class:`recovery.can.rearm.RearmPolicy`.
        """
        with self._lock:
            if self._terminal is not None:
                raise RuntimeError(f"CommandLink.request_rearm: link is {self._terminal.value}")
            self._rearm_requested = True
            self._rearm_until = None
            self._next_rearm = None
            self._rearm_base = None if self._diag is None else self._diag.rearms

    def set_carrier_state(self, state: CarrierState) -> None:
        """State announced in the heartbeat (default ACTIVE; FAULT makes the UGV stop)."""
        with self._lock:
            self._carrier_state = CarrierState(state)

    # ------------------------------------------------------------------ outputs
    @property
    def ugv_status(self) -> UgvStatus | None:
        """Latest accepted UGV_STATUS (stamped with the link clock), None before the first."""
        with self._lock:
            return self._status

    @property
    def receiver(self) -> E2EReceiver:
        """The UGV_STATUS receiver (rejection counts)."""
        return self._receiver

    def health(self, now: float | None = None) -> LinkHealth:
        """Snapshot for the supervisor; ``now`` defaults to the clock (thread mode) or the last
        ``service`` time (manual mode)."""
        with self._lock:
            if now is None:
                now = self.clock() if self._thread is not None else self._last_now
            reasons: list[str] = []
            age = None if self._status is None else now - self._status.stamp
            if self._terminal is not None:
                state = self._terminal
            elif self._consecutive >= self.max_consecutive_errors:
                state = LinkState.ERROR
                reasons.append(f"{self._consecutive} send(s) failed in a row: {self._last_error}")
            else:
                if self._consecutive:
                    reasons.append(f"send errors: {self._last_error}")
                if self._status is None:
                    started = self._started_at if self._started_at is not None else now
                    if now - started > self.status_timeout_s:
                        reasons.append("no UGV_STATUS received")
                elif age is not None and age > self.status_timeout_s:
                    reasons.append(f"UGV_STATUS stale ({age * 1000:.0f} ms)")
                if self._status is not None and self._status.faults & LATCHED_FAULTS:
                    reasons.append(f"UGV fault latched (re-arm required): "
                                   f"{self._status.faults & LATCHED_FAULTS!r}; holding STOP")
                elif self._status is not None and self._status.faults & BLOCKING_FAULTS:
                    reasons.append(f"UGV fault: {self._status.faults!r}")
                if self._rearm_requested:
                    reasons.append("re-arm requested")
                if self._command_stale:
                    reasons.append("command stale: sending STOP")
                if reasons:
                    state = LinkState.DEGRADED
                elif self._status is None:
                    state = LinkState.STARTING
                else:
                    state = LinkState.OK
            rejected = {r.value: self._receiver.rejected(UGV_STATUS, r) for r in Rejection
                        if self._receiver.rejected(UGV_STATUS, r)}
            return LinkHealth(state, tuple(reasons), now, self._status, age, self._sent_mode,
                              self._command_stale, self._tx_frames, self._tx_errors,
                              self._consecutive, self._reopen_attempts, self._reopens, rejected,
                              self._rx_errors, self._last_error, self._diag,
                              self._rearm_requested, self.stamps_clamped, self._holding)

    # ------------------------------------------------------------------ running
    def start(self) -> CommandLink:
        """Thread mode: start the sender thread and the UGV_STATUS Notifier."""
        with self._lock:
            if self._terminal is not None:
                raise RuntimeError(f"CommandLink.start: link is {self._terminal.value}")
            if self._thread is not None:
                raise RuntimeError("CommandLink.start: already started")
            self._attach_notifier()
            self._stop_event.clear()
            self._thread = threading.Thread(target=self._run, name="CommandLink", daemon=True)
            self._thread.start()
        return self

    def service(self, now: float) -> None:
        """Manual mode: process received frames and send what is due at ``now`` (s)."""
        if self._thread is not None:
            raise RuntimeError("CommandLink.service: the link runs its own thread (start())")
        self._drain(now)
        self._service(now)

    def close(self) -> None:
        """Send STOP frames, stop the thread and the Notifier; idempotent."""
        with self._lock:
            if self._terminal is LinkState.CLOSED:
                return
            now = self.clock() if self._thread is not None else self._last_now
            self._command = (0.0, 0.0, TrackMode.STOP, now)
            self._rearm_requested = False
        if self._thread is not None:
            self._stop_event.set()
            self._thread.join(timeout=2.0)
        now = self.clock() if self._thread is not None else self._last_now
        with self._lock:
            self._command = (0.0, 0.0, TrackMode.STOP, now)
        if self._terminal is None and self.bus is not None:
            for _ in range(self.stop_frames_on_close):
                self._send_command(now)
        self._detach_notifier()
        with self._lock:
            self._thread = None
            self._terminal = LinkState.CLOSED
        if self.own_bus and self.bus is not None:
            try:
                self.bus.shutdown()
            except Exception as exc:  # closing anyway
                log.warning("bus shutdown failed: %s", exc)

    def __enter__(self) -> CommandLink:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ internals
    def _run(self) -> None:
        while not self._stop_event.is_set():
            now = self.clock()
            try:
                self._service(now)
            except Exception as exc:  # the send loop must never die silently
                log.exception("CommandLink loop error")
                with self._lock:
                    self._last_error = f"loop: {exc!r}"
            with self._lock:
                if self._terminal is not None:
                    return
                due = [t for t in (self._next_cmd, self._next_hb, self._next_reopen)
                       if t is not None]
            wait = (min(due) - self.clock()) if due else self.command_period
            if wait > 0:
                self._stop_event.wait(wait)

    def _service(self, now: float) -> None:
        with self._lock:
            if self._terminal is not None:
                self._last_now = now
                return
            if self._started_at is not None and now < self._last_now - self.command_period:
                self.clock_steps_back += 1
                log.warning("CommandLink: the clock stepped back %.3f s: re-scheduling",
                            self._last_now - now)
                self._next_cmd = self._next_hb = now
                self._next_rearm = None
            self._last_now = now
            if self._started_at is None:
                self._started_at = now
                self._next_cmd = now
                self._next_hb = now
            in_error = self._consecutive >= self.max_consecutive_errors
            reopen_due = (in_error and self.reopen is not None and
                          (self._next_reopen is None or now >= self._next_reopen))
        if reopen_due:
            self._try_reopen(now)
        with self._lock:
            next_cmd, next_hb = self._next_cmd, self._next_hb
            cmd_due = next_cmd is not None and now >= next_cmd
            if next_cmd is not None and cmd_due:
                self._next_cmd = _advance(next_cmd, self.command_period, now)
            hb_due = next_hb is not None and now >= next_hb
            if next_hb is not None and hb_due:
                self._next_hb = _advance(next_hb, self.heartbeat_period, now)
        if cmd_due:
            self._send_command(now)
        if hb_due:
            with self._lock:
                counter = self._hb_counter
                self._hb_counter = next_counter(counter)
                msg = self.protocol.encode_heartbeat(self._carrier_state, self._tx_errors,
                                                     counter)
            self._send(CARRIER_HEARTBEAT, msg, now)
        rearm = None
        with self._lock:
            if self._rearm_requested:
                latched = self._status is None or bool(self._status.latched
                                                       or self._status.rearm_required)
                if self._rearm_until is None:
                    self._rearm_until = now + self.rearm_timeout_s
                granted = (self._diag is not None and self._rearm_base is not None
                           and self._diag.rearms > self._rearm_base)
                if granted or (not latched and self.rearms_sent
                               and self._next_rearm is not None):
                    # done: the UGV cleared the latch, or granted this series' request (its
                    # UGV_DIAG.Rearms rose) and latched again since: no second grant from it
                    self._rearm_requested = False
                    log.info("CommandLink: the UGV re-armed%s",
                             "" if not latched else " (and reports a latched fault again)")
                elif now > self._rearm_until:
                    self._rearm_requested = False
                    self._last_error = "re-arm: the UGV still reports a latched fault after " \
                                       f"{self.rearm_timeout_s:g} s"
                    log.warning("CommandLink: %s", self._last_error)
                elif self._next_rearm is None or now >= self._next_rearm:
                    self._next_rearm = now + self.rearm_interval_s
                    counter = self._rearm_counter
                    self._rearm_counter = next_counter(counter)
                    rearm = self.protocol.encode_rearm(counter)
        if rearm is not None and self._send(CARRIER_REARM, rearm, now):
            with self._lock:
                self.rearms_sent += 1

    def _send_command(self, now: float) -> None:
        with self._lock:
            if self._command is None:
                left = right = 0.0
                mode = TrackMode.IDLE
                stale = False
            else:
                left, right, mode, stamp = self._command
                if stamp > now + self.command_period:      # ahead of the link clock: clamp
                    stamp = self._clamp(stamp, now)
                    self._command = (left, right, mode, stamp)
                stale = now - stamp > self.command_stale_s
            if stale:
                if not self._command_stale:
                    self.stale_stops += 1
                    log.warning("track command stale (%.0f ms): sending STOP",
                                (now - stamp) * 1000)
                left = right = 0.0
                mode = TrackMode.STOP
            self._command_stale = stale
            self._holding = self._status is not None and bool(
                self._status.latched or self._status.rearm_required)
            if self._holding:           # the UGV is latched: hold STOP until it re-arms
                left = right = 0.0
                mode = TrackMode.STOP
            counter = self._cmd_counter
            self._cmd_counter = next_counter(counter)
            try:
                msg = self.protocol.encode_track_cmd(left, right, mode, counter)
            except ProtocolError as exc:    # when in doubt, STOP (always encodable)
                self._tx_errors += 1
                self._consecutive = max(self._consecutive, self.max_consecutive_errors)
                self._last_error = f"encode TRACK_CMD ({left:g}, {right:g}): {exc}"
                log.error("CommandLink: %s; sending STOP", self._last_error)
                mode = TrackMode.STOP
                msg = self.protocol.encode_track_cmd(0.0, 0.0, mode, counter)
            self._sent_mode = mode
        self._send(TRACK_CMD, msg, now)

    def _clamp(self, stamp: float, ref: float) -> float:
        """A caller stamp ahead of the link clock (lock held): the link's now replaces it."""
        self.stamps_clamped += 1
        if self.stamps_clamped == 1 or self.stamps_clamped % 1000 == 0:
            log.warning("CommandLink: command stamp %.3f s is %.3f s ahead of the link clock; "
                        "clamped (%d so far)", stamp, stamp - ref, self.stamps_clamped)
        return ref

    def _send(self, name: str, msg: can.Message, now: float) -> bool:
        error: Exception | None = None
        with self._send_lock:
            bus = self.bus
            if bus is None:
                error = can.CanOperationError("no bus (reopen pending)")
            else:
                for _ in range(1 + self.send_retries):
                    try:
                        bus.send(msg, timeout=self.send_timeout_s)
                        dropped = transport_fault(bus)
                        error = None if dropped is None else can.CanOperationError(dropped)
                        if error is None:
                            break
                    except Exception as exc:  # CanError, OSError, a backend's own errors
                        error = exc
        with self._lock:
            if error is None:
                self._tx_frames += 1
                if self._consecutive:
                    log.info("CAN send recovered after %d failed frames", self._consecutive)
                self._consecutive = 0
                self._reopen_attempts = 0
                self._next_reopen = None
            else:
                self._tx_errors += 1
                self._consecutive += 1
                self._last_error = f"send {name}: {error!r}"
                if self._consecutive == self.max_consecutive_errors:
                    log.error("CAN link in ERROR: %s", self._last_error)
        if error is None and self.on_transmit is not None:
            self.on_transmit(name, msg, now)
        return error is None

    def _try_reopen(self, now: float) -> None:
        assert self.reopen is not None
        with self._lock:
            self._next_reopen = now + self.reopen_interval_s
            self._reopen_attempts += 1
            attempt = self._reopen_attempts
        self._detach_notifier()
        old = self.bus
        with self._send_lock:
            self.bus = None
        if old is not None:
            try:
                old.shutdown()
            except Exception as exc:
                log.debug("old bus shutdown: %s", exc)
        try:
            new = self.reopen()
        except Exception as exc:
            with self._lock:
                self._last_error = f"reopen {attempt}: {exc!r}"
                if attempt >= self.max_reopen_attempts:
                    self._terminal = LinkState.FAILED
                    log.error("CAN link FAILED after %d reopen attempts", attempt)
            return
        with self._send_lock:
            self.bus = new
        with self._lock:
            self._reopens += 1
            self._consecutive = 0
            self._receiver.reset_counter(UGV_STATUS)
            log.info("CAN bus reopened (attempt %d)", attempt)
            if self._thread is not None:  # thread mode reads UGV_STATUS through a Notifier
                self._attach_notifier()

    def _attach_notifier(self) -> None:
        bus = self.bus
        if bus is None:
            return
        existing = can.Notifier.find_instances(bus)
        if existing:  # a bus can't have two Notifiers: join the one it has
            self._notifier = existing[0]
            self._notifier.add_listener(self._listener)
            self._notifier_owned = False
        else:
            self._notifier = can.Notifier(bus, [self._listener], timeout=0.05)
            self._notifier_owned = True

    def _detach_notifier(self) -> None:
        notifier, self._notifier = self._notifier, None
        if notifier is None:
            return
        if self._notifier_owned:
            notifier.stop(timeout=1.0)
        else:
            try:
                notifier.remove_listener(self._listener)
            except ValueError:
                pass

    def _drain(self, now: float) -> None:
        bus = self.bus
        if bus is None:
            return
        for _ in range(1000):
            try:
                msg = bus.recv(0)
            except Exception as exc:
                self._on_rx_error(exc)
                return
            if msg is None:
                return
            self._on_frame(msg, now)

    def _on_frame(self, msg: can.Message, now: float) -> None:
        with self._lock:  # the receiver's counters are read by health() from other threads
            accepted = self._receiver.receive(msg)
            if accepted is None:
                return
            if accepted.name == UGV_DIAG:
                self._diag = self.protocol.ugv_diag(accepted.values, now)
                return
            self._status = with_stamp(self.protocol.ugv_status(accepted.values), now)

    def _on_rx_error(self, exc: Exception) -> None:
        with self._lock:
            self._rx_errors += 1
            self._last_error = f"receive: {exc!r}"


def transport_fault(bus: Any) -> str | None:
    """Why ``bus`` dropped the frame it just accepted without raising, or None.

    python-can-remote's ``RemoteBus.send`` drops frames silently once its websocket has closed;
    a bus in the ERROR state (bus-off, where the interface reports it) delivers nothing. Looks
    through simple wrappers (attributes ``inner``, ``bus``, ``_bus``).
    """
    for _ in range(4):
        if bus is None:
            return None
        ws = getattr(getattr(bus, "remote_protocol", None), "_ws", None)
        if ws is not None and getattr(ws, "closed", False):
            return "python-can-remote websocket closed: the frame was dropped"
        try:
            state = bus.state if isinstance(bus, can.BusABC) else None
        except Exception:  # an interface without state support
            state = None
        if state is can.BusState.ERROR:
            return "bus in the ERROR state (bus-off): the frame was dropped"
        inner = None
        for name in ("inner", "bus", "_bus"):
            candidate = getattr(bus, name, None)
            if isinstance(candidate, can.BusABC) and candidate is not bus:
                inner = candidate
                break
        bus = inner
    return None


def _advance(due: float, period: float, now: float) -> float:
    """Next send time after ``due``; skips missed slots instead of bursting."""
    nxt = due + period
    return nxt if nxt > now else now + period
