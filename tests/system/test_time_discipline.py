"""Time discipline of the system (issue 14, finding 1): bad frame stamps are dropped and
counted, a run of them holds the vehicle, a clock that goes back holds, and a stamp far ahead
costs a bounded amount of work instead of hanging the tracker."""

from __future__ import annotations

import math

import numpy as np
import pytest

from estimators.motion import MotionModel
from recovery.calibration import Calibration
from recovery.config import load_config
from recovery.geometry import Scene, invert_transform
from recovery.keypoints.types import UgvDetection
from recovery.supervisor import State
from recovery.system import RecoverySystem

POSE = (0.4, 3.0, 0.3)   # a UGV standing in view, m / rad in F^W
RATE = 0.1               # camera and control period, s


def make_system(**kwargs) -> RecoverySystem:
    config = load_config()
    scene = Scene.from_config(config)
    cal = Calibration(invert_transform(scene.T_cam_world), 0.0, 0)
    return RecoverySystem(config, calibration=cal, controller="baseline",
                          solver_deadline_s=None, **kwargs)


def detection(system: RecoverySystem, pose=POSE) -> UgvDetection:
    px, _ = system.scene.project_corners(system.scene.ugv_pose(*pose))
    return UgvDetection(corners=px, present=np.ones(4, bool), inferred=np.zeros(4, bool),
                        scores=np.ones(4), score=1.0)


def approach(system: RecoverySystem, n: int = 12) -> float:
    """Feed n good frames at RATE; returns the last stamp (the vehicle is then moving)."""
    det = detection(system)
    t = 0.0
    for k in range(n):
        t = RATE * k
        system.step_detection(det, t)
    assert system.supervisor.state is State.APPROACH
    return t


def steps_to_stop(results, budget_s: float) -> int:
    """Index of the first STOP command, asserting that every later one is a STOP too."""
    stops = [r.command.mode == "stop" for r in results]
    assert any(stops), "the vehicle never stopped"
    first = stops.index(True)
    assert all(stops[first:]), "the vehicle drove again after stopping"
    assert first * RATE <= budget_s
    return first


def test_a_frame_stamped_1000_s_ahead_then_the_old_clock_holds():
    system = make_system()
    t = approach(system)
    det = detection(system)
    results = [system.step_detection(det, t + 1000.0)]
    # the camera's real clock goes on: every later frame is not after the far one
    results += [system.step_detection(det, t + RATE * k) for k in range(1, 60)]
    lost = system.config.supervisor.lost_timeout_s
    steps_to_stop(results, lost + 0.15)
    # the far frame restarted the track (no integration of the gap)
    assert results[0].measurement == "restarted"
    assert system.tracker.stats.restarts == 1
    assert system.supervisor.state is State.HOLD
    assert "stamp not increasing" in system.supervisor.transitions[-1].reason
    assert system.dropped_frames["stamp not increasing"] == 59


def test_a_camera_clock_stepping_back_100_s_holds():
    system = make_system()
    t = approach(system)
    det = detection(system)
    results = [system.step_detection(det, t - 100.0 + RATE * k) for k in range(50)]
    steps_to_stop(results, system.config.supervisor.lost_timeout_s + 0.15)
    assert system.supervisor.state is State.HOLD
    assert all(r.measurement == "stamp not increasing" for r in results)


def test_with_a_control_clock_a_far_future_frame_is_dropped_and_tracking_goes_on():
    system = make_system()
    t = approach(system)
    det = detection(system)
    r = system.step_detection(det, t + 1000.0, now=t + RATE)
    assert r.measurement == "stamp in the future"
    assert system.dropped_frames == {"stamp in the future": 1}
    for k in range(2, 20):
        r = system.step_detection(det, t + RATE * k, now=t + RATE * k)
        assert r.measurement == "corners"
        assert r.command.mode == "drive"
    assert system.supervisor.state is State.APPROACH
    assert system.tracker.time == pytest.approx(t + 19 * RATE)


def test_a_run_of_future_frames_holds_until_a_good_one_comes():
    system = make_system()
    t = approach(system)
    det = detection(system)
    n = system.max_dropped_frames
    for k in range(1, n + 1):
        r = system.step_detection(det, t + 50.0 + k, now=t + RATE * k)
    assert r.command.mode == "stop" and system.supervisor.state is State.HOLD
    assert "stamp in the future" in system.supervisor.transitions[-1].reason
    t2 = t + RATE * (n + 1)
    r = system.step_detection(det, t2, now=t2)
    assert r.measurement == "corners" and system.supervisor.state is State.APPROACH


