"""The carrier's re-arm policy: when to send CARRIER_REARM after a latched UGV fault.

The UGV latches WATCHDOG, E2E, RANGE and SECOND_SENDER (docs/can.md, "Re-arm"): they clear only
after the carrier has held STOP with clean frames for ``rearm_hold_s`` (0.5 s) and then sends
CARRIER_REARM (:meth:`CommandLink.request_rearm`). :class:`CommandLink` holds STOP by itself while
the UGV is latched; this class decides *when* to ask for the re-arm, so a carrier integrator and
the simulator use the same rules:

1. **Wait until the cause is gone.** Every tick with any of the following restarts the quiet
   timer (the reason is kept in :attr:`RearmPolicy.last_evidence` and logged when it changes):
   the link is not sending (ERROR, FAILED, CLOSED, a failed send), the system wants anything but
   STOP (never while it wants DRIVE), the link did not send STOP or its command is stale,
   UGV_STATUS or UGV_DIAG is stale (or UGV_DIAG was never received), the UGV reports a
   non-latched blocking fault (HEARTBEAT, CARRIER), a new latched fault appears, or UGV_DIAG
   shows new evidence: a new E2E error in its window (``WindowErrors`` rose), a new second-sender
   frame, a new out-of-range command (or one of those counters is saturated: no news can be
   seen there any more). The link's clock stepping back restarts it too.
2. **Re-arm after the quiet time, with a backoff.** Every attempt needs ``quiet_s`` (1 s) of
   quiet (>= 0.5 s, the UGV's own STOP hold); attempt *k + 1* (k = attempts in the last
   ``window_s`` = 60 s) also comes at least ``quiet_s * backoff**k`` after the previous one
   (defaults: 2 s, then 4 s).
3. **At most ``max_per_min`` attempts in any 60 s window.** A latch seen when that many
   attempts lie within the window is not re-armed: the policy gives up (:attr:`gave_up`) and
   stays so until :meth:`reset` (an operator's decision); the link keeps holding STOP and the
   supervisor HOLD. ``max_per_min`` = 0 disables the automatic re-arm.
4. An attempt the UGV does not grant (the link's request times out, e.g. the STOP hold was not
   clean yet) counts as an attempt; the policy then waits for a new quiet time.

Every attempt is logged (WARNING) with its reason and kept in :attr:`RearmPolicy.attempts` with
its outcome. Time is the link's (``LinkHealth.now``: the link clock in thread mode, the
``service`` times in manual mode); the policy reads no clock of its own.

Usage, once per control tick, after the command was handed to the link::

    policy = RearmPolicy(link, RearmParams.from_config(cfg.can))
    link.set_command(left, right, mode)
    policy.tick(mode)            # or policy.tick(mode, link.health(now)) in manual mode
"""

from __future__ import annotations

import enum
import logging
import math
from dataclasses import dataclass, replace
from typing import Any

from recovery.can.link import LinkHealth, LinkState
from recovery.can.protocol import BLOCKING_FAULTS, LATCHED_FAULTS, Fault, TrackMode

log = logging.getLogger(__name__)

#: UGV_DIAG counters that saturate (8 bits): at the limit, new evidence can't be seen
_SATURATED = 255


