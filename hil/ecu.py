"""The simulated UGV drive ECU: the UGV's side of the CAN link, for HIL tests and the demo.

It validates every frame (DLC, CRC-8 with data id, DBC ranges, alive counter), applies TRACK_CMD
set-points with the vehicle's speed limit and acceleration rate limit, hands them to the plant
(:class:`hil.plant.CrawlerPlant`, which adds the actuator lag and the dynamics), runs the
watchdog, and publishes UGV_STATUS at 50 Hz.

Safety behaviour (all times configurable in :class:`EcuParams`). TRACK_CMD goes through
:class:`recovery.can.guard.CommandGuard`, the E2E receiver state machine (see there):

* no TRACK_CMD applied for ``watchdog_s`` (100 ms = 5 frames at 50 Hz) -> WATCHDOG fault;
* ``e2e_max_errors`` E2E errors (CRC, DLC, counter) within the last ``e2e_window_s`` seconds,
  in a row or not -> E2E fault;
* a TRACK_CMD with a value outside its DBC range -> RANGE fault (the frame is never applied);
* a frame whose counter repeats or lies behind a recently accepted one with a different command
  (a second TRACK_CMD sender) -> SECOND_SENDER fault; a DRIVE command takes effect only when the
  next in-sequence frame confirms it, so the second sender's commands are never applied;
* no valid heartbeat for ``heartbeat_timeout_s`` -> HEARTBEAT fault; carrier state FAULT ->
  CARRIER fault. The ECU drives only after a first heartbeat;
* any of these: the set-points ramp to zero at ``fault_decel`` and the status mode is STOP.
  WATCHDOG / E2E / RANGE / SECOND_SENDER **latch** (UGV_STATUS.RearmRequired): only a valid
  CARRIER_REARM after ``rearm_hold_s`` of clean STOP frames (elapsed time) clears them, with
  the heartbeat fresh and not FAULT. HEARTBEAT / CARRIER clear when the heartbeat has been fresh
  and not FAULT for ``heartbeat_recover_s``.

UGV_STATUS goes out at ``status_rate_hz``; UGV_DIAG (the rejection counts) at ``diag_rate_hz``.

Two ways to run it:

* **thread mode** (HIL against wall-clock time): :meth:`UgvEcu.start` runs a thread that
  handles each frame as it arrives and ticks every ``1 / tick_hz`` s on ``clock``;
* **stepped mode** (simulation clock, deterministic, faster than real time): never call
  ``start``; call :meth:`UgvEcu.step` (``poll(now)`` then ``tick(now)``) with the simulation
  time. With ``step_plant=True`` (default) ``tick`` also advances the plant by the time since
  the last tick; a world that steps the plant itself passes ``step_plant=False``.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, fields

import can

from hil.ecu_faults import FaultInjector
from hil.plant import CrawlerPlant, PlantParams
from recovery.can.e2e import next_counter
from recovery.can.guard import CommandGuard, GuardParams
from recovery.can.protocol import (
    BLOCKING_FAULTS,
    CARRIER_HEARTBEAT,
    CARRIER_REARM,
    REARM_KEY,
    TRACK_CMD,
    CarrierState,
    Fault,
    Protocol,
    Rejection,
    TrackCmdFrame,
    TrackMode,
)
from recovery.can.receiver import E2EReceiver

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class EcuParams:
    """ECU behaviour. Speeds m/s, accelerations m/s^2, times s, rates Hz."""

    speed_max: float = 0.6
    accel_max: float = 0.8
    fault_decel: float = 2.5
    watchdog_s: float = 0.1
    heartbeat_timeout_s: float = 0.5
    heartbeat_recover_s: float = 0.25
    command_rate_hz: float = 50.0
    e2e_window_s: float = 1.0
    e2e_max_errors: int = 5
    rearm_hold_s: float = 0.5
    confirm_drive: bool = True
    status_rate_hz: float = 50.0
    diag_rate_hz: float = 10.0
    tick_hz: float = 200.0
    counter_tolerance: int = 2
    battery_low_pct: float = 20.0
    require_heartbeat: bool = True

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool):
                continue
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"EcuParams.{f.name}: must be finite and > 0, got {v!r}")
        if not 1 <= self.counter_tolerance <= 8:
            raise ValueError("EcuParams.counter_tolerance: must lie in 1..8")

    def guard_params(self) -> GuardParams:
        """The TRACK_CMD guard's windows and limits."""
        period = 1.0 / self.command_rate_hz
        return GuardParams(period_s=period, watchdog_s=self.watchdog_s,
                           max_delta=self.counter_tolerance, window_s=self.e2e_window_s,
                           max_errors=self.e2e_max_errors, history_s=min(8 * period, 0.16),
                           rearm_hold_s=self.rearm_hold_s, confirm=self.confirm_drive)

    @classmethod
    def from_config(cls, config, **overrides) -> EcuParams:
        """Limits and watchdog from ``recovery.config.Config``."""
        overrides.setdefault("speed_max", config.limits.track_speed_max)
        overrides.setdefault("accel_max", config.limits.track_accel_max)
        overrides.setdefault("watchdog_s", config.can.watchdog_s)
        overrides.setdefault("status_rate_hz", config.can.command_rate_hz)
        overrides.setdefault("command_rate_hz", config.can.command_rate_hz)
        return cls(**overrides)


