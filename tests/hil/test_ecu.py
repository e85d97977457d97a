"""The simulated UGV ECU, stepped on a simulation clock against a CommandLink (virtual bus)."""

from __future__ import annotations

import math
import uuid

import can
import pytest

from hil.ecu import EcuParams, UgvEcu
from hil.ecu_faults import FaultInjector, FaultPlan
from hil.plant import CrawlerPlant, PlantParams
from recovery.can import (
    TRACK_CMD,
    CarrierState,
    CommandLink,
    Fault,
    LinkState,
    Protocol,
    Rejection,
    TrackMode,
    e2e_crc,
)
from recovery.can.bus import open_bus
from recovery.config import load_config

P = Protocol()
DT = 0.005


class Rig:
    """Carrier link + ECU on one virtual channel, stepped together at ``DT``."""

    def __init__(self, plan: FaultPlan | None = None, params: EcuParams | None = None,
                 plant: CrawlerPlant | None = None) -> None:
        name = f"test-ecu-{uuid.uuid4().hex[:8]}"
        self.carrier_bus = open_bus("virtual", name)
        self.ecu_bus = open_bus("virtual", name)
        self.link = CommandLink(self.carrier_bus)
        self.faults = FaultInjector(plan) if plan is not None else None
        self.ecu = UgvEcu(self.ecu_bus, plant, params, faults=self.faults)
        self.t = 0.0

    def run(self, duration: float, cmd=(0.4, 0.4), mode=TrackMode.DRIVE, link: bool = True,
            trace: list | None = None) -> None:
        end = self.t + duration
        while self.t < end - 1e-9:
            if link:
                if cmd is not None:
                    self.link.set_command(*cmd, mode=mode, stamp=self.t)
                self.link.service(self.t)
            self.ecu.step(self.t)
            if trace is not None:
                trace.append((self.t, self.ecu.setpoints, self.ecu.fault_flags))
            self.t += DT

    def close(self) -> None:
        self.carrier_bus.shutdown()
        self.ecu_bus.shutdown()


@pytest.fixture
def rig():
    rigs: list[Rig] = []

    def make(**kw) -> Rig:
        rigs.append(Rig(**kw))
        return rigs[-1]

    yield make
    for r in rigs:
        r.close()


def test_ecu_follows_commands_within_rate_limits(rig) -> None:
    r = rig()
    trace: list = []
    r.run(1.5, cmd=(0.5, 0.3), trace=trace)
    accel = r.ecu.params.accel_max
    for (_, a, _), (_, b, _) in zip(trace[:-1], trace[1:], strict=True):
        assert abs(b[0] - a[0]) <= accel * DT + 1e-12
    assert r.ecu.setpoints == pytest.approx((0.5, 0.3))
    assert r.ecu.plant.track_speeds == pytest.approx((0.5, 0.3), abs=0.01)
    assert r.ecu.mode is TrackMode.DRIVE and r.ecu.fault_flags == Fault.NONE
    s = r.link.ugv_status
    assert s.left == pytest.approx(0.5, abs=0.01) and s.right == pytest.approx(0.3, abs=0.01)
    assert r.ecu.plant.yaw < 0 and r.ecu.plant.y > 0.3   # left faster: turns clockwise
    assert r.ecu.rejected() == 0


def test_ecu_clamps_to_the_vehicle_speed_limit(rig) -> None:
    r = rig(params=EcuParams(speed_max=0.3))
    r.run(1.5, cmd=(0.6, -0.6))
    assert r.ecu.setpoints == pytest.approx((0.3, -0.3))


def test_ecu_needs_a_heartbeat_before_driving(rig) -> None:
    r = rig()
    t = 0.0
    for c in range(20):   # TRACK_CMD only, no heartbeat
        r.ecu.handle_frame(P.encode_track_cmd(0.4, 0.4, TrackMode.DRIVE, c % 16), t)
        r.ecu.tick(t)
        t += 0.02
    assert r.ecu.setpoints == (0.0, 0.0) and r.ecu.mode is TrackMode.IDLE


