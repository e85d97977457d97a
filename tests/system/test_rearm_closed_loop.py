"""The carrier's re-arm policy in the closed loop (hil.scenario, synthetic perception, simulated
time) and in the ThreadedRunner.

Before: nothing re-armed, so a run whose CAN link had a silent window or a stale burst ended in
HOLD with the UGV's WATCHDOG latched (a sweep's CAN-fault runs: 9/12 docked instead of 12/12).
"""

import math
import threading
import time

from hil.ecu_faults import FaultPlan
from hil.scenario import Scenario, ScenarioParams
from recovery.can import TrackMode
from recovery.config import load_config
from recovery.runner import ThreadedRunner
from recovery.system import RecoverySystem

START = (0.0, 4.0, 0.0)


def _run(plan, max_time_s=40.0, on_frame=None, scenario_out=None):
    params = ScenarioParams(seed=2, perception="synthetic", start=START, max_time_s=max_time_s,
                            can_faults=plan)
    scenario = Scenario(load_config(), params, on_frame=on_frame)
    if scenario_out is not None:
        scenario_out.append(scenario)
    return scenario.run()


def _held(result, t0, t1):
    return [f for f in result.frames if t0 <= f.t < t1]


def test_a_stale_burst_is_rearmed_and_the_run_docks():
    result = _run(FaultPlan(hold=((4.0, 4.3),)))
    assert result.docked, result.summary()
    assert abs(result.lateral_err_cm) <= 3.0 and abs(result.yaw_err_deg) <= 2.0
    assert len(result.rearms) == 1 and result.rearms[0]["outcome"] == "re-armed"
    assert "WATCHDOG" in result.rearms[0]["faults"]
    holds = [(t, a, b) for t, a, b, _ in result.transitions if b == "HOLD" or a == "HOLD"]
    assert holds and holds[0][2] == "HOLD"
    t_hold, t_resume = holds[0][0], holds[1][0]
    assert t_hold < result.rearms[0]["t"] < t_resume   # HOLD, re-arm, then on again
    # the supervisor commanded STOP throughout the hold
    assert all(f.command[2] == "stop" for f in _held(result, t_hold, t_resume))
    assert result.summary()["rearms"] == result.rearms


def test_a_silent_window_is_rearmed_and_the_run_docks():
    """The sweep's CAN fault: a 0.2-1 s silent window on top of drops, duplicates, corruption
    and delays (here 0.6 s, with the sweep's worst rates)."""
    plan = FaultPlan(drop=0.05, duplicate=0.02, corrupt=0.01, delay=0.05, delay_s=0.02,
                     silent=((5.0, 5.6),), seed=7)
    result = _run(plan)
    assert result.docked, result.summary()
    assert result.rearms and result.rearms[-1]["outcome"] == "re-armed"
    assert all(a["t"] > 5.6 for a in result.rearms)          # not while the bus is silent


def test_a_fault_that_returns_after_every_rearm_gives_up_and_holds():
    """After every re-arm the carrier's link stops for 0.3 s (WATCHDOG again): three attempts,
    then the policy gives up; the run ends in HOLD and the UGV stays where it stopped."""
    scenarios: list[Scenario] = []
    state = {"cut_until": -1.0, "n": 0, "wrapped": False}

    def on_frame(frame, image, step):
        scenario = scenarios[0]
        link = scenario.rearm.link
        if not state["wrapped"]:                       # the link's service, cut while faulted
            real_service = link.service
            link.service = lambda now: None if now < state["cut_until"] else real_service(now)
            state["wrapped"] = True
        granted = [a for a in scenario.rearm.attempts if a.outcome == "re-armed"]
        if len(granted) > state["n"]:                  # just re-armed: the fault comes back
            state["n"] = len(granted)
            state["cut_until"] = frame.t + 0.3
        if state["n"] == 0 and 5.0 <= frame.t < 5.1:   # the first cut
            state["cut_until"] = frame.t + 0.3

    result = _run(None, max_time_s=30.0, on_frame=on_frame, scenario_out=scenarios)
    policy = scenarios[0].rearm
    assert not result.docked and result.reason == "timeout in HOLD"
    assert policy.gave_up and len(result.rearms) == 3
    assert [a["number"] for a in result.rearms] == [1, 2, 3]
    t_gave_up = result.rearms[-1]["t"] + 1.0
    late = [f for f in result.frames if f.t > t_gave_up]
    assert late and all(f.state == "HOLD" and f.command[2] == "stop" for f in late)
    xy = [f.true_pose[:2] for f in late if f.t > t_gave_up + 1.0]
    assert max(math.dist(xy[0], p) for p in xy) < 0.01


def test_the_threaded_runner_ticks_the_policy_with_the_commanded_mode():
    class Policy:
        def __init__(self):
            self.modes, self.lock = [], threading.Lock()

        def tick(self, mode):
            with self.lock:
                self.modes.append(mode)

    config = load_config()
    system = RecoverySystem(config, solver_deadline_s=None)
    policy = Policy()
    start = time.monotonic()
    with ThreadedRunner(system, lambda: None, lambda cmd: None, control_period=0.01,
                        clock=lambda: time.monotonic() - start, rearm=policy) as runner:
        end = time.monotonic() + 120.0
        while len(policy.modes) < 3 and time.monotonic() < end:
            time.sleep(0.01)
    assert len(policy.modes) >= 3 and len(policy.modes) <= runner.commands_sent
    assert set(policy.modes) == {TrackMode.STOP}      # uncalibrated: the system commands STOP
