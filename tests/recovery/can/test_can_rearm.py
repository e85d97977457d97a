"""The carrier's re-arm policy (recovery/can/rearm.py) against the real CommandLink and the
simulated ECU on a virtual bus, all on simulated time (manual link, stepped ECU).

* a latched fault from a stale burst or a second sender is re-armed after the quiet time, and
  the UGV follows the carrier again;
* a second sender that goes on is never re-armed (its evidence keeps the timer at zero);
* a fault that returns at once after each re-arm: 3 attempts with a growing wait, then the
  policy gives up and the UGV stays stopped (even after the minute has passed);
* never while the system wants DRIVE; a DRIVE tick restarts the quiet time;
* the parameters and their config keys are validated by name.
"""

from __future__ import annotations

import logging
import tomllib
import uuid

import can
import pytest

from hil.ecu import UgvEcu
from hil.ecu_faults import FaultInjector, FaultPlan
from recovery.can import (
    CommandLink,
    Fault,
    Protocol,
    RearmParams,
    RearmPolicy,
    RearmState,
    TrackMode,
)
from recovery.can.bus import open_bus
from recovery.config import ConfigError, config_from_dict, default_config_path, load_config

P = Protocol()
DT = 0.005
CRUISE = (0.3, 0.3)
ATTACK = (0.6, -0.6)


class World:
    """Manual link + stepped ECU + the policy; a controller stand-in that wants DRIVE unless the
    UGV reports a blocking fault (as the supervisor's HOLD does), ticked every step."""

    def __init__(self, params: RearmParams | None = None, plan: FaultPlan | None = None) -> None:
        self.name = f"test-rearm-{uuid.uuid4().hex[:8]}"
        self.buses: list[can.BusABC] = []
        self.link = CommandLink(self.bus())
        self.injector = FaultInjector(plan)
        self.ecu = UgvEcu(self.bus(), faults=self.injector)
        self.policy = RearmPolicy(self.link, params)
        self.t = 0.0
        self.insist_drive = False          # a caller that ignores the latch
        self.silent_until = -1.0           # the carrier's link is not serviced before this
        self.wanted: list[tuple[float, TrackMode]] = []
        self.applied: list[tuple[float, tuple[float, float], TrackMode]] = []
        self.ecu.on_apply = lambda cmd, now: self.applied.append(
            (now, (cmd.left, cmd.right), cmd.mode))

    def bus(self) -> can.BusABC:
        self.buses.append(open_bus("virtual", self.name))
        return self.buses[-1]

    def step(self, hook=None) -> None:
        h = self.link.health(self.t)
        hold = h.ugv_status is not None and h.ugv_status.stopped_by_fault and self.t > 0.3
        mode = TrackMode.DRIVE if (self.insist_drive or not hold) else TrackMode.STOP
        cmd = CRUISE if mode is TrackMode.DRIVE else (0.0, 0.0)
        self.link.set_command(*cmd, mode=mode, stamp=self.t)
        self.wanted.append((self.t, mode))
        if self.t >= self.silent_until:
            self.link.service(self.t)
        self.policy.tick(mode, self.link.health(self.t))
        if hook is not None:
            hook(self.t)
        self.ecu.step(self.t)
        self.t = round(self.t + DT, 9)

    def run(self, duration: float, hook=None) -> None:
        end = self.t + duration
        while self.t < end - 1e-9:
            self.step(hook)

    def run_until(self, condition, limit: float, hook=None) -> float:
        end = self.t + limit
        while not condition() and self.t < end:
            self.step(hook)
        assert condition(), f"not reached within {limit} s"
        return self.t

    def latched(self) -> Fault:
        return self.ecu.stats().latched

    def close(self) -> None:
        for b in self.buses:
            b.shutdown()


@pytest.fixture
def world():
    worlds: list[World] = []

    def make(**kw) -> World:
        worlds.append(World(**kw))
        return worlds[-1]

    yield make
    for w in worlds:
        w.close()


def _drive_applied_between(w: World, t0: float, t1: float) -> list:
    return [a for a in w.applied if t0 <= a[0] < t1 and a[2] is TrackMode.DRIVE]