def test_link_loss_stops_within_the_watchdog_time(rig) -> None:
    r = rig()
    r.run(1.0)
    last_cmd = r.ecu.stats().last_command_time
    trace: list = []
    r.run(0.5, link=False, trace=trace)
    t_fault = next(t for t, _, f in trace if f & Fault.WATCHDOG)
    assert t_fault - last_cmd <= r.ecu.params.watchdog_s + DT + 1e-9
    assert t_fault - last_cmd > r.ecu.params.watchdog_s - 1e-9
    # ramp to zero at the fault deceleration from there on, and stay there
    assert r.ecu.setpoints == (0.0, 0.0) and r.ecu.mode is TrackMode.STOP
    assert r.ecu.stats().watchdog_trips == 1
    t_zero = next(t for t, sp, _ in trace if sp == (0.0, 0.0))
    assert t_zero - t_fault <= 0.4 / r.ecu.params.fault_decel + DT + 1e-9


def test_corrupted_frames_are_rejected_counted_and_a_run_faults(rig) -> None:
    r = rig(plan=FaultPlan(corrupt=0.03, ids=frozenset({P.frame_id(TRACK_CMD)}), seed=3))
    r.run(2.0)
    crc = r.ecu.rejected(Rejection.CRC)
    assert 1 <= crc <= r.faults.injected["corrupt"]
    assert r.ecu.fault_flags == Fault.NONE               # a few errors per window: tolerated
    assert r.ecu.receiver.accepted[TRACK_CMD] > 80       # the good ones still count
    # 30 % corrupted (never necessarily in a row): the windowed count latches E2E
    r.faults.set_plan(FaultPlan(corrupt=0.3, ids=frozenset({P.frame_id(TRACK_CMD)}), seed=4))
    r.run(1.0)
    assert r.ecu.fault_flags & Fault.E2E and r.ecu.mode is TrackMode.STOP
    # link healthy again: the fault stays latched until the carrier re-arms
    r.faults.set_plan(FaultPlan())
    r.run(0.6)
    assert r.ecu.fault_flags & Fault.E2E and r.ecu.mode is TrackMode.STOP
    assert r.link.health(r.t).ugv_latched & Fault.E2E
    r.link.request_rearm()
    r.run(0.3)
    assert r.ecu.fault_flags == Fault.NONE and r.ecu.mode is TrackMode.DRIVE
    assert r.link.health(r.t).ugv_diag.rejected_crc == r.ecu.rejected(Rejection.CRC)


def test_replayed_and_duplicated_frames_are_rejected(rig) -> None:
    r = rig(plan=FaultPlan(duplicate=1.0, ids=frozenset({P.frame_id(TRACK_CMD)})))
    r.run(1.0)
    n = r.ecu.receiver.accepted[TRACK_CMD]
    assert r.ecu.rejected(Rejection.REPEATED) == n     # every duplicate, nothing else
    assert r.ecu.mode is TrackMode.DRIVE               # duplicates alone are harmless
    # an attacker replays an old (valid) frame later: the counter check throws it out
    r.faults.set_plan(FaultPlan())
    old = P.encode_track_cmd(0.6, -0.6, TrackMode.DRIVE, r.ecu.stats().command.counter)
    before = r.ecu.rejected()
    r.ecu.handle_frame(old, r.t)
    assert r.ecu.rejected() == before + 1
    # a valid counter that was used for another command: a second sender, latched
    assert r.ecu.fault_flags & Fault.SECOND_SENDER
    r.run(0.1)
    assert r.ecu.stats().command is None and r.ecu.mode is TrackMode.STOP


def test_stuck_counter_is_rejected_and_stops_the_vehicle(rig) -> None:
    r = rig()
    r.run(1.0)
    r.faults = r.ecu.faults = FaultInjector(FaultPlan(stuck_counter=frozenset({TRACK_CMD})))
    r.run(0.3)
    assert r.faults.injected["stuck"] > 5
    assert r.ecu.rejected(Rejection.REPEATED) > 5
    assert r.ecu.fault_flags & Fault.WATCHDOG and r.ecu.fault_flags & Fault.E2E
    assert r.ecu.mode is TrackMode.STOP


def test_reordered_frames_are_rejected_and_latch(rig) -> None:
    r = rig(plan=FaultPlan(delay=0.2, delay_s=0.05, ids=frozenset({P.frame_id(TRACK_CMD)}),
                           reorder=True, seed=1))
    r.run(2.0)
    assert r.faults.injected["delay"] > 5
    assert r.ecu.rejected(Rejection.SEQUENCE) >= r.faults.injected["delay"] // 2
    assert r.ecu.stats().watchdog_trips == 0
    # 20 % of the frames out of order is far above the error window's limit and latches. (One
    # CAN sender never reorders its own frames; a reordered stream is indistinguishable from
    # two interleaved ones, so it may latch as SECOND_SENDER as well.)
    assert r.ecu.fault_flags & (Fault.E2E | Fault.SECOND_SENDER)
    assert r.ecu.mode is TrackMode.STOP