def count_motion_steps(monkeypatch, limit: int) -> list[int]:
    """Counts MotionModel.step calls and fails once there are too many (a hang, quickly)."""
    calls, step = [0], MotionModel.step

    def counted(model, *args, **kwargs):
        calls[0] += 1
        if calls[0] > limit:
            raise AssertionError(f"more than {limit} motion steps: cost linear in the gap")
        return step(model, *args, **kwargs)

    monkeypatch.setattr(MotionModel, "step", counted)
    return calls


@pytest.mark.parametrize("tracker", ["ekf", "smoother"])
def test_one_frame_1e6_s_ahead_costs_a_bounded_amount_of_work(monkeypatch, tracker):
    system = make_system(tracker=tracker)
    t = approach(system)
    calls = count_motion_steps(monkeypatch, 5_000)
    det = detection(system)
    r = system.step_detection(det, t + 1e6)
    assert r.measurement == "restarted"
    # predicting and estimating across such a gap is bounded too
    system.tracker.predict(t + 2e6)
    e = system.tracker.estimate(t + 3e6)
    assert math.isfinite(e.x) and e.position_std > 1.0
    assert calls[0] < 5_000


def test_bad_frame_stamps_are_counted_drops_and_a_bad_control_clock_raises():
    system = make_system()
    t = approach(system)
    det = detection(system)
    for bad in (math.nan, math.inf, -math.inf, "soon"):
        r = system.step_detection(det, bad)
        assert r.measurement.startswith("stamp not"), r.measurement
        assert r.command.t == t  # the control clock did not move
    assert sum(system.dropped_frames.values()) == 4
    assert system.supervisor.state is State.APPROACH  # 4 < max_dropped_frames
    with pytest.raises(ValueError, match="finite"):
        system.control(math.nan)
    with pytest.raises(ValueError, match="monotonic"):
        system.control(t - 1.0)


def test_a_frame_too_old_for_the_tracker_counts_towards_the_hold():
    system = make_system()
    t = approach(system)
    det = detection(system)
    system.control(t + 5.0)       # the control clock runs on; the frames arrive late
    for k in range(1, system.max_dropped_frames + 1):
        measurement, _ = system.observe(det, t + 0.01 * k)
        assert measurement == "too old"
    state, command, _, _ = system.control(t + 5.0 + RATE)
    assert state is State.HOLD and command.mode == "stop"
    assert system.dropped_frames["too old"] == system.max_dropped_frames


def test_perceive_drops_a_bad_stamp_without_running_the_detector():
    class Refuse:
        def detect(self, image, roi=None):
            raise AssertionError("the detector ran on a frame with a bad stamp")

    system = make_system(detector=Refuse())
    result, measurement, _ = system.perceive(np.zeros((360, 640, 3), np.uint8), math.nan)
    assert measurement == "stamp not finite" and result.best is None


def _default_dict() -> dict:
    import tomllib

    from recovery.config import default_config_path

    return tomllib.loads(default_config_path().read_text())


def test_the_time_discipline_keys_come_from_the_config():
    from recovery.config import config_from_dict

    data = _default_dict()
    data["tracker"].update(max_gap_s=3.0, max_future_s=0.25)
    data["supervisor"]["max_dropped_frames"] = 3
    data["noise"]["calibration_bias_px"] = 0.5
    config = config_from_dict(data)
    scene = Scene.from_config(config)
    system = RecoverySystem(config, Calibration(invert_transform(scene.T_cam_world), 0.0, 0))
    assert system.max_future_s == 0.25 and system.max_dropped_frames == 3
    assert system.calibration_bias_px == 0.5 and system.tracker.max_gap_s == 3.0
    # older files without them keep loading, with the defaults
    for section, key in (("tracker", "max_gap_s"), ("tracker", "max_future_s"),
                         ("supervisor", "max_dropped_frames"), ("noise", "calibration_bias_px")):
        del data[section][key]
    config = config_from_dict(data)
    assert config.tracker.max_gap_s == 5.0 and config.supervisor.max_dropped_frames == 5


@pytest.mark.parametrize("section, key, value", [
    ("tracker", "max_gap_s", 0.1), ("tracker", "max_gap_s", math.inf),
    ("tracker", "max_future_s", 0.0), ("tracker", "max_future_s", 10.0),
    ("supervisor", "max_dropped_frames", 0), ("noise", "calibration_bias_px", -1.0),
])
def test_bad_time_discipline_keys_are_refused_by_name(section, key, value):
    from recovery.config import ConfigError, config_from_dict

    data = _default_dict()
    data[section][key] = value
    with pytest.raises(ConfigError, match=f"{section}.{key}"):
        config_from_dict(data)
