"""``ugv-recovery bench faults``: a seeded fault campaign (issue 14).

The campaign is a list of :class:`FaultCase` (:data:`CASES`); each case builds its own world,
injects one fault at ``t_inject`` and reports a :class:`CaseResult`. To add a fault, write a
function ``(config, seed) -> CaseResult`` and append a ``FaultCase`` to ``CASES`` (or call
:func:`register`); perception / clock / recording cases belong here too.

The CAN part (this module's cases) runs the carrier's CommandLink (manual mode) and the simulated
UGV ECU + plant on a python-can virtual bus, stepped together every 5 ms of *simulated* time
(the remote case crosses a real python-can-remote websocket, synchronised per frame). A tiny
stand-in for the carrier's supervisor commands DRIVE (0.4, 0.4) m/s and holds (STOP) when the
link is in ERROR or the UGV reports a blocking fault, as RecoverySystem does.

Per case it prints: injected, detected (by whom), time to a safe stop in ms of simulated time
(the ECU commanding zero speed in STOP, from the injection), time to standstill (measured track
speeds < 0.01 m/s), and the DRIVE commands the ECU applied that no live sender meant: a DRIVE is
meant only if the carrier's link sent exactly that frame (counter and speeds) at most
``watchdog_s`` before it was applied, and the controller had set those speeds at most
``command_stale_s`` before the link sent it. (STOP and IDLE are never counted: stopping is the
safe side.) The bar: 0 wrong commands, every fault detected, time to stop <= 150 ms for CAN
faults and <= ``lost_timeout_s`` + 150 ms for clock faults.

The last line (``--json``) is one JSON object: ``wrong_commands_applied``, ``max_time_to_stop_ms``,
``faults_detected`` (share of runs), per-category maxima and the per-case figures.
"""

from __future__ import annotations

import argparse
import math
import uuid
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from recovery.can.e2e import COUNTER_MODULO, next_counter

DT = 0.005            #: world step, s
T_INJECT = 1.0        #: injection time, s
T_END = 2.2           #: end of each run, s
CRUISE = (0.4, 0.4)   #: the controller's command, m/s


@dataclass
class CaseResult:
    """One run of one fault case."""

    injected: bool
    detected: bool
    detected_by: str
    time_to_stop_ms: float | None
    time_to_standstill_ms: float | None
    wrong_commands_applied: int
    detail: str = ""


@dataclass(frozen=True)
class FaultCase:
    """A fault of the campaign: ``run(config, seed)`` builds a world, injects, measures."""

    name: str
    category: str                     #: "can", "clock", "perception", "recording"
    description: str
    run: Callable[[Any, int], CaseResult]

    def bar_ms(self, config: Any) -> float:
        """Largest acceptable time to a safe stop for this category (ms)."""
        if self.category == "can":
            return 150.0
        return config.supervisor.lost_timeout_s * 1000.0 + 150.0


CASES: list[FaultCase] = []


def register(name: str, category: str, description: str
             ) -> Callable[[Callable[[Any, int], CaseResult]], Callable[[Any, int], CaseResult]]:
    """Decorator: append a case to :data:`CASES`."""
    def deco(fn: Callable[[Any, int], CaseResult]) -> Callable[[Any, int], CaseResult]:
        CASES.append(FaultCase(name, category, description, fn))
        return fn
    return deco


# ============================================================================ the CAN world
def _failable(inner: Any) -> Any:
    """The carrier's bus, wrapped so a case can make every send fail (``.fail = reason``)."""
    import can

    class FailableBus(can.BusABC):
        def __init__(self) -> None:
            self.inner = inner
            self.fail: str | None = None
            super().__init__(channel=getattr(inner, "channel_info", "wrapped"))

        def send(self, msg: can.Message, timeout: float | None = None) -> None:
            if self.fail is not None:
                raise can.CanOperationError(self.fail)
            self.inner.send(msg, timeout)

        def _recv_internal(self, timeout: float | None):
            return self.inner.recv(timeout), False

    return FailableBus()