@dataclass(frozen=True)
class RearmParams:
    """Re-arm policy parameters (s, counts).

    Attributes:
        quiet_s: clean time before the first re-arm (config ``can.rearm_quiet_s``); >= 0.5 s,
            the UGV's STOP hold.
        max_per_min: attempts allowed in any ``window_s`` window (``can.rearm_max_per_min``);
            a latch beyond that gives up; 0 = never re-arm automatically.
        backoff: the least spacing after the previous attempt is ``quiet_s * backoff**k``, k
            attempts in the window (>= 1).
        window_s: the rate-limit window (60 s).
        status_max_age_s: UGV_STATUS older than this is no evidence of anything (not quiet).
        diag_max_age_s: UGV_DIAG (10 Hz) older than this is not quiet.
    """

    quiet_s: float = 1.0
    max_per_min: int = 3
    backoff: float = 2.0
    window_s: float = 60.0
    status_max_age_s: float = 0.25
    diag_max_age_s: float = 0.5

    def __post_init__(self) -> None:
        for name in ("quiet_s", "backoff", "window_s", "status_max_age_s", "diag_max_age_s"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"RearmParams.{name}: must be a finite number, got {v!r}")
        if not 0.5 <= self.quiet_s <= 60.0:
            raise ValueError(f"RearmParams.quiet_s: must lie in [0.5, 60] s (the UGV needs "
                             f"0.5 s of clean STOP), got {self.quiet_s!r}")
        if isinstance(self.max_per_min, bool) or not isinstance(self.max_per_min, int) \
                or not 0 <= self.max_per_min <= 10:
            raise ValueError(f"RearmParams.max_per_min: must be an integer in [0, 10], got "
                             f"{self.max_per_min!r}")
        if self.backoff < 1.0:
            raise ValueError(f"RearmParams.backoff: must be >= 1, got {self.backoff!r}")
        for name in ("window_s", "status_max_age_s", "diag_max_age_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"RearmParams.{name}: must be > 0, got {getattr(self, name)!r}")

    @classmethod
    def from_config(cls, can_config: Any, **kwargs: Any) -> RearmParams:
        """Parameters from ``CanConfig`` (``rearm_quiet_s``, ``rearm_max_per_min``)."""
        kwargs.setdefault("quiet_s", can_config.rearm_quiet_s)
        kwargs.setdefault("max_per_min", can_config.rearm_max_per_min)
        return cls(**kwargs)


class RearmState(enum.Enum):
    IDLE = "idle"          #: no latched UGV fault
    WAITING = "waiting"    #: latched; waiting for the cause to be gone (quiet time)
    PENDING = "pending"    #: request_rearm() called; waiting for the UGV to clear the latch
    GAVE_UP = "gave_up"    #: the limit was reached: holding until reset()


@dataclass(frozen=True)
class RearmAttempt:
    """One re-arm request: link time (s), its number in the window, the latched faults, why,
    and how it ended ("re-armed", "not granted: ...", None while pending)."""

    t: float
    number: int
    faults: Fault
    reason: str
    outcome: str | None = None

    def as_dict(self) -> dict[str, Any]:
        return {"t": round(self.t, 3), "number": self.number, "faults": repr(self.faults),
                "reason": self.reason, "outcome": self.outcome}


class RearmPolicy:
    """Decides when to call ``link.request_rearm()`` (see the module docstring).

    Args:
        link: a :class:`~recovery.can.link.CommandLink` (anything with ``health()`` and
            ``request_rearm()``).
        params: the policy (default :class:`RearmParams`).
    """

    def __init__(self, link: Any, params: RearmParams | None = None) -> None:
        self.link = link
        self.params = params or RearmParams()
        self.attempts: list[RearmAttempt] = []
        self.reset()

    def reset(self) -> None:
        """Start over (an operator's decision after a give-up): forget the attempts' window."""
        self.state = RearmState.IDLE
        self.window_start = len(self.attempts)   # attempts before a reset don't count
        self.waiting_for: str | None = None
        self.last_evidence: str | None = None     #: the latest reason the tick was not quiet
        self._quiet_since: float | None = None
        self._known_latched = Fault.NONE
        self._diag_seen: tuple[int, int, int] | None = None
        self._diag_stamp: float | None = None
        self._tx_errors: int | None = None
        self._last_now: float | None = None
        self._rearms_before: int | None = None

    @property
    def gave_up(self) -> bool:
        return self.state is RearmState.GAVE_UP

    def recent(self, now: float) -> list[RearmAttempt]:
        """Attempts within the rate-limit window before ``now`` (since the last reset)."""
        return [a for a in self.attempts[self.window_start:]
                if now - a.t < self.params.window_s]

    # ------------------------------------------------------------------ the tick
    def tick(self, wanted: TrackMode, health: LinkHealth | None = None) -> RearmAttempt | None:
        """One control tick: ``wanted`` is the mode the system commands now; ``health`` the
        link's (default ``link.health()``). Returns the attempt when this tick asked for the
        re-arm, else None."""
        h = self.link.health() if health is None else health
        now = h.now
        latched = h.ugv_latched
        evidence = self._evidence(h, TrackMode(wanted))
        if self.state is RearmState.PENDING:
            if not self._settle(h, latched):
                return None
        if not latched:
            if self.state is RearmState.WAITING:
                log.info("re-arm: the UGV reports no latched fault any more (cleared without "
                         "our re-arm)")
                self.state = RearmState.IDLE
            self._known_latched = Fault.NONE
            self._quiet_since = None
            return None
        if self.state is RearmState.GAVE_UP:
            return None
        if self.state is RearmState.IDLE:
            self.state = RearmState.WAITING
            self._quiet_since = None
            log.warning("re-arm: the UGV latched %r; holding STOP until the cause is gone",
                        latched)
        new = latched & ~self._known_latched
        if new and self._known_latched:
            evidence = evidence or f"new latched fault {new!r}"
        self._known_latched = latched
        recent = self.recent(now)
        p = self.params
        if len(recent) >= p.max_per_min:
            self.state = RearmState.GAVE_UP
            why = ("automatic re-arm disabled (can.rearm_max_per_min = 0)" if p.max_per_min == 0
                   else f"{len(recent)} re-arm(s) within {p.window_s:g} s and the UGV latched "
                   f"again")
            log.error("re-arm: giving up: %s (%r); holding STOP, the supervisor holds; "
                      "RearmPolicy.reset() to try again", why, latched)
            self.waiting_for = f"gave up: {why}"
            return None
        if evidence is not None:
            if evidence != self.last_evidence:
                log.info("re-arm: not quiet: %s", evidence)
            self.waiting_for = self.last_evidence = evidence
            self._quiet_since = None
            return None
        if self._quiet_since is None:
            self._quiet_since = now
            self.waiting_for = "quiet time"
        quiet = now - self._quiet_since
        if quiet < p.quiet_s - 1e-9:
            return None
        spacing = p.quiet_s * p.backoff ** len(recent) if recent else 0.0
        since = now - recent[-1].t if recent else math.inf
        if since < spacing - 1e-9:
            return None
        number = len(recent) + 1
        backoff = f", {since:.2f} s after the previous attempt (backoff {spacing:g} s)" \
            if recent else ""
        reason = (f"{latched!r} latched, {quiet:.2f} s quiet (needed {p.quiet_s:g} s){backoff}: "
                  f"link {h.state.value}, STOP wanted and sent, UGV_STATUS and UGV_DIAG fresh, "
                  f"no new E2E error, second-sender or range evidence; attempt {number} of "
                  f"{p.max_per_min} per {p.window_s:g} s")
        attempt = RearmAttempt(now, number, latched, reason)
        self._rearms_before = h.ugv_diag.rearms if h.ugv_diag is not None else None
        log.warning("re-arm: requesting CARRIER_REARM: %s", reason)
        self.link.request_rearm()
        self.attempts.append(attempt)
        self.state = RearmState.PENDING
        self.waiting_for = "the UGV's answer"
        self._quiet_since = None
        return attempt

    # ------------------------------------------------------------------ internals
    def _settle(self, h: LinkHealth, latched: Fault) -> bool:
        """PENDING: record the outcome once known; True when the tick goes on as usual."""
        if not latched and h.ugv_status is not None:
            self._finish("re-armed")
            log.info("re-arm: the UGV cleared %r", self.attempts[-1].faults)
            self.state = RearmState.IDLE
            return True
        if h.rearm_pending and h.state not in (LinkState.FAILED, LinkState.CLOSED):
            return False
        d = h.ugv_diag
        if d is not None and self._rearms_before is not None and d.rearms > self._rearms_before:
            why = "granted, but the UGV latched again at once"
        else:
            why = "not granted: the UGV still reports a latched fault" + (
                f" (UGV_DIAG.RearmRefused = {d.rearm_refused})" if d is not None else "")
        self._finish(why)
        log.warning("re-arm: %s", why)
        self.state = RearmState.WAITING
        self._quiet_since = None
        return True

    def _finish(self, outcome: str) -> None:
        self.attempts[-1] = replace(self.attempts[-1], outcome=outcome)

    def _evidence(self, h: LinkHealth, wanted: TrackMode) -> str | None:
        """Why this tick is not quiet (None: quiet); also tracks the counters."""
        p = self.params
        reasons: list[str] = []
        if self._last_now is not None and h.now < self._last_now:
            reasons.append(f"the link clock stepped back {self._last_now - h.now:.3f} s")
        self._last_now = h.now
        tx_errors, self._tx_errors = self._tx_errors, h.tx_errors
        if h.state in (LinkState.ERROR, LinkState.FAILED, LinkState.CLOSED):
            reasons.append(f"link {h.state.value}")
        elif h.consecutive_errors or (tx_errors is not None and h.tx_errors > tx_errors):
            reasons.append("a CAN send failed")
        if wanted is not TrackMode.STOP:
            reasons.append(f"the system wants {wanted.name}")
        if h.sent_mode is not TrackMode.STOP:
            reasons.append("the link did not send STOP")
        if h.command_stale:
            reasons.append("the command is stale")
        if h.ugv_status is None or h.status_age_s is None \
                or h.status_age_s > p.status_max_age_s:
            reasons.append("UGV_STATUS missing or stale")
        other = h.ugv_faults & BLOCKING_FAULTS & ~LATCHED_FAULTS
        if other:
            reasons.append(f"the UGV reports {other!r}")
        d = h.ugv_diag
        if d is None:
            reasons.append("no UGV_DIAG received")
        else:
            if h.now - d.stamp > p.diag_max_age_s:
                reasons.append("UGV_DIAG stale")
            if d.stamp != self._diag_stamp:          # a new UGV_DIAG frame
                before = self._diag_seen
                seen = (d.window_errors, d.second_sender, d.rejected_range)
                self._diag_seen, self._diag_stamp = seen, d.stamp
                if before is not None:
                    if d.window_errors > before[0]:
                        reasons.append(f"new E2E error on the UGV (WindowErrors "
                                       f"{d.window_errors})")
                    if d.second_sender > before[1]:
                        reasons.append(f"new second-sender evidence ({d.second_sender} frames)")
                    if d.rejected_range > before[2]:
                        reasons.append("a new out-of-range command")
            if _SATURATED in (d.second_sender, d.rejected_range):
                reasons.append("a UGV_DIAG evidence counter is saturated")
        return "; ".join(reasons) if reasons else None