@dataclass(frozen=True)
class EcuStats:
    """Snapshot of the ECU at ``now`` (ECU clock, s)."""

    now: float
    mode: TrackMode                  #: applied mode (as reported in UGV_STATUS)
    faults: Fault
    setpoints: tuple[float, float]   #: rate-limited set-points handed to the plant, m/s
    target: tuple[float, float]      #: what the set-points ramp towards, m/s
    command: TrackCmdFrame | None     #: last valid TRACK_CMD
    last_command_time: float | None
    accepted: dict[str, int]         #: accepted frames per message
    rejected: dict[str, int]         #: "MESSAGE/reason" -> count
    watchdog_trips: int
    last_watchdog_time: float | None  #: when the watchdog last tripped (ECU clock, s)
    status_sent: int
    tx_errors: int
    rx_errors: int
    latched: Fault = Fault.NONE           #: faults that need the re-arm
    window_errors: int = 0                #: TRACK_CMD E2E errors within the error window
    guard: dict[str, int] | None = None   #: the guard's counts (second_sender, rearms, ...)
    last_detail: str = ""                 #: why the first latched fault latched


CommandCallback = Callable[[TrackCmdFrame, float], None]


class UgvEcu:
    """Simulated UGV ECU (see module docstring for thread vs stepped mode).

    Args:
        bus: the ECU's python-can bus.
        plant: the simulated vehicle (default: a :class:`CrawlerPlant` with default params).
        params: ECU behaviour.
        protocol: ids and DBC (must match the carrier's).
        step_plant: ``tick`` advances the plant by the elapsed time.
        faults: optional fault injector on the receive path.
        on_command: called with (command, now) for every accepted TRACK_CMD (in sequence,
            before confirmation).
        on_apply: called with (command, now) for every TRACK_CMD that takes effect.
        clock: clock of thread mode (s).
    """

    def __init__(self, bus: can.BusABC, plant: CrawlerPlant | None = None,
                 params: EcuParams | None = None, protocol: Protocol | None = None, *,
                 step_plant: bool = True, faults: FaultInjector | None = None,
                 on_command: CommandCallback | None = None,
                 on_apply: CommandCallback | None = None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.bus = bus
        self.params = params or EcuParams()
        self.plant = plant or CrawlerPlant(PlantParams())
        self.protocol = protocol or Protocol()
        self.step_plant = step_plant
        self.faults = faults
        self.on_command = on_command
        self.on_apply = on_apply
        self.clock = clock
        self._receiver = E2EReceiver(self.protocol, [TRACK_CMD, CARRIER_HEARTBEAT, CARRIER_REARM],
                                     self.params.counter_tolerance,
                                     max_deltas={CARRIER_REARM: 14},
                                     unchecked_counters=[TRACK_CMD])
        self.guard = CommandGuard(self.params.guard_params())
        self._lock = threading.RLock()
        self._command: TrackCmdFrame | None = None
        self._last_hb_time: float | None = None
        self._hb_fresh_since: float | None = None
        self._carrier_ok_since: float | None = None
        self._carrier_state: CarrierState | None = None
        self._faults = Fault.NONE
        self._setpoints = [0.0, 0.0]
        self._target = (0.0, 0.0)
        self._mode = TrackMode.IDLE
        self._last_tick: float | None = None
        self._next_status: float | None = None
        self._next_diag: float | None = None
        self._status_counter = 0
        self._diag_counter = 0
        self._now = 0.0
        self.status_sent = 0
        self.tx_errors = 0
        self.rx_errors = 0
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()

    # ----------------------------------------------------------------- stepped mode
    def step(self, now: float) -> None:
        """Stepped mode: ``poll(now)`` then ``tick(now)``."""
        self.poll(now)
        self.tick(now)

    def poll(self, now: float) -> int:
        """Process every frame waiting on the bus (and released delayed ones); returns count.

        Held-back frames released by ``now`` go first: they were due before anything that is
        waiting on the bus now (the injector holds back the later frames of a delayed one's id
        unless its plan reorders).
        """
        n = 0
        if self.faults is not None:
            for m in self.faults.due(now):
                self._process(m, now)
                n += 1
        for _ in range(10000):
            try:
                msg = self.bus.recv(0)
            except Exception as exc:
                self._rx_error(exc)
                break
            if msg is None:
                break
            self.handle_frame(msg, now)
            n += 1
        return n

    def handle_frame(self, msg: can.Message, now: float) -> None:
        """One received frame at ``now`` (through the fault injector, if any)."""
        frames = [msg] if self.faults is None else self.faults.receive(msg, now)
        for m in frames:
            self._process(m, now)

    def tick(self, now: float) -> None:
        """Watchdog, ramps, plant, status at ``now`` (s); call at ``tick_hz`` or faster."""
        if not math.isfinite(now):
            raise ValueError(f"UgvEcu.tick: now must be finite, got {now!r}")
        if self.faults is not None:
            for m in self.faults.due(now):
                self._process(m, now)
        with self._lock:
            dt = 0.0 if self._last_tick is None else max(0.0, now - self._last_tick)
            self._last_tick = now
            self._now = now
            self._update_faults(now)
            self._update_setpoints(dt)
            self.plant.set_setpoints(*self._setpoints)
            if self.step_plant:
                self.plant.step(dt)
            frames = []
            if self._next_status is None or now >= self._next_status:
                self._next_status = _next_slot(self._next_status, now,
                                               1.0 / self.params.status_rate_hz)
                frames.append(self._status_frame())
            if self._next_diag is None or now >= self._next_diag:
                self._next_diag = _next_slot(self._next_diag, now,
                                             1.0 / self.params.diag_rate_hz)
                frames.append(self._diag_frame(now))
        for msg in frames:
            self._send_status(msg, now)

    # ----------------------------------------------------------------- thread mode
    def start(self) -> UgvEcu:
        """Thread mode: handle frames as they arrive, tick at ``tick_hz`` on ``clock``."""
        if self._thread is not None:
            raise RuntimeError("UgvEcu.start: already started")
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="UgvEcu", daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        """Stop the thread (if any); the bus stays open (its owner shuts it down)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None

    def __enter__(self) -> UgvEcu:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _run(self) -> None:
        period = 1.0 / self.params.tick_hz
        next_tick = self.clock()
        while not self._stop.is_set():
            wait = next_tick - self.clock()
            if self.faults is not None and (due := self.faults.next_due()) is not None:
                wait = min(wait, due - self.clock())
            try:
                msg = self.bus.recv(max(0.0, wait))
            except Exception as exc:
                self._rx_error(exc)
                time.sleep(0.01)
                msg = None
            now = self.clock()
            try:
                if msg is not None:
                    self.handle_frame(msg, now)
                if now >= next_tick:
                    self.tick(now)
                    next_tick += period
                    if next_tick <= now:
                        next_tick = now + period
                elif self.faults is not None:
                    for m in self.faults.due(now):
                        self._process(m, now)
            except Exception:  # keep the simulated vehicle alive, but say so
                log.exception("UgvEcu loop error")

    # ----------------------------------------------------------------- outputs
    @property
    def receiver(self) -> E2EReceiver:
        """The TRACK_CMD / heartbeat receiver (accepted and rejected counts)."""
        return self._receiver

    @property
    def fault_flags(self) -> Fault:
        with self._lock:
            return self._faults | self.guard.faults

    @property
    def mode(self) -> TrackMode:
        with self._lock:
            return self._mode

    @property
    def setpoints(self) -> tuple[float, float]:
        with self._lock:
            return self._setpoints[0], self._setpoints[1]

    @property
    def watchdog_trips(self) -> int:
        with self._lock:
            return self.guard.counts["watchdog_trips"]

    @property
    def last_watchdog_time(self) -> float | None:
        with self._lock:
            return self.guard.last_watchdog_time

    def stats(self) -> EcuStats:
        """Snapshot of the ECU's state and counters."""
        with self._lock:
            rejected = {f"{n}/{r.value}": c for (n, r), c in self._receiver.counts.items()}
            g = self.guard
            return EcuStats(self._now, self._mode, self._faults,
                            (self._setpoints[0], self._setpoints[1]), self._target,
                            self._command, g.applied_time, dict(self._receiver.accepted),
                            rejected, g.counts["watchdog_trips"], g.last_watchdog_time,
                            self.status_sent, self.tx_errors, self.rx_errors, g.latched,
                            g.window_errors(self._now), dict(g.counts), g.last_detail)

    def rejected(self, reason: Rejection | None = None, name: str = TRACK_CMD) -> int:
        """Rejected frames of ``name`` (default TRACK_CMD), optionally of one reason."""
        with self._lock:
            return self._receiver.rejected(name, reason)

    # ----------------------------------------------------------------- internals
    def _process(self, msg: can.Message, now: float) -> None:
        callbacks: list[tuple[CommandCallback, TrackCmdFrame]] = []
        with self._lock:
            accepted = self._receiver.receive(msg)
            if accepted is None:
                rej = self._receiver.last_rejection
                if rej is not None and rej[0] == TRACK_CMD:
                    if rej[1] is Rejection.RANGE and not self.guard.faults & Fault.RANGE:
                        log.warning("ECU: out-of-range TRACK_CMD rejected: %s", rej[2])
                    self._guard_event(lambda: self.guard.error(now, rej[1], rej[2]))
                return
            if accepted.name == TRACK_CMD:
                cmd = self.protocol.track_command(accepted.values)
                verdict = self._guard_event(lambda: self.guard.frame(now, cmd))
                if verdict.rejection is not None:
                    self._receiver.count(TRACK_CMD, verdict.rejection, verdict.detail)
                    return
                self._receiver.count_accepted(TRACK_CMD)
                if self.on_command is not None:
                    callbacks.append((self.on_command, cmd))
                for applied in verdict.applied:
                    self._command = applied
                    if self.on_apply is not None:
                        callbacks.append((self.on_apply, applied))
            elif accepted.name == CARRIER_REARM:
                self._rearm(accepted.values, now)
            else:
                hb = self.protocol.heartbeat(accepted.values)
                self._carrier_state = hb.state
                self._last_hb_time = now
        for callback, c in callbacks:
            callback(c, now)

    def _guard_event(self, event):
        """Run a guard call; log a newly latched fault (lock held)."""
        before = self.guard.latched
        out = event()
        new = self.guard.latched & ~before
        if new:
            self._command = None
            log.warning("ECU: %r latched: %s", new, self.guard.last_detail)
        return out

    def _rearm(self, values, now: float) -> None:
        """A CARRIER_REARM passed E2E (lock held): check the key and the conditions."""
        why = ""
        if int(values["Key"]) != REARM_KEY:
            why = f"bad key {int(values['Key']):#06x}"
            self.guard.counts["rearm_refused"] += 1
        elif self.params.require_heartbeat and (
                self._last_hb_time is None
                or now - self._last_hb_time > self.params.heartbeat_timeout_s
                or self._carrier_state is CarrierState.FAULT):
            why = "heartbeat missing, stale or FAULT"
            self.guard.counts["rearm_refused"] += 1
        else:
            latched = self.guard.latched
            done, why = self.guard.rearm(now)
            if done:
                if latched:
                    log.info("ECU: re-armed, %r cleared", latched)
                    self._command = None
                return
        log.warning("ECU: re-arm refused: %s", why)
        self._receiver.count(CARRIER_REARM, Rejection.REARM, why)

    def _update_faults(self, now: float) -> None:
        p = self.params
        self._guard_event(lambda: self.guard.tick(now))
        f = (self._faults & (Fault.HEARTBEAT | Fault.CARRIER)) | self.guard.faults
        if self._last_hb_time is not None:
            if now - self._last_hb_time > p.heartbeat_timeout_s:
                f |= Fault.HEARTBEAT
                self._hb_fresh_since = None
            else:
                if self._hb_fresh_since is None:
                    self._hb_fresh_since = now
                if now - self._hb_fresh_since >= p.heartbeat_recover_s:
                    f &= ~Fault.HEARTBEAT
        if self._carrier_state is CarrierState.FAULT:
            f |= Fault.CARRIER
            self._carrier_ok_since = None
        elif self._carrier_state is not None:
            if self._carrier_ok_since is None:
                self._carrier_ok_since = now
            if now - self._carrier_ok_since >= p.heartbeat_recover_s:
                f &= ~Fault.CARRIER
        if self.plant.battery_pct < p.battery_low_pct:
            f |= Fault.BATTERY_LOW
        else:
            f &= ~Fault.BATTERY_LOW
        self._faults = f

    def _update_setpoints(self, dt: float) -> None:
        p = self.params
        cmd = self._command
        heartbeat_ok = not p.require_heartbeat or self._last_hb_time is not None
        if self._faults & BLOCKING_FAULTS:
            target, rate, mode = (0.0, 0.0), p.fault_decel, TrackMode.STOP
        elif cmd is None or not heartbeat_ok or cmd.mode is TrackMode.IDLE:
            target, rate, mode = (0.0, 0.0), p.accel_max, TrackMode.IDLE
        elif cmd.mode is TrackMode.STOP:
            target, rate, mode = (0.0, 0.0), p.fault_decel, TrackMode.STOP
        else:
            clamp = p.speed_max
            target = (min(max(cmd.left, -clamp), clamp), min(max(cmd.right, -clamp), clamp))
            rate, mode = p.accel_max, TrackMode.DRIVE
        self._target = target
        self._mode = mode
        step = rate * dt
        for i in (0, 1):
            d = target[i] - self._setpoints[i]
            self._setpoints[i] += min(max(d, -step), step)

    def _status_frame(self) -> can.Message:
        left, right = self.plant.track_speeds
        counter = self._status_counter
        self._status_counter = next_counter(counter)
        battery = min(max(self.plant.battery_pct, 0.0), 100.0)
        return self.protocol.encode_status(_clip(left, 2.0), _clip(right, 2.0), self._mode,
                                           self._faults, battery, counter,
                                           rearm_required=bool(self.guard.latched))

    def _diag_frame(self, now: float) -> can.Message:
        counter = self._diag_counter
        self._diag_counter = next_counter(counter)
        c = self.guard.counts
        return self.protocol.encode_diag({
            "WindowErrors": self.guard.window_errors(now), "RejectedCrc": c["crc"],
            "RejectedCounter": c["counter"], "RejectedRange": c["range"],
            "RejectedDlc": c["dlc"], "SecondSender": c["second_sender"],
            "RearmRefused": c["rearm_refused"], "Rearms": c["rearms"]}, counter)

    def _send_status(self, msg: can.Message, now: float) -> None:
        if self.faults is not None and self.faults.silent(now):
            return
        try:
            self.bus.send(msg, timeout=0.01)
            with self._lock:
                self.status_sent += 1
        except Exception as exc:  # a dead bus must not stop the vehicle simulation
            with self._lock:
                self.tx_errors += 1
            log.debug("ECU status send failed: %s", exc)

    def _rx_error(self, exc: Exception) -> None:
        with self._lock:
            self.rx_errors += 1
        log.debug("ECU receive error: %s", exc)


def _next_slot(due: float | None, now: float, period: float) -> float:
    nxt = (now if due is None else due) + period
    return nxt if nxt > now else now + period


def _clip(v: float, limit: float) -> float:
    return min(max(v, -limit), limit)