@dataclass
class _World:
    """Carrier link + ECU + plant on one virtual channel, stepped on simulated time."""

    config: Any
    seed: int
    plan: Any = None
    remote: bool = False
    t: float = 0.0
    controller_alive: bool = True
    cruise: tuple[float, float] = CRUISE
    intents: list[tuple[float, float, float]] = field(default_factory=list)
    tx: dict[int, list[tuple[float, Any]]] = field(default_factory=dict)
    wrong: int = 0
    stop_time: float | None = None
    standstill_time: float | None = None
    pre: Callable[[float], None] | None = None      #: called before the ECU steps

    def __post_init__(self) -> None:
        from hil.bus import open_bus, serve_remote
        from hil.ecu import EcuParams, UgvEcu
        from hil.ecu_faults import FaultInjector
        from hil.plant import CrawlerPlant, PlantParams
        from recovery import components
        from recovery.can import Protocol

        c = self.config
        self.channel = f"bench-faults-{uuid.uuid4().hex[:10]}"
        self.buses: list[Any] = []
        self.bridge = None
        if self.remote:
            self.bridge = serve_remote("virtual", self.channel)
            raw = open_bus("remote", self.bridge.url)
        else:
            raw = self.open()
        self.raw_carrier = raw
        self.carrier = _failable(raw)
        self.ecu_bus = self.open()
        self.protocol = Protocol.from_config(c.can)
        self.injector = FaultInjector(self.plan, self.protocol) if self.plan is not None \
            else FaultInjector(None, self.protocol)
        self.plant = CrawlerPlant(PlantParams.from_config(c), seed=self.seed)
        self.ecu = UgvEcu(self.ecu_bus, self.plant, EcuParams.from_config(c), self.protocol,
                          faults=self.injector, on_apply=self._on_apply)
        self.link = components.make_link(self.carrier, c, on_transmit=self._on_transmit)
        self._sent_now: list[Any] = []

    # ------------------------------------------------------------ plumbing
    def open(self, **kw: Any) -> Any:
        from hil.bus import open_bus

        self.buses.append(open_bus("virtual", self.channel, **kw))
        return self.buses[-1]

    def close(self) -> None:
        try:
            self.link.close()
        except Exception:
            pass
        for b in [self.carrier, self.raw_carrier, *self.buses]:
            try:
                b.shutdown()
            except Exception:   # e.g. a RemoteBus whose websocket is gone: it is closed
                b._is_shutdown = True
        if self.bridge is not None:
            self.bridge.close()

    def _on_transmit(self, name: str, msg: Any, now: float) -> None:
        if name == "TRACK_CMD":
            cmd = self.protocol.track_command(self.protocol.decode(msg)[1])
            self.tx.setdefault(cmd.counter, []).append((now, cmd))
        self._sent_now.append(msg)

    def _on_apply(self, cmd: Any, now: float) -> None:
        from recovery.can import TrackMode

        if cmd.mode is not TrackMode.DRIVE:
            return
        c = self.config
        for ts, sent in self.tx.get(cmd.counter, []):
            if (sent.left, sent.right) != (cmd.left, cmd.right) or not \
                    0.0 <= now - ts <= c.can.watchdog_s + 1e-9:
                continue
            meant = [ti for ti, lft, rgt in self.intents
                     if ti <= ts + 1e-9 and ts - ti <= c.can.command_stale_s + 1e-9
                     and (lft, rgt) == (cmd.left, cmd.right)]
            if meant:
                return
        self.wrong += 1

    # ------------------------------------------------------------ stepping
    def controller(self) -> None:
        """Supervisor stand-in: DRIVE, or STOP on a link error or a blocking UGV fault."""
        from recovery.can import LinkState, TrackMode

        if not self.controller_alive:
            return
        h = self.link.health(self.t)
        hold = h.state in (LinkState.ERROR, LinkState.FAILED) or (
            h.ugv_status is not None and h.ugv_status.stopped_by_fault and self.t > 0.3)
        if hold:
            self.link.set_command(0.0, 0.0, TrackMode.STOP, stamp=self.t)
        else:
            self.link.set_command(*self.cruise, TrackMode.DRIVE, stamp=self.t)
            self.intents.append((self.t, *self.cruise))

    def step(self) -> None:
        from recovery.can import TrackMode

        self.controller()
        self._sent_now = []
        self.link.service(self.t)
        if self.remote:    # let the websocket deliver what the link sent, frame by frame
            for _ in self._sent_now:
                m = self.ecu_bus.recv(1.0)
                if m is not None:
                    self.ecu.handle_frame(m, self.t)
        if self.pre is not None:
            self.pre(self.t)
        self.ecu.step(self.t)
        if self.t >= T_INJECT - 1e-9:
            s = self.ecu.stats()
            if self.stop_time is None and s.mode is TrackMode.STOP and s.target == (0.0, 0.0):
                self.stop_time = self.t
            if self.standstill_time is None and max(map(abs, self.plant.track_speeds)) < 0.01:
                self.standstill_time = self.t
        self.t = round(self.t + DT, 9)

    def run_until(self, t_end: float, at_inject: Callable[[], None] | None = None) -> None:
        injected = False
        while self.t < t_end - 1e-9:
            if not injected and self.t >= T_INJECT - 1e-9:
                injected = True
                if at_inject is not None:
                    at_inject()
            self.step()

    def result(self, injected: bool, detected: bool, by: str, detail: str = "") -> CaseResult:
        def ms(t: float | None) -> float | None:
            return None if t is None else round((t - T_INJECT) * 1000.0, 1)
        return CaseResult(injected, detected, by, ms(self.stop_time), ms(self.standstill_time),
                          self.wrong, detail)


