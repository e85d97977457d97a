"""The receiver state machine of one command stream (TRACK_CMD), after AUTOSAR E2E Profile 1's
state machine and panda's safety checks: a small core that knows nothing of buses or vehicles.

It takes, on an explicit clock (s):

* :meth:`CommandGuard.frame` for every frame that passed DLC, CRC and range (a decoded command
  with its alive counter), and
* :meth:`CommandGuard.error` for every frame that did not (CRC, DLC, range, undecodable),
* :meth:`CommandGuard.tick` as time passes,

and decides which commands take effect. What it does, and why:

* **Windowed error counter.** Every E2E error (CRC, DLC, a counter that repeats for the second
  time, jumps beyond ``max_delta`` or lies behind) is stamped; ``max_errors`` errors within the
  last ``window_s`` seconds latch **E2E**. Errors need not be in a row: a stream with every other
  frame bad faults just as a burst does. The first identical repeat of a frame (a duplicate, the
  same counter and the same command) is rejected but is no error: it cannot change what is
  applied.
* **Second sender.** The last accepted commands are kept by counter for ``history_s``. A frame
  whose counter repeats or lies behind one of them but carries a *different* command cannot come
  from the one sender: a second node sends TRACK_CMD with its own valid counter and CRC.
  This latches **SECOND_SENDER** at the first such frame. A counter that jumps ahead (beyond
  ``max_delta``) does not re-synchronise the stream at once: only if the next frame continues
  from it (a run of lost frames). If the old sequence goes on instead, the jump was a second
  stream; two such jumps within ``window_s`` latch SECOND_SENDER too.
* **Confirmation.** A DRIVE command takes effect when the next frame of the stream arrives in
  sequence, at least 3/4 of a period later, and nothing contradicted it in between; a frame behind
  the stream, an E2E error or second-sender evidence discards it, and a confirming frame that
  comes too early (a burst, a flood) confirms nothing (the newer frame waits instead). So a
  second sender, whose frames are always contradicted by the carrier's next frame, never gets
  one applied, nor does a burst of queued frames. STOP and IDLE take effect at once (when in
  doubt, stop). ``confirm=False`` applies DRIVE at once too.
* **Watchdog.** No command applied (or, while latched, no frame accepted) for ``watchdog_s``
  latches **WATCHDOG**. A burst of stale frames queued during an outage therefore cannot clear
  it: nothing but the re-arm does.
* **RANGE**: a frame with a value outside its DBC range latches RANGE.
* **Latched faults need the re-arm** (:meth:`rearm`): it succeeds only after valid TRACK_CMD
  frames with Mode = STOP, with no E2E error, no second-sender evidence and no gap longer than the
  watchdog, for ``rearm_hold_s`` seconds of *elapsed time* (a burst of frames in no time does not
  count). Then the latched faults clear, the error window empties and nothing is applied until
  the carrier's next commands.

While any fault is latched nothing is applied; the vehicle stops.

Limits, honestly: without a secret (AUTOSAR SecOC's MAC) no receiver can tell two senders apart
by content. A second sender at the nominal rate, in any phase and with any counter offset, never
gets a command applied and latches at its first or second frame (tests). One that sends faster
than the nominal rate and times its frames within the last quarter period before the carrier's
could get one command confirmed before the carrier's next frame latches SECOND_SENDER, i.e.
one command for at most one period.
"""

from __future__ import annotations

import math
from collections import Counter, deque
from dataclasses import dataclass, fields

from recovery.can.e2e import COUNTER_MODULO
from recovery.can.protocol import Fault, Rejection, TrackCmdFrame, TrackMode

#: faults this guard latches
GUARD_FAULTS = Fault.WATCHDOG | Fault.E2E | Fault.RANGE | Fault.SECOND_SENDER

#: a confirming frame must come at least this share of a period after the pending one
CONFIRM_GAP = 0.75

#: counts kept by the guard (also the UGV_DIAG signals)
COUNT_KEYS = ("crc", "dlc", "range", "counter", "second_sender", "rearm_refused", "rearms",
              "watchdog_trips", "discarded")


@dataclass(frozen=True)
class GuardParams:
    """Windows and limits; times in s.

    Args:
        period_s: nominal TRACK_CMD period (the history and gap checks scale with it).
        watchdog_s: no applied command for this long -> WATCHDOG.
        max_delta: largest accepted counter advance (2: one lost frame tolerated).
        window_s: the error window.
        max_errors: E2E errors within ``window_s`` that latch E2E.
        history_s: how long accepted commands are kept for the second-sender check (must stay
            below 16 periods, where the 4-bit counter wraps).
        rearm_hold_s: the STOP hold the re-arm needs (elapsed time).
        confirm: DRIVE takes effect on the next in-sequence frame (False: at once).
    """

    period_s: float = 0.02
    watchdog_s: float = 0.1
    max_delta: int = 2
    window_s: float = 1.0
    max_errors: int = 5
    history_s: float = 0.16
    rearm_hold_s: float = 0.5
    confirm: bool = True

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool):
                continue
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"GuardParams.{f.name}: must be finite and > 0, got {v!r}")
        if not 1 <= self.max_delta <= COUNTER_MODULO // 2:
            raise ValueError(f"GuardParams.max_delta: must lie in 1..8, got {self.max_delta!r}")
        if self.history_s >= 15 * self.period_s:
            raise ValueError("GuardParams.history_s: must be below 15 periods (counter wrap)")


