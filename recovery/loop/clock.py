"""Time discipline of the recovery loop: the control clock and the camera's frame stamps.

Two clocks meet in :class:`recovery.system.RecoverySystem`, and they must share one timebase
(seconds):

- the *control clock*: the times given to ``control`` (the threaded runner's clock, or the
  caller's ``now`` in ``step``). It is the caller's to keep sane: a non-finite time, or one
  before the previous control time, raises ValueError (:meth:`FrameClock.tick`).
- *frame stamps* (``perceive``, ``observe``, ``step``): they come from a camera, so a bad one is
  a sensor fault, not a programming error: the frame is dropped and counted
  (:attr:`FrameClock.dropped_frames`, by reason; the measurement string says why) and never
  raises: "stamp not finite"; "stamp not increasing" (not after the previous accepted frame: a
  camera clock that stepped back, a repeated frame); "stamp in the future" (more than
  ``max_future_s`` after the control clock). A tracker's own "too old" (older than
  ``max_measurement_age_s``) counts as a drop too. ``max_dropped_frames`` drops in a row make
  the supervisor HOLD (:attr:`FrameClock.fault` names the last cause) until a frame is accepted
  again; a control clock that goes back behind the supervisor's last tick or detection holds as
  well (negative age).
- ``step`` without ``now`` has only the frame stamp as its clock (:meth:`FrameClock.step_time`):
  an accepted stamp is also the control time, a dropped one leaves the control time where it
  was (the supervisor still holds after ``max_dropped_frames``). A forward jump then cannot be
  told from a real pause: it restarts the track (``max_gap_s`` of the tracker, no integration of
  the gap) and later frames of the old timebase are dropped as "not increasing", so the vehicle
  holds. Give ``now`` (a monotonic clock of your own) to have far-future stamps dropped instead.

Nothing here reads the wall clock. Not thread-safe by itself: the system calls it under its lock.
"""

from __future__ import annotations

import logging
import math
from typing import Any

from estimators.measurement import check_time

log = logging.getLogger(__name__)

#: Why a frame's stamp made it unusable (the measurement string of a dropped frame).
STAMP_DROPS = ("stamp not a number", "stamp not finite", "stamp not increasing",
               "stamp in the future")
#: The tracker's measurement string for a frame older than ``max_measurement_age_s``: a drop.
TOO_OLD = "too old"


class FrameClock:
    """The control clock (:attr:`now`, s), the latest accepted frame stamp (:attr:`t_frame`, s)
    and the dropped-frame counts.

    Args:
        max_future_s: a frame stamped more than this after the control clock is dropped (s).
        max_dropped_frames: this many frames dropped in a row make :attr:`fault` a reason.
    """

    def __init__(self, max_future_s: float, max_dropped_frames: int) -> None:
        if not (math.isfinite(max_future_s) and max_future_s > 0):
            raise ValueError(f"max_future_s must be finite and > 0, got {max_future_s}")
        if int(max_dropped_frames) < 1:
            raise ValueError(f"max_dropped_frames must be >= 1, got {max_dropped_frames}")
        self.max_future_s = float(max_future_s)
        self.max_dropped_frames = int(max_dropped_frames)
        self.now = -math.inf        #: the control clock: the latest control time (s)
        self.t_frame = -math.inf    #: stamp of the latest accepted frame (s)
        self.dropped_run = 0        #: frames dropped in a row (stamp or too old)
        self.drop_reason = ""
        #: frames dropped since the start, by reason (STAMP_DROPS, TOO_OLD)
        self.dropped_frames: dict[str, int] = {}

    def stamp_fault(self, t: Any, future_ref: float | None) -> str | None:
        """Why the frame stamp ``t`` is unusable, or None; ``future_ref``: the control time the
        stamp may lie at most ``max_future_s`` after (None or -inf: not checked)."""
        try:
            tf = float(t)
        except (TypeError, ValueError):
            return "stamp not a number"
        if not math.isfinite(tf):
            return "stamp not finite"
        if tf <= self.t_frame:
            return "stamp not increasing"
        if future_ref is not None and math.isfinite(future_ref) \
                and tf > future_ref + self.max_future_s:
            return "stamp in the future"
        return None

    def drop(self, reason: str) -> None:
        """Count a dropped frame (``reason``: one of STAMP_DROPS or TOO_OLD)."""
        self.dropped_frames[reason] = self.dropped_frames.get(reason, 0) + 1
        self.dropped_run += 1
        self.drop_reason = reason
        if self.dropped_run == self.max_dropped_frames:
            log.warning("%d camera frames in a row dropped (%s): HOLD until a frame is accepted",
                        self.dropped_run, reason)

    def accept(self, t: Any) -> float:
        """A frame stamped ``t`` (checked by :meth:`stamp_fault`) is used: ends a drop run."""
        self.t_frame = float(t)
        self.dropped_run = 0
        return self.t_frame

    @property
    def fault(self) -> str | None:
        """The supervisor's clock fault: why the frames are distrusted, or None."""
        if self.dropped_run >= self.max_dropped_frames:
            return f"{self.dropped_run} camera frames in a row dropped ({self.drop_reason})"
        return None

    def tick(self, t: Any) -> float:
        """Advance the control clock to ``t`` (s); ValueError if not finite or going back."""
        t = check_time(t, "control: t")
        if t < self.now:
            raise ValueError(f"control: t={t} is before the previous control time "
                             f"{self.now}; the control clock must be monotonic")
        self.now = t
        return t

    def step_time(self, t: Any, measurement: str) -> float:
        """The control time of a step without a clock of its own: the frame stamp ``t`` when
        the frame was accepted, the previous control time when it was dropped for its stamp."""
        return self.now if measurement in STAMP_DROPS else max(float(t), self.now)