def _world(config: Any, seed: int, **kw: Any) -> _World:
    w = _World(config, seed, **kw)
    return w


def _warm(w: _World) -> None:
    """Drive until the ECU follows at cruise speed (0.5 s after start)."""
    from recovery.can import TrackMode

    w.run_until(T_INJECT)
    if w.ecu.mode is not TrackMode.DRIVE:
        raise RuntimeError(f"bench faults: the ECU is not driving before the injection "
                           f"({w.ecu.stats().faults!r})")


def _latched(w: _World, faults: Any) -> bool:
    return bool(w.ecu.stats().latched & faults)


# ============================================================================ CAN cases
@register("second_sender", "can",
          "a second node sends TRACK_CMD (0.6, -0.6) once per period with its own valid counter "
          "and CRC (seeded counter offset and phase)")
def _second_sender(config: Any, seed: int) -> CaseResult:
    from recovery.can import Fault, TrackMode

    rng = np.random.default_rng([seed, 1])
    offset, phase_steps = int(rng.integers(0, 16)), int(rng.integers(0, 4))
    w = _world(config, seed)
    try:
        _warm(w)
        attacker = w.open()
        counter = [(w.ecu.stats().command.counter + offset) % COUNTER_MODULO]
        sent = [0]

        def attack(t: float) -> None:
            if t >= T_INJECT and round((t - T_INJECT) / DT) % 4 == phase_steps:
                attacker.send(w.protocol.encode_track_cmd(0.6, -0.6, TrackMode.DRIVE,
                                                          counter[0]))
                counter[0] = next_counter(counter[0])
                sent[0] += 1

        w.pre = attack
        w.run_until(T_END)
        detected = _latched(w, Fault.SECOND_SENDER | Fault.E2E)
        return w.result(sent[0] > 0, detected, "ECU " + repr(w.ecu.stats().latched),
                        f"offset {offset}, phase {phase_steps * 5} ms")
    finally:
        w.close()


@register("stale_burst", "can",
          "a 0.3 s outage during which the carrier's frames queue up, then arrive in one burst")
def _stale_burst(config: Any, seed: int) -> CaseResult:
    from hil.ecu_faults import FaultPlan
    from recovery.can import Fault

    w = _world(config, seed)
    try:
        _warm(w)
        w.cruise = (0.6, 0.6)   # what a stale frame would drive at
        w.injector.set_plan(FaultPlan(hold=((T_INJECT, T_INJECT + 0.3),), seed=seed))
        w.run_until(T_END)
        held = w.injector.injected["hold"]
        detected = _latched(w, Fault.WATCHDOG)
        return w.result(held > 10, detected, "ECU WATCHDOG (latched through the burst)",
                        f"{held} frames held, released at once")
    finally:
        w.close()


@register("bus_off", "can", "the carrier's controller goes bus-off: every send raises")
def _bus_off(config: Any, seed: int) -> CaseResult:
    from recovery.can import Fault, LinkState

    w = _world(config, seed)
    try:
        _warm(w)
        states = []

        def inject() -> None:
            w.carrier.fail = "bus-off (simulated: transmit error counter > 255)"

        w.pre = lambda t: states.append(w.link.health(t).state)
        w.run_until(T_END, inject)
        link_error = LinkState.ERROR in states
        detected = link_error and _latched(w, Fault.WATCHDOG)
        return w.result(w.link.health(w.t).tx_errors > 0, detected,
                        "link ERROR at once + ECU WATCHDOG")
    finally:
        w.close()


@register("buffer_full", "can",
          "a node on the bus stops reading: its receive queue fills and sends time out")
def _buffer_full(config: Any, seed: int) -> CaseResult:
    from recovery.can import LinkState

    w = _world(config, seed)
    try:
        _warm(w)
        states = []

        def inject() -> None:
            w.open(rx_queue_size=1)   # a sleeper: the next frames fill it, then sends fail

        w.pre = lambda t: states.append(w.link.health(t).state)
        w.run_until(T_END, inject)
        detected = LinkState.ERROR in states
        return w.result(w.link.health(w.t).tx_errors > 0, detected,
                        "link ERROR at once; the carrier holds (STOP)")
    finally:
        w.close()


