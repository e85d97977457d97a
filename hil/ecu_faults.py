"""Fault injection between the CAN bus and the simulated UGV ECU.

A :class:`FaultInjector` sits on the ECU's receive path (and gates its transmit path during a
silent window). It can drop, delay (keeping each id's order unless told to reorder), duplicate
or corrupt received frames, freeze the alive counter of a message (a stuck sender: the frame is
re-encoded with the same counter and a *valid* CRC, so only the counter check can catch it), and
make the bus go silent in both directions for given time windows, or hold every received frame
back during a window and release them all at its end (the stale burst after an outage). Time is
the ECU's ``now`` (s), so injection is deterministic in a stepped simulation; randomness takes a
seed.
"""

from __future__ import annotations

import copy
import heapq
import itertools
import math
import threading
from collections import Counter
from dataclasses import dataclass, field
from typing import Any

import can
import numpy as np

from recovery.can.protocol import Protocol


@dataclass(frozen=True)
class FaultPlan:
    """What to inject. Probabilities are per received frame, in [0, 1].

    Args:
        drop: probability that a frame is lost.
        duplicate: probability that a frame arrives twice.
        corrupt: probability that one random bit of the payload flips.
        delay: probability that a frame is held back ``delay_s`` seconds.
        delay_s: the hold-back time, s.
        reorder: False (default): frames of one arbitration id keep their order, as on a CAN
            bus (one sender's transmit queue and the receiver's FIFO are first in, first out):
            a held-back frame holds back the frames of its id that come after it (head-of-line
            blocking), so a delay longer than the period delays its successors instead of
            letting them overtake it. True: each delayed frame is held on its own and later
            ones may overtake it (a reordering gateway; one CAN sender never does this, and
            the UGV cannot tell it from a second sender).
        stuck_counter: message names whose alive counter freezes at its first value.
        silent: time windows ``(t0, t1)`` (s, ECU clock) in which nothing is received or sent.
        hold: time windows ``(t0, t1)`` in which every received frame is queued, to arrive all
            at once at ``t1`` (a stale burst after an outage).
        ids: arbitration ids affected by drop/duplicate/corrupt/delay (None: all).
        seed: random seed.
    """

    drop: float = 0.0
    duplicate: float = 0.0
    corrupt: float = 0.0
    delay: float = 0.0
    delay_s: float = 0.0
    reorder: bool = False
    stuck_counter: frozenset[str] = field(default_factory=frozenset)
    silent: tuple[tuple[float, float], ...] = ()
    hold: tuple[tuple[float, float], ...] = ()
    ids: frozenset[int] | None = None
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("drop", "duplicate", "corrupt", "delay"):
            v = getattr(self, name)
            if not 0 <= v <= 1:
                raise ValueError(f"FaultPlan.{name}: probability must lie in [0, 1], got {v!r}")
        if not (math.isfinite(self.delay_s) and self.delay_s >= 0):
            raise ValueError(f"FaultPlan.delay_s: must be finite and >= 0, got {self.delay_s!r}")
        for name in ("silent", "hold"):
            for t0, t1 in getattr(self, name):
                if not t1 > t0:
                    raise ValueError(f"FaultPlan.{name}: window ({t0}, {t1}) must have t1 > t0")
        object.__setattr__(self, "stuck_counter", frozenset(self.stuck_counter))