def test_delays_longer_than_the_period_keep_the_order_and_keep_driving(rig) -> None:
    """The sweep's worst delay fault (5 % of the frames held 30 ms, longer than the 20 ms
    period): as on a bus, the frames behind a late one wait for it, so nothing arrives out of
    order, nothing latches and the UGV drives on."""
    r = rig(plan=FaultPlan(delay=0.05, delay_s=0.03, seed=3))
    r.run(4.0)
    assert r.faults.injected["delay"] > 5
    assert r.ecu.rejected(Rejection.SEQUENCE) == 0
    assert r.ecu.fault_flags == Fault.NONE and r.ecu.stats().watchdog_trips == 0
    assert r.ecu.mode is TrackMode.DRIVE and r.ecu.setpoints[0] == pytest.approx(0.4)


def _frame(arb: int, counter: int) -> can.Message:
    return can.Message(arbitration_id=arb, data=bytes([counter, 0, 0, 0, 0, 0, 0, 0]),
                       is_extended_id=False)


@pytest.mark.parametrize("reorder", [False, True])
def test_injector_keeps_each_ids_order_unless_told_to_reorder(reorder: bool) -> None:
    """Frames of two ids every 20 ms, a third of them delayed 45 ms: in order per id (and all
    delivered, none earlier than its own delay) unless ``reorder``; ids may interleave."""
    inj = FaultInjector(FaultPlan(delay=0.3, delay_s=0.045, reorder=reorder, seed=5))
    got: list[tuple[int, int, float]] = []
    sent = {0x100: 0, 0x200: 0}
    t = 0.0
    for k in range(200):
        t = 0.02 * k
        for m in inj.due(t):
            got.append((m.arbitration_id, m.data[0], t))
        for arb in sent:
            for m in inj.receive(_frame(arb, k % 256), t):
                got.append((m.arbitration_id, m.data[0], t))
            sent[arb] += 1
    for m in inj.due(t + 1.0):
        got.append((m.arbitration_id, m.data[0], t + 1.0))
    assert inj.injected["delay"] > 50 and inj.next_due() is None
    for arb in sent:
        counters = [c for a, c, _ in got if a == arb]
        assert sorted(counters) == list(range(200))               # nothing lost or doubled
        in_order = counters == list(range(200))
        assert in_order != reorder
        assert all(t_got >= 0.02 * c - 1e-9 for a, c, t_got in got if a == arb)


def test_dropped_frames_within_tolerance_keep_driving(rig) -> None:
    r = rig(plan=FaultPlan(drop=0.1, ids=frozenset({P.frame_id(TRACK_CMD)}), seed=2))
    r.run(2.0)
    assert r.faults.injected["drop"] > 3
    assert r.ecu.mode is TrackMode.DRIVE and r.ecu.setpoints[0] == pytest.approx(0.4)


def test_out_of_range_command_is_never_applied(rig) -> None:
    r = rig()
    r.run(1.0)
    counter = (r.ecu.stats().command.counter + 1) % 16
    raw = bytearray(P.db.get_message_by_name(TRACK_CMD).encode(
        {"CRC": 0, "Counter": counter, "Mode": 1, "LeftSpeed": 10.0, "RightSpeed": 10.0},
        strict=False))
    raw[0] = e2e_crc(P.data_id(TRACK_CMD), raw, 0)
    r.ecu.handle_frame(can.Message(arbitration_id=0x101, data=raw, is_extended_id=False), r.t)
    r.ecu.tick(r.t)
    assert r.ecu.rejected(Rejection.RANGE) == 1
    assert r.ecu.fault_flags & Fault.RANGE and r.ecu.mode is TrackMode.STOP
    assert max(r.ecu.setpoints) <= 0.4 + 1e-9


