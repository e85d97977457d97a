"""The recovery state machine: which phase the recovery is in, and why it changed.

    CALIBRATE -> WAIT -> ACQUIRE -> APPROACH -> ENTER -> DOCKED
                                       ^          |
                                       |        RETRY (back out to staging) -> ABORT
    HOLD (stop and wait) from ACQUIRE/APPROACH/ENTER/RETRY when the track is lost for too long,
    the position uncertainty grows too large, or the CAN link or the UGV reports a fault; it goes
    back to where it came from when all of that clears.

Confirmation (ACQUIRE -> APPROACH): ``acquire_frames`` camera frames with an accepted detection
among the last ``acquire_frames + acquire_max_misses`` (``acquire_window``; an M-of-N rule, the
usual confirmation of a new track: a detector that misses a far UGV now and then still
confirms it, while scattered false detections do not; ``acquire_max_misses = 0`` asks for them
in a row, and it may not exceed ``acquire_frames``). Only frames after the supervisor last stood
in WAIT count: an acquisition broken off (back to WAIT) starts again from nothing. The frames
are counted by the caller (:attr:`SupervisorInput.recent_detections`, e.g. the system's frame
intake, which is told the supervisor's state at each tick and then counts only the frames since
the previous tick if it is WAIT or CALIBRATE); without that count the supervisor counts its own
ticks.

Time: the track counts as lost when the last detection is more than ``lost_timeout_s`` old; a
tick whose time is before the previous one's or before the last detection (a negative age: the
clock went back) holds, and counts as no detection, until the clock is past both again; so does
a ``clock_fault`` the caller reports (e.g. a run of camera frames dropped for bad time stamps).

The supervisor is pure logic: it sees one :class:`SupervisorInput` per control tick (times in
seconds, given by the caller) and decides the state; it never reads a clock and owns no vehicle
I/O. Every transition is logged with its reason and kept in :attr:`Supervisor.transitions`.
Only APPROACH, ENTER and RETRY let the vehicle move; every other state commands a stop.
"""

from __future__ import annotations

import enum
import logging
from collections import deque
from dataclasses import dataclass

from recovery.config import SupervisorConfig

log = logging.getLogger(__name__)


class State(enum.Enum):
    CALIBRATE = "CALIBRATE"
    WAIT = "WAIT"
    ACQUIRE = "ACQUIRE"
    APPROACH = "APPROACH"
    ENTER = "ENTER"
    DOCKED = "DOCKED"
    HOLD = "HOLD"
    RETRY = "RETRY"
    ABORT = "ABORT"

    @property
    def moving(self) -> bool:
        """Whether the vehicle may drive in this state."""
        return self in (State.APPROACH, State.ENTER, State.RETRY)


#: the states in which the detections counted toward confirming a new track are forgotten:
#: only frames after the supervisor last stood in one of them count (module docstring)
COUNT_RESTART_STATES = (State.CALIBRATE, State.WAIT)


@dataclass(frozen=True)
class SupervisorInput:
    """What the supervisor needs to know at one tick.

    Attributes:
        t: time, seconds.
        calibrated: the camera-to-world calibration exists.
        detected: a UGV detection was accepted this tick (fresh measurement).
        position_std: largest position standard deviation of the estimate (m); None without one.
        link_ok: the CAN link is healthy (no error state, commands going out).
        ugv_fault: the UGV reports a fault (watchdog, E2E, actuator).
        at_staging: the estimate is at the staging pose, aligned with the frame.
        docked: the estimate is on the frame within the docking tolerances, stopped.
        entry_fault: during entry the UGV left the corridor's tolerance (would hit a rail).
        guidance_ok: the guidance controller produced a plan (False: it stopped after repeated
            solver failures).
        recent_detections: camera frames with an accepted detection among the last
            :attr:`Supervisor.acquire_window` frames since the supervisor last stood in WAIT
            (0..acquire_window), counted per frame by the caller when frames and ticks run at
            different rates (the frame intake); None: the supervisor counts its own ticks with
            ``detected`` over that window.
        clock_fault: why the caller distrusts its time stamps (None: no fault); holds.
    """

    t: float
    calibrated: bool
    detected: bool
    position_std: float | None
    link_ok: bool = True
    ugv_fault: bool = False
    at_staging: bool = False
    docked: bool = False
    entry_fault: bool = False
    guidance_ok: bool = True
    recent_detections: int | None = None
    clock_fault: str | None = None


@dataclass(frozen=True)
class Transition:
    """One state change: time (s), from, to, and why."""

    t: float
    source: State
    target: State
    reason: str