@dataclass(frozen=True)
class Verdict:
    """What :meth:`CommandGuard.frame` made of one frame."""

    rejection: Rejection | None           #: None: accepted (applied now or pending)
    detail: str
    applied: tuple[TrackCmdFrame, ...]     #: commands that took effect with this frame


def _same(a: TrackCmdFrame, b: TrackCmdFrame) -> bool:
    return a.mode == b.mode and a.left == b.left and a.right == b.right


class CommandGuard:
    """E2E receiver state machine of one TRACK_CMD stream (see the module docstring).

    Not thread-safe: its owner (the ECU) holds its own lock around every call.
    """

    def __init__(self, params: GuardParams | None = None) -> None:
        self.params = params or GuardParams()
        self.faults = Fault.NONE
        self.counts: Counter[str] = Counter()
        self.applied: TrackCmdFrame | None = None
        self.applied_time: float | None = None
        self.last_watchdog_time: float | None = None
        self.last_detail = ""
        self._last: int | None = None
        self._repeats = 0
        self._pending: TrackCmdFrame | None = None
        self._pending_time = 0.0
        self._history: dict[int, tuple[TrackCmdFrame, float]] = {}
        self._errors: deque[float] = deque()
        self._anomalies: deque[float] = deque()
        # a jumped-to frame, not yet followed: (counter, command, time)
        self._candidate: tuple[int, TrackCmdFrame, float] | None = None
        self._watch_from: float | None = None
        self._last_good: float | None = None
        self._clean_since: float | None = None

    # ------------------------------------------------------------------ state
    @property
    def latched(self) -> Fault:
        return self.faults & GUARD_FAULTS

    @property
    def pending(self) -> TrackCmdFrame | None:
        return self._pending

    def window_errors(self, now: float) -> int:
        """E2E errors within the window ending at ``now``."""
        self._expire(now)
        return len(self._errors)

    def clean_for(self, now: float) -> float:
        """How long (s) the stream has been a clean STOP hold at ``now`` (0 if not)."""
        return 0.0 if self._clean_since is None else max(0.0, now - self._clean_since)

    # ------------------------------------------------------------------ inputs
    def error(self, now: float, reason: Rejection, detail: str = "") -> None:
        """A frame that failed DLC, CRC, range or decoding."""
        key = {Rejection.CRC: "crc", Rejection.RANGE: "range"}.get(reason, "dlc")
        self.counts[key] += 1
        if reason is Rejection.RANGE:
            self._latch(Fault.RANGE, now, f"out-of-range TRACK_CMD: {detail}")
        self._e2e_error(now, detail or reason.value)

    def frame(self, now: float, cmd: TrackCmdFrame) -> Verdict:
        """A frame that passed DLC, CRC and range: the alive counter and the command."""
        p = self.params
        self._expire(now)
        counter = cmd.counter % COUNTER_MODULO
        if self._last_good is not None and now - self._last_good > p.watchdog_s:
            self._clean_since = None   # a gap: the hold starts again
        if self._last is None:
            return self._accept(now, cmd, counter, lost=0)
        delta = (counter - self._last) % COUNTER_MODULO
        seen = self._history.get(counter)
        if delta == 0 or delta > COUNTER_MODULO // 2:
            if seen is not None and not _same(seen[0], cmd):
                return self._second_sender(now, cmd, delta)
            if delta == 0:
                self._repeats += 1
                if self._repeats > 1:   # a stuck sender, not a duplicate
                    self.counts["counter"] += 1
                    return self._reject(now, Rejection.REPEATED,
                                        f"counter {counter} repeated {self._repeats} times")
                return Verdict(Rejection.REPEATED, f"counter {counter}: duplicate", ())
            self.counts["counter"] += 1
            self._discard()
            return self._reject(now, Rejection.SEQUENCE,
                                f"counter {counter} behind {self._last} (late or replayed)")
        if delta > p.max_delta:
            cand = self._candidate
            if cand is not None and 1 <= (counter - cand[0]) % COUNTER_MODULO <= p.max_delta:
                # the jump is followed: frames were lost, the stream goes on from here; the
                # jumped-to frame waits for confirmation as any other, this one confirms it
                self._candidate = None
                self._discard()
                if cand[1].mode is TrackMode.DRIVE and not self.latched:
                    self._pending, self._pending_time = cand[1], cand[2]
                return self._accept(now, cmd, counter, lost=delta - 1)
            if cand is not None:
                self._jump_not_followed(now)
            self._candidate = (counter, cmd, now)
            self._history.setdefault(counter, (cmd, now))
            self.counts["counter"] += 1
            self._discard()
            return self._reject(now, Rejection.SEQUENCE, f"counter jumped {delta} to {counter}")
        if self._candidate is not None:   # the old sequence went on: the jump was another stream
            self._candidate = None
            self._jump_not_followed(now)
        return self._accept(now, cmd, counter, lost=delta - 1)

    def tick(self, now: float) -> None:
        """Watchdog and the hold's gap check at ``now``."""
        p = self.params
        self._expire(now)
        if self._last_good is not None and now - self._last_good > p.watchdog_s:
            self._clean_since = None
        if self._watch_from is not None and now - self._watch_from > p.watchdog_s \
                and not self.faults & Fault.WATCHDOG:
            self.counts["watchdog_trips"] += 1
            self.last_watchdog_time = now
            self._latch(Fault.WATCHDOG, now,
                        f"no command applied for {(now - self._watch_from) * 1000:.0f} ms")
            self._last = None         # the stream restarts after an outage
            self._repeats = 0
            self._candidate = None

    def rearm(self, now: float) -> tuple[bool, str]:
        """Clear the latched faults if the STOP hold is complete; (done, why not)."""
        if not self.latched:
            return True, "nothing latched"
        held = self.clean_for(now)
        if held < self.params.rearm_hold_s:
            self.counts["rearm_refused"] += 1
            why = ("no clean STOP hold" if self._clean_since is None else
                   f"STOP held {held * 1000:.0f} ms of {self.params.rearm_hold_s * 1000:.0f}")
            return False, why
        self.faults &= ~GUARD_FAULTS
        self._errors.clear()
        self._discard()
        self.applied = None
        self._watch_from = now
        self._clean_since = None
        self.counts["rearms"] += 1
        return True, ""

    # ------------------------------------------------------------------ internals
    def _accept(self, now: float, cmd: TrackCmdFrame, counter: int, lost: int) -> Verdict:
        self._last = counter
        self._repeats = 0
        self._history[counter] = (cmd, now)
        self._last_good = now
        if self.latched:
            if self._watch_from is None or not self.faults & Fault.WATCHDOG:
                self._watch_from = now
            if cmd.mode is TrackMode.STOP:
                if self._clean_since is None:
                    self._clean_since = now
            else:
                self._clean_since = None
            return Verdict(None, "latched: not applied", ())
        applied: list[TrackCmdFrame] = []
        if cmd.mode is not TrackMode.DRIVE or not self.params.confirm:
            self._pending = None
            applied.append(cmd)
        else:
            if self._pending is not None:
                if now - self._pending_time >= CONFIRM_GAP * self.params.period_s:
                    applied.append(self._pending)
                else:                    # too early to confirm anything: a burst or flood
                    self._discard()
            self._pending = cmd
            self._pending_time = now
            if self._watch_from is None:
                self._watch_from = now   # the watchdog runs from the first frame
        for c in applied:
            self.applied = c
            self.applied_time = now
            self._watch_from = now
        return Verdict(None, f"{lost} lost before" if lost else "", tuple(applied))

    def _jump_not_followed(self, now: float) -> None:
        self._anomalies.append(now)
        horizon = now - self.params.window_s
        while self._anomalies and self._anomalies[0] < horizon:
            self._anomalies.popleft()
        if len(self._anomalies) >= 2:
            self.counts["second_sender"] += 1
            self._latch(Fault.SECOND_SENDER, now,
                        "counter jumps the stream did not follow: a second TRACK_CMD sender")

    def _second_sender(self, now: float, cmd: TrackCmdFrame, delta: int) -> Verdict:
        self.counts["second_sender"] += 1
        self.counts["counter"] += 1
        self._discard()
        self._latch(Fault.SECOND_SENDER, now,
                    f"counter {cmd.counter} {'repeated' if delta == 0 else 'behind'} with a "
                    f"different command: a second TRACK_CMD sender")
        return self._reject(now, Rejection.REPEATED if delta == 0 else Rejection.SEQUENCE,
                            self.last_detail)

    def _reject(self, now: float, reason: Rejection, detail: str) -> Verdict:
        self._e2e_error(now, detail)
        return Verdict(reason, detail, ())

    def _e2e_error(self, now: float, detail: str) -> None:
        self._discard()
        self._clean_since = None
        self._errors.append(now)
        self._expire(now)
        if len(self._errors) >= self.params.max_errors:
            self._latch(Fault.E2E, now, f"{len(self._errors)} E2E errors within "
                                        f"{self.params.window_s:g} s (last: {detail})")

    def _latch(self, fault: Fault, now: float, detail: str) -> None:
        if not self.faults & fault:
            self.last_detail = detail
        self.faults |= fault
        self._discard()
        self._clean_since = None

    def _discard(self) -> None:
        if self._pending is not None:
            self.counts["discarded"] += 1
            self._pending = None

    def _expire(self, now: float) -> None:
        horizon = now - self.params.window_s
        while self._errors and self._errors[0] < horizon:
            self._errors.popleft()
        old = now - self.params.history_s
        for k in [k for k, (_, t) in self._history.items() if t < old]:
            del self._history[k]
