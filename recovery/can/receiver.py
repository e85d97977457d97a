"""Receiving side of the E2E protocol: DLC, CRC, range and alive-counter checks, counted.

One :class:`E2EReceiver` per node checks every frame of the protocol it is interested in; each
rejection is counted per message and reason (``counts``) and reported to an optional callback, so
HIL tests and the supervisor can see exactly what was thrown away. Frames of other ids are
ignored (``ignored`` count), not rejected.
"""

from __future__ import annotations

import logging
from collections import Counter
from collections.abc import Callable, Iterable
from dataclasses import dataclass

import can

from recovery.can.e2e import CounterChecker, CounterStatus
from recovery.can.protocol import Protocol, ProtocolError, Rejection

log = logging.getLogger(__name__)

RejectCallback = Callable[[str, Rejection, str], None]


@dataclass(frozen=True)
class Accepted:
    """A frame that passed every check: message name and decoded values."""

    name: str
    values: dict[str, float | int]
    lost_before: int  #: frames lost just before this one (counter advanced by more than 1)


class E2EReceiver:
    """Checks received frames of ``names`` (message names of ``protocol``).

    Args:
        protocol: the protocol (ids, DBC).
        names: messages this node consumes.
        max_delta: alive-counter tolerance (1..14; 2 tolerates one lost frame).
        on_reject: called with (message name, reason, detail) for every rejected frame.
        max_deltas: per-message tolerance overriding ``max_delta`` (e.g. 14 for a sporadic
            message, where only a repeat is an error).
        unchecked_counters: messages whose alive counter the caller checks itself (e.g. with
            :class:`recovery.can.guard.CommandGuard`): DLC, CRC and ranges are checked here, the
            counter is not, and ``accepted`` is not counted (the caller counts with
            :meth:`count_accepted` / :meth:`count`).
    """

    def __init__(self, protocol: Protocol, names: Iterable[str], max_delta: int = 2,
                 on_reject: RejectCallback | None = None,
                 max_deltas: dict[str, int] | None = None,
                 unchecked_counters: Iterable[str] = ()) -> None:
        self.protocol = protocol
        self.names = frozenset(names)
        self._ids = {protocol.frame_id(n) for n in self.names}
        deltas = dict(max_deltas or {})
        self._unchecked = frozenset(unchecked_counters)
        self._counters = {n: CounterChecker(deltas.get(n, max_delta)) for n in self.names
                          if n not in self._unchecked}
        self.on_reject = on_reject
        #: (message name, reason, detail) of the last rejection, None if the last frame passed
        self.last_rejection: tuple[str, Rejection, str] | None = None
        #: rejections per (message name, Rejection)
        self.counts: Counter[tuple[str, Rejection]] = Counter()
        #: accepted frames per message name
        self.accepted: Counter[str] = Counter()
        self.ignored = 0

    def rejected(self, name: str | None = None, reason: Rejection | None = None) -> int:
        """Number of rejected frames, optionally of one message and/or one reason."""
        return sum(c for (n, r), c in self.counts.items()
                   if (name is None or n == name) and (reason is None or r == reason))

    def reset_counter(self, name: str) -> None:
        """Forget the last alive counter of ``name`` (next frame accepted as initial)."""
        if name in self._counters:
            self._counters[name].reset()

    def count(self, name: str, reason: Rejection, detail: str) -> None:
        """Count a rejection decided by the caller (for ``unchecked_counters`` messages)."""
        self._reject(name, reason, detail)

    def count_accepted(self, name: str) -> None:
        """Count an acceptance decided by the caller."""
        self.accepted[name] += 1

    def receive(self, msg: can.Message) -> Accepted | None:
        """Check one frame; the decoded values if accepted, None if ignored or rejected."""
        if msg.arbitration_id not in self._ids or msg.is_extended_id or msg.is_error_frame \
                or msg.is_remote_frame:
            self.ignored += 1
            return None
        self.last_rejection = None
        name = self.protocol.name_of(msg.arbitration_id) or "?"
        try:
            name, values = self.protocol.decode(msg)
        except ProtocolError as exc:
            self._reject(name, exc.rejection, str(exc))
            return None
        if name in self._unchecked:
            return Accepted(name, values, 0)
        checker = self._counters[name]
        lost_before = checker.lost_frames
        status = checker.check(int(values["Counter"]))
        if status is CounterStatus.REPEATED:
            self._reject(name, Rejection.REPEATED, f"{name}: counter {values['Counter']} repeated")
            return None
        if status is CounterStatus.SEQUENCE:
            self._reject(name, Rejection.SEQUENCE,
                         f"{name}: counter jumped to {values['Counter']}")
            return None
        self.accepted[name] += 1
        return Accepted(name, values, checker.lost_frames - lost_before)

    def _reject(self, name: str, reason: Rejection, detail: str) -> None:
        self.counts[(name, reason)] += 1
        self.last_rejection = (name, reason, detail)
        log.debug("rejected %s: %s", reason.value, detail)
        if self.on_reject is not None:
            self.on_reject(name, reason, detail)