class Supervisor:
    """The recovery state machine; see the module docstring for the states.

    Attributes:
        acquire_window: the frames (or, counting its own, ticks) over which ACQUIRE counts
            detections: ``acquire_frames + acquire_max_misses`` of ``config``.
    """

    def __init__(self, config: SupervisorConfig) -> None:
        self.config = config
        self.acquire_window = config.acquire_window
        self.transitions: list[Transition] = []
        self.reset()

    def reset(self, calibrated: bool = False) -> None:
        """Start over: CALIBRATE, or WAIT when a calibration already exists."""
        self.state = State.WAIT if calibrated else State.CALIBRATE
        self.retries = 0
        self._recent_ticks: deque[bool] = deque(maxlen=self.acquire_window)
        self._recent = 0
        self._last_detection_t: float | None = None
        self._last_t: float | None = None
        self._held_from: State | None = None

    def _go(self, t: float, target: State, reason: str) -> None:
        if target is self.state:
            return
        transition = Transition(t, self.state, target, reason)
        self.transitions.append(transition)
        log.info("%.2f s %s -> %s: %s", t, self.state.value, target.value, reason)
        self.state = target

    def _hold_reason(self, u: SupervisorInput, back: float | None) -> str | None:
        if back is not None:
            return f"clock went back {back:.3f} s"
        if u.clock_fault is not None:
            return u.clock_fault
        if not u.link_ok:
            return "CAN link fault"
        if u.ugv_fault:
            return "UGV reports a fault"
        if not u.guidance_ok:
            return "guidance stopped (repeated solver failures)"
        if self._last_detection_t is not None and (
                u.t - self._last_detection_t > self.config.lost_timeout_s):
            return f"track lost for {u.t - self._last_detection_t:.2f} s"
        if u.position_std is not None and u.position_std > self.config.max_position_std:
            return f"position std {u.position_std:.3f} m above {self.config.max_position_std} m"
        return None

    def _count_recent(self, u: SupervisorInput, detected: bool, clock_back: bool) -> None:
        """The detections among the last ``acquire_window`` frames since the last tick in
        WAIT (the caller's count, else this supervisor's ticks); a tick whose clock went back
        counts none, and starts the supervisor's own count over."""
        n = u.recent_detections
        if n is not None and not 0 <= n <= self.acquire_window:
            raise ValueError(f"recent_detections must lie in [0, acquire_window = "
                             f"{self.acquire_window}], got {n}")
        if clock_back or self.state in COUNT_RESTART_STATES:
            self._recent_ticks.clear()
        if clock_back:
            self._recent = 0
        elif n is not None:
            self._recent = n
        else:
            self._recent_ticks.append(detected)
            self._recent = sum(self._recent_ticks)

    def update(self, u: SupervisorInput) -> State:
        """Advance by one tick and return the new state."""
        back = None  # the clock went back: before the last tick or the last detection
        for ref in (self._last_t, self._last_detection_t):
            if ref is not None and u.t < ref - 1e-9:
                back = max(back or 0.0, ref - u.t)
        if back is None:
            self._last_t = u.t
            if u.detected:
                self._last_detection_t = u.t
        detected = u.detected and back is None
        self._count_recent(u, detected, back is not None)
        s = self.state
        if s is State.CALIBRATE:
            if u.calibrated:
                self._go(u.t, State.WAIT, "camera-to-world calibration available")
            return self.state
        if s in (State.DOCKED, State.ABORT):
            return s
        if s is State.WAIT:
            if detected:
                self._go(u.t, State.ACQUIRE, "UGV detected")
            return self.state
        hold = self._hold_reason(u, back)
        if s is State.HOLD:
            if hold is None and detected:
                resume = self._held_from or State.APPROACH
                self._go(u.t, resume, "fault cleared and UGV seen again")
            return self.state
        if hold is not None:
            if s is State.ACQUIRE:
                self._go(u.t, State.WAIT, hold)
            else:
                self._held_from = s
                self._go(u.t, State.HOLD, hold)
            return self.state
        if s is State.ACQUIRE:
            if self._recent >= self.config.acquire_frames:
                unit = "ticks" if u.recent_detections is None else "frames"
                self._go(u.t, State.APPROACH, f"detected in {self._recent} of the last "
                         f"{self.acquire_window} {unit}")
        elif s is State.APPROACH:
            if u.docked:
                self._go(u.t, State.DOCKED, "on the frame within tolerance")
            elif u.at_staging:
                self._go(u.t, State.ENTER, "at the staging pose, aligned with the frame")
        elif s is State.ENTER:
            if u.docked:
                self._go(u.t, State.DOCKED, "on the frame within tolerance")
            elif u.entry_fault:
                if self.retries >= self.config.max_retries:
                    self._go(u.t, State.ABORT, f"entry failed after {self.retries} retries")
                else:
                    self.retries += 1
                    self._go(u.t, State.RETRY, f"entry left the corridor (retry {self.retries})")
        elif s is State.RETRY:
            if u.at_staging:
                self._go(u.t, State.ENTER, "back at the staging pose")
        return self.state