# ----------------------------------------------------------------------------- re-armed
def test_a_stale_burst_is_rearmed_after_the_quiet_time(world, caplog) -> None:
    """0.3 s outage whose frames arrive in one burst: WATCHDOG latches (the burst does not clear
    it); the policy re-arms once, after the quiet time, and the UGV follows DRIVE again."""
    w = world(plan=FaultPlan(hold=((1.0, 1.3),)))
    w.run(1.0)
    assert w.ecu.mode is TrackMode.DRIVE
    with caplog.at_level(logging.INFO, logger="recovery.can.rearm"):
        t_latch = w.run_until(lambda: w.latched() & Fault.WATCHDOG, 0.5)
        t_clear = w.run_until(lambda: not w.latched(), 3.0)
        w.run(1.0)
    assert len(w.policy.attempts) == 1
    a = w.policy.attempts[0]
    assert a.outcome == "re-armed" and a.faults & Fault.WATCHDOG and a.number == 1
    # the quiet time (1 s of link time) ran after the latch was seen, before the request
    assert t_latch + 1.0 - 1e-6 <= a.t <= t_latch + 1.2
    assert "quiet" in a.reason and "STOP wanted and sent" in a.reason
    assert any("requesting CARRIER_REARM" in r.message for r in caplog.records)
    # nothing the carrier sent before the re-arm was applied as DRIVE while latched
    assert not _drive_applied_between(w, t_latch, t_clear)
    assert w.ecu.mode is TrackMode.DRIVE and w.policy.state is RearmState.IDLE
    assert w.ecu.stats().target == CRUISE


def test_a_second_sender_latch_is_rearmed_once_the_sender_is_gone(world) -> None:
    w = world()
    w.run(0.5)
    attacker = w.bus()
    counter = [(w.ecu.stats().command.counter + 5) % 16]

    def attack(t: float) -> None:
        if t < 1.0 and round(t / DT) % 4 == 2:
            attacker.send(P.encode_track_cmd(*ATTACK, TrackMode.DRIVE, counter[0]))
            counter[0] = (counter[0] + 1) % 16

    w.run(0.5, hook=attack)                      # the attacker sends until t = 1.0 s
    assert w.latched() & (Fault.SECOND_SENDER | Fault.E2E)
    assert not w.policy.attempts                 # not while the evidence comes in
    w.run_until(lambda: not w.latched(), 3.0)
    w.run(0.5)
    a = w.policy.attempts[0]
    assert a.outcome == "re-armed" and a.t >= 1.0 + 1.0 - 1e-6   # quiet after the last frame
    assert w.ecu.mode is TrackMode.DRIVE and w.ecu.stats().target == CRUISE
    assert all(cmd != ATTACK for _, cmd, _ in w.applied)


def test_a_second_sender_that_goes_on_is_never_rearmed(world) -> None:
    w = world()
    w.run(0.5)
    attacker = w.bus()
    counter = [(w.ecu.stats().command.counter + 5) % 16]

    def attack(t: float) -> None:
        if round(t / DT) % 4 == 2:
            attacker.send(P.encode_track_cmd(*ATTACK, TrackMode.DRIVE, counter[0]))
            counter[0] = (counter[0] + 1) % 16

    w.run(3.0, hook=attack)
    assert w.latched() and w.ecu.mode is TrackMode.STOP and not w.policy.attempts
    assert w.policy.state is RearmState.WAITING
    assert "second-sender" in (w.policy.last_evidence or "")
    w.run(8.0, hook=attack)       # UGV_DIAG.SecondSender saturates at 255: still no re-arm
    assert not w.policy.attempts and "saturated" in (w.policy.last_evidence or "")
    assert w.latched() and all(cmd != ATTACK for _, cmd, _ in w.applied)


# ----------------------------------------------------------------------------- gives up
def test_a_fault_that_returns_at_once_gives_up_after_the_limit(world, caplog) -> None:
    """After every granted re-arm the carrier's link falls silent for 0.3 s (WATCHDOG again):
    3 attempts (1 s of quiet each, 2 s and 4 s apart), then the policy gives up and the UGV
    stays stopped, also after the minute of the rate limit has passed."""
    w = world()
    w.run(0.5)
    w.silent_until = w.t + 0.3
    was_latched = [False]
    relatched_at: list[float] = []

    def fault_comes_back(t: float) -> None:
        latched = bool(w.latched())
        if was_latched[0] and not latched:           # just re-armed: cut the link again
            w.silent_until = t + 0.3
        if latched and not was_latched[0]:
            relatched_at.append(t)
        was_latched[0] = latched

    with caplog.at_level(logging.INFO, logger="recovery.can.rearm"):
        w.run_until(lambda: w.policy.gave_up, 20.0, hook=fault_comes_back)
        t_gave_up = w.t
        w.run(70.0, hook=fault_comes_back)
    attempts = w.policy.attempts
    assert len(attempts) == 3 and [a.number for a in attempts] == [1, 2, 3]
    assert all(a.outcome is not None for a in attempts)
    # each attempt comes after 1 s of quiet since the latch before it, and the spacing grows
    # (backoff x2: 2 s, then 4 s after the previous attempt)
    waits = [a.t - max(r for r in relatched_at if r <= a.t) for a in attempts]
    assert all(wait >= 1.0 - 1e-6 for wait in waits)
    assert attempts[1].t - attempts[0].t >= 2.0 - 1e-6
    assert attempts[2].t - attempts[1].t >= 4.0 - 1e-6
    assert t_gave_up < 60.0
    assert w.latched() and w.ecu.mode is TrackMode.STOP and w.ecu.stats().target == (0.0, 0.0)
    assert not _drive_applied_between(w, t_gave_up, w.t)
    assert w.link.health(w.t).holding
    assert any("giving up" in r.message and r.levelname == "ERROR" for r in caplog.records)
    # an operator's reset() allows a new attempt (the link is clean now)
    w.policy.reset()
    w.run_until(lambda: not w.latched(), 3.0)
    w.run(0.1)
    assert len(w.policy.attempts) == 4 and w.policy.attempts[-1].outcome == "re-armed"