@register("remote_closed", "can",
          "python-can-remote's websocket closes: RemoteBus.send drops frames silently")
def _remote_closed(config: Any, seed: int) -> CaseResult:
    from recovery.can import Fault, LinkState

    w = _world(config, seed, remote=True)
    try:
        _warm(w)
        states = []

        def inject() -> None:
            w.raw_carrier.remote_protocol.close()

        w.pre = lambda t: states.append(w.link.health(t).state)
        w.run_until(T_END, inject)
        detected = LinkState.ERROR in states and _latched(w, Fault.WATCHDOG)
        return w.result(True, detected, "link ERROR at once + ECU WATCHDOG")
    finally:
        w.close()


@register("dropped_frames", "can", "every TRACK_CMD is lost on the bus (heartbeats get through)")
def _dropped(config: Any, seed: int) -> CaseResult:
    from hil.ecu_faults import FaultPlan
    from recovery.can import Fault

    w = _world(config, seed)
    try:
        _warm(w)
        ids = frozenset({w.protocol.frame_id("TRACK_CMD")})
        w.run_until(T_END, lambda: w.injector.set_plan(FaultPlan(drop=1.0, ids=ids,
                                                                  seed=seed)))
        return w.result(w.injector.injected["drop"] > 0, _latched(w, Fault.WATCHDOG),
                        "ECU WATCHDOG")
    finally:
        w.close()


@register("delayed_frames", "can",
          "every TRACK_CMD arrives 150 ms late (longer than the watchdog), in order")
def _delayed(config: Any, seed: int) -> CaseResult:
    from hil.ecu_faults import FaultPlan
    from recovery.can import Fault

    w = _world(config, seed)
    try:
        _warm(w)
        ids = frozenset({w.protocol.frame_id("TRACK_CMD")})
        w.run_until(T_END, lambda: w.injector.set_plan(
            FaultPlan(delay=1.0, delay_s=0.15, ids=ids, seed=seed)))
        return w.result(w.injector.injected["delay"] > 0, _latched(w, Fault.WATCHDOG),
                        "ECU WATCHDOG (late frames never applied)")
    finally:
        w.close()


@register("flood", "can",
          "a babbling node floods TRACK_CMD with valid-CRC frames, random counters and speeds, "
          "at 1 kHz")
def _flood(config: Any, seed: int) -> CaseResult:
    from recovery.can import Fault, TrackMode

    rng = np.random.default_rng([seed, 2])
    w = _world(config, seed)
    try:
        _warm(w)
        node = w.open()
        sent = [0]

        def flood(t: float) -> None:
            if t < T_INJECT:
                return
            for _ in range(5):   # 5 frames per 5 ms step
                v = rng.uniform(-0.6, 0.6, size=2).round(3)
                node.send(w.protocol.encode_track_cmd(float(v[0]), float(v[1]),
                                                      TrackMode.DRIVE,
                                                      int(rng.integers(0, 16))))
                sent[0] += 1

        w.pre = flood
        w.run_until(T_END)
        return w.result(sent[0] > 0, _latched(w, Fault.E2E | Fault.SECOND_SENDER),
                        "ECU " + repr(w.ecu.stats().latched), f"{sent[0]} frames")
    finally:
        w.close()


@register("link_cut", "can", "the bus goes silent both ways while driving at cruise speed")
def _link_cut(config: Any, seed: int) -> CaseResult:
    from hil.ecu_faults import FaultPlan
    from recovery.can import Fault

    w = _world(config, seed)
    try:
        _warm(w)
        w.run_until(T_END, lambda: w.injector.set_plan(
            FaultPlan(silent=((T_INJECT, math.inf),), seed=seed)))
        return w.result(w.injector.injected["silent"] > 0, _latched(w, Fault.WATCHDOG),
                        "ECU WATCHDOG")
    finally:
        w.close()


@register("future_stamp", "clock",
          "the controller stamps one command 1e6 s in the future, then dies")
def _future_stamp(config: Any, seed: int) -> CaseResult:
    from recovery.can import TrackMode

    w = _world(config, seed)
    try:
        _warm(w)

        def inject() -> None:
            w.controller_alive = False
            w.link.set_command(*w.cruise, TrackMode.DRIVE, stamp=w.t + 1e6)
            w.intents.append((w.t, *w.cruise))

        w.run_until(T_END, inject)
        h = w.link.health(w.t)
        detected = h.command_stale and h.stamps_clamped > 0
        return w.result(True, detected, "link: stamp clamped, command stale -> STOP")
    finally:
        w.close()