def test_silent_bus_trips_the_watchdog_and_both_sides_recover(rig) -> None:
    r = rig(plan=FaultPlan(silent=((1.0, 1.6),)))
    r.run(1.0)
    r.run(0.6)
    assert r.ecu.fault_flags & Fault.WATCHDOG and r.ecu.fault_flags & Fault.HEARTBEAT
    assert r.link.health(r.t).state is LinkState.DEGRADED     # no status from the UGV
    r.run(0.6)
    # the heartbeat is back (HEARTBEAT clears); the watchdog stays latched: re-arm
    assert r.ecu.fault_flags == Fault.WATCHDOG and r.ecu.mode is TrackMode.STOP
    assert r.link.health(r.t).holding
    r.link.request_rearm()
    r.run(0.3)
    assert r.ecu.fault_flags == Fault.NONE and r.ecu.mode is TrackMode.DRIVE
    assert r.link.health(r.t).state is LinkState.OK


def test_carrier_fault_state_stops_the_ugv(rig) -> None:
    r = rig()
    r.run(1.0)
    r.link.set_carrier_state(CarrierState.FAULT)
    r.run(0.3)
    assert r.ecu.fault_flags & Fault.CARRIER and r.ecu.mode is TrackMode.STOP
    r.link.set_carrier_state(CarrierState.ACTIVE)
    r.run(0.5)     # CARRIER clears after heartbeat_recover_s of ACTIVE heartbeats
    assert not r.ecu.fault_flags & Fault.CARRIER and r.ecu.mode is TrackMode.DRIVE


def test_stop_and_idle_modes(rig) -> None:
    r = rig()
    r.run(1.0)
    r.run(0.1, cmd=(0.0, 0.0), mode=TrackMode.STOP)
    assert r.ecu.mode is TrackMode.STOP and r.ecu.fault_flags == Fault.NONE
    r.run(0.3, cmd=(0.4, 0.4))
    r.run(0.1, cmd=(0.0, 0.0), mode=TrackMode.IDLE)
    assert r.ecu.mode is TrackMode.IDLE and r.ecu.stats().target == (0.0, 0.0)


def test_battery_low_is_reported_not_blocking(rig) -> None:
    r = rig(plant=CrawlerPlant(PlantParams(), battery_pct=15.0))
    r.run(1.0)
    assert r.link.ugv_status.faults == Fault.BATTERY_LOW
    assert r.ecu.mode is TrackMode.DRIVE


def test_stepped_runs_are_deterministic() -> None:
    poses = []
    for _ in range(2):
        r = Rig(plan=FaultPlan(drop=0.05, corrupt=0.05, seed=7),
                plant=CrawlerPlant(PlantParams(terrain_slip_sigma=0.05), seed=11))
        try:
            r.run(1.0, cmd=(0.5, 0.35))
        finally:
            r.close()
        poses.append((tuple(r.ecu.plant.pose), dict(r.ecu.stats().rejected)))
    assert poses[0] == poses[1]


def test_params_from_config_and_validation() -> None:
    p = EcuParams.from_config(load_config())
    assert (p.speed_max, p.accel_max, p.watchdog_s, p.status_rate_hz) == (0.6, 0.8, 0.1, 50.0)
    with pytest.raises(ValueError, match="watchdog_s"):
        EcuParams(watchdog_s=0.0)
    with pytest.raises(ValueError, match="probability"):
        FaultPlan(drop=1.5)
    with pytest.raises(ValueError, match="t1 > t0"):
        FaultPlan(silent=((1.0, 0.5),))


def test_world_owned_time_with_step_plant_false() -> None:
    """The demo's arrangement: the world steps the plant; the ECU only sets its set-points."""
    name = f"test-world-{uuid.uuid4().hex[:8]}"
    carrier, ugv = open_bus("virtual", name), open_bus("virtual", name)
    plant = CrawlerPlant(PlantParams(slip=0.0), x=0.0, y=-1.0, yaw=math.pi)
    ecu = UgvEcu(ugv, plant, step_plant=False)
    link = CommandLink(carrier)
    try:
        t, dt = 0.0, 0.01
        for _ in range(100):
            link.set_command(0.3, 0.3, stamp=t)
            link.service(t)
            ecu.step(t)
            assert plant.t == pytest.approx(t)   # the ECU never advanced the plant
            plant.step(dt)                       # the world does
            t += dt
        assert plant.y < -1.1 and abs(plant.x) < 1e-9   # yaw = pi: forward is world -Y
    finally:
        carrier.shutdown()
        ugv.shutdown()