def test_automatic_rearm_can_be_disabled(world) -> None:
    w = world(params=RearmParams(max_per_min=0))
    w.run(0.5)
    w.silent_until = w.t + 0.3
    w.run(5.0)
    assert w.policy.gave_up and not w.policy.attempts and w.latched() & Fault.WATCHDOG
    assert "disabled" in (w.policy.waiting_for or "")


# ----------------------------------------------------------------------------- DRIVE
def test_no_rearm_while_the_system_wants_drive(world) -> None:
    w = world()
    w.run(0.5)
    w.silent_until = w.t + 0.3
    w.insist_drive = True                   # a caller that ignores the latch
    w.run(5.0)
    assert w.latched() & Fault.WATCHDOG and not w.policy.attempts
    assert "DRIVE" in (w.policy.last_evidence or "")
    assert w.link.health(w.t).sent_mode is TrackMode.STOP      # the link holds anyway
    w.insist_drive = False
    t_stop = w.t
    w.run_until(lambda: bool(w.policy.attempts), 2.0)
    assert w.policy.attempts[0].t >= t_stop + 1.0 - 1e-6


def test_a_drive_tick_restarts_the_quiet_time(world) -> None:
    w = world()
    w.run(0.5)
    w.silent_until = w.t + 0.3
    w.run(1.0)
    assert w.latched() and not w.policy.attempts
    w.insist_drive = True
    w.step()                                # one tick of DRIVE wanted
    w.insist_drive = False
    t_drive = w.t
    w.run_until(lambda: bool(w.policy.attempts), 2.0)
    assert w.policy.attempts[0].t >= t_drive + 1.0 - DT - 1e-6
    # no tick with DRIVE wanted lies in the quiet time before the attempt
    a = w.policy.attempts[0]
    assert all(m is TrackMode.STOP for t, m in w.wanted if a.t - 1.0 + 1e-6 < t <= a.t)


# ----------------------------------------------------------------------------- config
def test_params_come_from_the_config_and_are_validated() -> None:
    c = load_config()
    p = RearmParams.from_config(c.can)
    assert (p.quiet_s, p.max_per_min) == (c.can.rearm_quiet_s, c.can.rearm_max_per_min)
    assert (p.quiet_s, p.max_per_min) == (1.0, 3)
    for kw in ({"quiet_s": 0.2}, {"quiet_s": float("nan")}, {"max_per_min": -1},
               {"max_per_min": 2.5}, {"backoff": 0.5}, {"window_s": 0.0}):
        with pytest.raises(ValueError, match=next(iter(kw))):
            RearmParams(**kw)


@pytest.mark.parametrize("key, value", [("rearm_quiet_s", 0.1), ("rearm_quiet_s", 600.0),
                                        ("rearm_max_per_min", 11), ("rearm_max_per_min", -1),
                                        ("rearm_max_per_min", 1.5)])
def test_config_keys_are_bounded_and_named(key, value) -> None:
    data = tomllib.loads(default_config_path().read_text())
    data["can"][key] = value
    with pytest.raises(ConfigError, match=rf"can\.{key}"):
        config_from_dict(data)


def test_the_keys_are_optional() -> None:
    data = tomllib.loads(default_config_path().read_text())
    del data["can"]["rearm_quiet_s"], data["can"]["rearm_max_per_min"]
    c = config_from_dict(data)
    assert (c.can.rearm_quiet_s, c.can.rearm_max_per_min) == (1.0, 3)