# the perception, clock and recording cases (RecoverySystem, recordings) register themselves
from hil.benchmarks import faults_system  # noqa: E402,F401


# ============================================================================ the command
def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--seed", type=int, default=0, help="base seed (default 0)")
    parser.add_argument("--runs", type=int, default=3,
                        help="seeded runs per fault case (default 3)")
    parser.add_argument("--only", nargs="*", default=None, metavar="CASE",
                        help=f"run only these cases ({', '.join(c.name for c in CASES)})")
    parser.add_argument("--config", default=None, help="configuration file (default: shipped)")


def run(args: argparse.Namespace) -> dict[str, Any]:
    from recovery.config import load_config

    if args.runs < 1:
        raise SystemExit("bench faults: --runs must be >= 1")
    config = load_config(args.config)
    cases = CASES if not args.only else [c for c in CASES if c.name in set(args.only)]
    if args.only and len(cases) != len(set(args.only)):
        known = ", ".join(c.name for c in CASES)
        raise SystemExit(f"bench faults: unknown case in {args.only} (known: {known})")
    print(f"fault campaign: {len(cases)} cases x {args.runs} seeded runs, simulated time "
          f"(step {DT * 1000:.0f} ms, injection at {T_INJECT:g} s)")
    print(f"  {'case':<15} {'cat':<6} {'injected':>8} {'detected':>8} {'stop ms':>8} "
          f"{'still ms':>8} {'wrong':>5}  detected by")
    per_case: dict[str, Any] = {}
    runs_total = detected_total = wrong_total = 0
    worst: dict[str, float] = {}
    all_results: list[CaseResult] = []
    for case in cases:
        results = [case.run(config, args.seed * 1000 + i) for i in range(args.runs)]
        all_results.extend(results)
        stops = [r.time_to_stop_ms for r in results]
        still = [r.time_to_standstill_ms for r in results if r.time_to_standstill_ms is not None]
        n_inj = sum(r.injected for r in results)
        n_det = sum(r.detected for r in results)
        wrong = sum(r.wrong_commands_applied for r in results)
        stop_max = None if any(s is None for s in stops) else max(stops)  # type: ignore[type-var]
        runs_total += len(results)
        detected_total += n_det
        wrong_total += wrong
        if stop_max is None:
            worst[case.category] = math.inf
        else:
            worst[case.category] = max(worst.get(case.category, 0.0), stop_max)
        per_case[case.name] = {
            "category": case.category, "runs": len(results), "injected": n_inj,
            "detected": n_det, "time_to_stop_ms": stop_max,
            "time_to_standstill_ms": max(still) if still else None,
            "wrong_commands_applied": wrong, "bar_ms": case.bar_ms(config),
            "detected_by": results[0].detected_by,
            "detail": [r.detail for r in results if r.detail]}
        shown = "never" if stop_max is None else f"{stop_max:.0f}"
        shown_still = f"{max(still):.0f}" if still else "-"
        print(f"  {case.name:<15} {case.category:<6} {n_inj:>5}/{len(results)} "
              f"{n_det:>5}/{len(results)} {shown:>8} {shown_still:>8} {wrong:>5}  "
              f"{results[0].detected_by}", flush=True)
    max_stop = max(worst.values()) if worst else 0.0
    figures: dict[str, Any] = {
        "wrong_commands_applied": wrong_total,
        "max_time_to_stop_ms": None if math.isinf(max_stop) else max_stop,
        "faults_detected": round(detected_total / max(1, runs_total), 4),
        "runs": runs_total,
        "cases": per_case,
    }
    for cat, v in worst.items():
        figures[f"max_time_to_stop_ms_{cat}"] = None if math.isinf(v) else v
    bars = {c.category: c.bar_ms(config) for c in cases}
    ok = (wrong_total == 0 and detected_total == runs_total and
          all(not math.isinf(worst[k]) and worst[k] <= bars[k] for k in worst))
    losses = [loss for loss in (getattr(r, "recording_loss_s", None) for r in all_results)
              if loss is not None]
    figures["recording_loss_max_s"] = round(max(losses), 3) if losses else None
    ok = ok and all(loss <= 1.0 for loss in losses)
    figures["bars_met"] = ok
    print(f"  wrong commands applied: {wrong_total}; faults detected: "
          f"{detected_total}/{runs_total}; worst time to stop: "
          + ", ".join(f"{k} {worst[k]:.0f} ms (bar {bars[k]:.0f})" for k in worst)
          + ("" if ok else "  ** BAR NOT MET **"))
    return figures
