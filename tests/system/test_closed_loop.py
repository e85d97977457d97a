"""The whole system in closed loop on the virtual CAN bus: with synthetic perception (noisy true
corners: fast, both trackers) and once with nothing replaced (rendered frames, the shipped
UGV-KPNet* in onnxruntime, the paper's CALIBRATE from detections)."""

import math

import numpy as np
import pytest

from hil.scenario import Scenario, ScenarioParams
from recovery.config import load_config
from recovery.offline.recording import RecordingWriter, read_recording


@pytest.mark.parametrize("tracker", ["ekf", "smoother"])
def test_closed_loop_run_docks(tracker, tmp_path):
    config = load_config()
    params = ScenarioParams(seed=1, perception="synthetic", tracker=tracker,
                            start=(1.0, 4.0, math.radians(150)), max_time_s=45.0)
    with RecordingWriter(tmp_path / "run.mcap") as rec:
        result = Scenario(config, params, recording=rec, can_log=tmp_path / "can.log").run()
    assert result.docked, result.summary()
    assert abs(result.lateral_err_cm) <= 3.0 and abs(result.yaw_err_deg) <= 2.0
    states = [b for _, _, b, _ in result.transitions]
    assert states[:3] == ["WAIT", "ACQUIRE", "APPROACH"] and states[-1] == "DOCKED"
    # Frames of the UGV in view were mostly accepted by the tracker.
    assert result.detection_rate > 0.8
    # The recording holds every camera step and the CAN log has the link's traffic.
    estimates = list(read_recording(tmp_path / "run.mcap", topics=("/estimate",)))
    assert len(estimates) > 100
    assert (tmp_path / "can.log").stat().st_size > 10_000


def test_rendered_closed_loop_run_docks():
    """Rendered camera -> shipped detector -> EKF -> supervisor + MPC -> CAN -> ECU -> plant."""
    config = load_config()
    params = ScenarioParams(seed=3, perception="rendered", max_time_s=45.0)
    searched: list[tuple[str, object]] = []
    result = Scenario(config, params,
                      on_frame=lambda f, image, step: searched.append((f.state, step.roi))).run()
    assert result.docked, result.summary()
    assert abs(result.lateral_err_cm) <= 3.0 and abs(result.yaw_err_deg) <= 2.0
    assert result.detection_rate > 0.8
    assert result.calibration_error_cm < 10.0       # CALIBRATE found the jittered camera
    states = [b for _, _, b, _ in result.transitions]
    assert states[0] == "WAIT" and states[-1] == "DOCKED"
    # ROI mode ran once the UGV was tracked: most frames searched a crop, not the whole image
    tracked = [roi for state, roi in searched if state in ("APPROACH", "ENTER")]
    assert sum(roi is not None for roi in tracked) > 0.8 * len(tracked)


def test_vehicle_stops_when_the_link_is_cut(tmp_path):
    """A CAN bus that goes silent: the ECU's watchdog stops the UGV and the supervisor holds."""
    from hil.ecu_faults import FaultPlan

    config = load_config()
    params = ScenarioParams(seed=2, perception="synthetic", start=(0.0, 4.0, 0.0),
                            max_time_s=12.0, can_faults=FaultPlan(silent=((4.0, 30.0),)))
    result = Scenario(config, params).run()
    assert not result.docked
    late = [f for f in result.frames if f.t > 6.0]
    assert late and all(f.state == "HOLD" for f in late)
    # The true UGV stopped: its position no longer changes once the watchdog ramp is over.
    xy = np.array([f.true_pose[:2] for f in result.frames if f.t > 7.0])
    assert np.ptp(xy, axis=0).max() < 0.01