class FaultInjector:
    """Applies a :class:`FaultPlan` to received frames (thread-safe)."""

    def __init__(self, plan: FaultPlan | None = None, protocol: Protocol | None = None) -> None:
        self.protocol = protocol or Protocol()
        self._lock = threading.Lock()
        self._held: list[tuple[float, int, can.Message]] = []
        self._seq = itertools.count()
        #: per arbitration id: frames still held, and the release time of the last one queued
        self._pending: Counter[int] = Counter()
        self._tail: dict[int, float] = {}
        self._stuck: dict[str, int] = {}
        #: injected faults by kind ("drop", "duplicate", "corrupt", "delay", "stuck", "silent",
        #: "hold")
        self.injected: Counter[str] = Counter()
        self.set_plan(plan or FaultPlan())

    def set_plan(self, plan: FaultPlan) -> None:
        """Replace the plan (e.g. mid-run); held frames stay held."""
        with self._lock:
            self.plan = plan
            self._rng = np.random.default_rng(plan.seed)
            self._stuck = {k: v for k, v in self._stuck.items() if k in plan.stuck_counter}

    def silent(self, now: float) -> bool:
        """Whether the bus is silent at ``now``."""
        return any(t0 <= now < t1 for t0, t1 in self.plan.silent)

    def receive(self, msg: can.Message, now: float) -> list[can.Message]:
        """Frames the ECU gets now in place of ``msg`` (zero, one or two)."""
        with self._lock:
            plan = self.plan
            if self.silent(now):
                self.injected["silent"] += 1
                return []
            for t0, t1 in plan.hold:
                if t0 <= now < t1:
                    self.injected["hold"] += 1
                    self._queue([msg], t1)
                    return []
            name = self.protocol.name_of(msg.arbitration_id)
            if name in plan.stuck_counter:
                msg = self._freeze_counter(name, msg)
            if plan.ids is not None and msg.arbitration_id not in plan.ids:
                return self._deliver([msg], now, now)
            rng = self._rng
            if plan.drop and rng.random() < plan.drop:
                self.injected["drop"] += 1
                return []
            if plan.corrupt and rng.random() < plan.corrupt:
                msg = _flip_bit(msg, rng)
                self.injected["corrupt"] += 1
            out = [msg]
            if plan.duplicate and rng.random() < plan.duplicate:
                self.injected["duplicate"] += 1
                out.append(copy.deepcopy(msg))
            release = now
            if plan.delay and rng.random() < plan.delay:
                self.injected["delay"] += 1
                release = now + plan.delay_s
            return self._deliver(out, release, now)

    def _deliver(self, msgs: list[can.Message], release: float, now: float) -> list[can.Message]:
        """``msgs`` now, or held until ``release`` (s) or, keeping the order of their id, until
        the frames of that id still held have gone (lock held)."""
        arb = msgs[0].arbitration_id
        if not self.plan.reorder and self._pending[arb]:
            release = max(release, self._tail[arb])     # behind its elders (head-of-line)
        elif release <= now:
            return msgs
        self._queue(msgs, release)
        return []

    def _queue(self, msgs: list[can.Message], release: float) -> None:
        """Hold ``msgs`` until ``release`` (s); equal release times keep the arrival order."""
        for m in msgs:
            heapq.heappush(self._held, (release, next(self._seq), m))
            self._pending[m.arbitration_id] += 1
            self._tail[m.arbitration_id] = max(release, self._tail.get(m.arbitration_id, release))

    def due(self, now: float) -> list[can.Message]:
        """Held-back frames whose delay has passed at ``now`` (in release order)."""
        out = []
        with self._lock:
            while self._held and self._held[0][0] <= now:
                m = heapq.heappop(self._held)[2]
                self._pending[m.arbitration_id] -= 1
                out.append(m)
        if out and self.silent(now):
            return []
        return out

    def next_due(self) -> float | None:
        """Release time of the next held frame (s), None if none is held."""
        with self._lock:
            return self._held[0][0] if self._held else None

    def _freeze_counter(self, name: str, msg: can.Message) -> can.Message:
        spec = self.protocol.db.get_message_by_name(name)
        try:
            values: dict[str, Any] = dict(spec.decode(bytes(msg.data), decode_choices=False))  # type: ignore[arg-type]
        except Exception:
            return msg
        counter = self._stuck.setdefault(name, int(values["Counter"]))
        if int(values["Counter"]) == counter:
            return msg
        self.injected["stuck"] += 1
        values.pop("CRC", None)
        values.pop("Counter", None)
        try:
            return self.protocol.encode(name, values, counter)
        except Exception:
            return msg


def _flip_bit(msg: can.Message, rng: np.random.Generator) -> can.Message:
    data = bytearray(msg.data)
    if not data:
        return msg
    bit = int(rng.integers(0, 8 * len(data)))
    data[bit // 8] ^= 1 << (bit % 8)
    out = copy.deepcopy(msg)
    out.data = data
    return out

