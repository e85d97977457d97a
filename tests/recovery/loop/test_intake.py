"""recovery.loop.intake: stamps, CALIBRATE frames, the tracker and the detection record."""

from types import SimpleNamespace

import numpy as np
import pytest

from recovery.components import make_intake, system_settings
from recovery.config import load_config
from recovery.geometry import Scene
from recovery.loop.calibration_step import expected_docked_corners
from recovery.supervisor import State

ACQ = State.ACQUIRE   # a tick of an acquisition under way: the window counts as it is


@pytest.fixture()
def setup():
    config = load_config()
    return make_intake(config, system_settings(config, calibration_frames=2)), \
        Scene.from_config(config)


def detection(px, visible=(True, True, True, True)):
    mask = np.array(visible)
    return SimpleNamespace(corners=px, visible_mask=lambda: mask, scores=np.where(mask, 0.9, 0.0))


class Tracker:
    initialised = False        # an uninitialised track: no prediction to relabel against

    def __init__(self, outcomes):
        self.outcomes = list(outcomes)

    def update_corners(self, t, px, visible, sigma):
        accepted, reason = self.outcomes.pop(0)
        return SimpleNamespace(accepted=accepted, reason=reason)


def test_calibrate_frames_then_the_tracker(setup):
    intake, scene = setup
    px = expected_docked_corners(scene)
    assert intake.observe(detection(px), 0.1, None, None, scene, None) == ("calibrating", {},
                                                                            None)
    measurement, _, frames = intake.observe(detection(px), 0.2, None, None, scene, None)
    assert measurement == "calibrating" and frames.shape == (2, 4, 2)
    tracker = Tracker([(True, "restarted"), (True, ""), (False, "gated")])
    assert [intake.observe(detection(px), t, None, None, scene, tracker)[0]
            for t in (0.3, 0.4, 0.5)] == ["restarted", "corners", "gated"]
    assert intake.observe(detection(px, (True, False, False, False)), 0.6, None, None, scene,
                          tracker)[0] == "too few corners"
    assert intake.observe(None, 0.7, None, None, scene, tracker)[0] == "none"


def test_the_record_counts_accepted_frames_in_the_window_and_a_drop_is_a_miss(setup):
    intake, scene = setup
    px = expected_docked_corners(scene)
    window = load_config().supervisor.acquire_window
    assert window == 8
    assert intake.take(ACQ) == (False, 0)
    tracker = Tracker([(True, "")] * 3 + [(False, "too old")] + [(True, "")] * (window + 1))
    for t in (0.1, 0.2, 0.3):
        intake.observe(detection(px), t, None, None, scene, tracker)
    assert intake.take(ACQ) == (True, 3)
    assert intake.take(ACQ) == (False, 3)          # each detection is seen by one tick
    assert intake.observe(detection(px), 0.4, None, None, scene, tracker)[0] == "too old"
    assert intake.take(ACQ) == (False, 3) and intake.clock.dropped_frames == {"too old": 1}
    assert intake.observe(detection(px), 0.4, None, None, scene, tracker)[0] == \
        "stamp not increasing"
    assert intake.clock.dropped_run == 2
    assert intake.take(ACQ) == (False, 3)          # two frames without, within the window
    for i in range(window):
        intake.observe(detection(px), 0.5 + 0.1 * i, None, None, scene, tracker)
    assert intake.take(ACQ) == (True, window)      # the misses left the window
    assert intake.observe(detection(px), 0.5 + 0.1 * (window - 1), None, None, scene,
                          tracker)[0] == "stamp not increasing"
    assert intake.take(ACQ) == (False, window - 1)   # a drop is a miss in a full window
    intake.observe(detection(px), 0.5 + 0.1 * window, None, None, scene, tracker)
    assert intake.take(State.WAIT) == (True, 1)   # in WAIT only the frames since the last tick
    assert intake.take(State.CALIBRATE) == (False, 0)


def test_in_wait_every_frame_since_the_last_tick_counts_drops_included(setup):
    intake, scene = setup
    px = expected_docked_corners(scene)
    tracker = Tracker([(True, "")] * 20)
    for i in range(5):
        intake.observe(detection(px), 0.1 * (i + 1), None, None, scene, tracker)
    assert intake.take(ACQ) == (True, 5)
    intake.observe(detection(px), 0.6, None, None, scene, tracker)
    intake.observe(detection(px), 0.6, None, None, scene, tracker)   # a drop: a miss
    intake.observe(detection(px), 0.7, None, None, scene, tracker)
    assert intake.take(State.WAIT) == (True, 2)          # 3 frames since the last tick
    for i in range(10):                                    # more frames than the window
        intake.observe(detection(px), 0.8 + 0.1 * i, None, None, scene, tracker)
    assert intake.take(State.WAIT) == (True, 8)


def test_the_intake_refuses_an_empty_window():
    from recovery.loop.calibration_step import CalibrationStep
    from recovery.loop.clock import FrameClock
    from recovery.loop.intake import FrameIntake

    with pytest.raises(ValueError, match="window must be >= 1"):
        FrameIntake(FrameClock(0.5, 5), CalibrationStep(10, 40.0, 1.0, 3, 3.0, 0.3, 8.0), 2.2, 0)


def _tracked(setup, pose=(0.5, 3.0, 0.3), frames=5):
    """A real EKF that has tracked the UGV standing at ``pose`` for ``frames`` frames."""
    from recovery.components import make_tracker

    intake, scene = setup
    tracker = make_tracker("ekf", scene, load_config())
    px, _ = scene.project_corners(scene.ugv_pose(*pose))
    for i in range(frames):
        assert intake.observe(detection(px), 0.1 * (i + 1), None, None, scene, tracker)[0] in (
            "corners", "restarted")
    return intake, scene, tracker, px


def test_a_half_turned_labelling_is_taken_back_by_a_track_that_knows_its_heading(setup):
    """The network reads the front from the wrong end (k1..k4 labelled k3, k4, k1, k2): the
    track relabels the detection, accepts it and keeps its heading."""
    from recovery.loop.corners import HALF_TURN

    intake, scene, tracker, px = _tracked(setup)
    measurement = intake.observe(detection(px[HALF_TURN]), 0.6, None, None, scene, tracker)[0]
    assert measurement == "corners" and intake.half_turns == 1
    assert tracker.estimate().yaw == pytest.approx(0.3, abs=0.02)
    # the labelling as given is kept when it fits
    assert intake.observe(detection(px), 0.7, None, None, scene, tracker)[0] == "corners"
    assert intake.half_turns == 1


def test_without_the_relabelling_the_half_turned_corners_are_all_gated(setup):
    from recovery.loop.corners import HALF_TURN

    intake, scene, tracker, px = _tracked(setup)
    outcome = tracker.update_corners(0.6, px[HALF_TURN], np.ones(4, bool), 2.2)
    assert not outcome.accepted and outcome.reason == "no corners"


def test_a_track_started_half_a_turn_round_turns_by_motion_then_relabels_the_reading(setup):
    """The network reads a driving UGV front-for-rear from the first frame on, so the track
    starts with its heading 180 deg off; once the UGV has driven against the track speeds the
    tracker turns the track round (estimators.base), and from then on the intake relabels the
    same reading against it: accepted corners, the true heading."""
    import math

    from recovery.components import make_tracker
    from recovery.loop.corners import HALF_TURN

    intake, scene = setup
    tracker = make_tracker("ekf", scene, load_config())
    x0, y0, yaw, speed = 0.5, 4.0, math.pi - 0.2, 0.3          # m, m, rad, m/s
    outcomes, yaw_err = [], None
    for i in range(1, 81):                                      # 8 s at 10 Hz
        t = 0.1 * i
        x, y = x0 - speed * t * math.sin(yaw), y0 + speed * t * math.cos(yaw)
        px, _ = scene.project_corners(scene.ugv_pose(x, y, yaw))
        outcomes.append(intake.observe(detection(px[HALF_TURN]), t, None, None, scene,
                                       tracker)[0])
        tracker.update_control(t, speed, speed)
        yaw_err = abs(math.remainder(tracker.estimate().yaw - yaw, math.tau))
    assert tracker.stats.turned_by_motion == 1
    assert intake.half_turns > 0 and outcomes[-10:] == ["corners"] * 10
    assert yaw_err < math.radians(3.0)


def test_resolve_half_turn_needs_a_known_heading_and_a_clear_winner():
    from recovery.loop.corners import HALF_TURN, HALF_TURN_MAX_YAW_STD, resolve_half_turn

    predicted = np.array([[100.0, 100.0], [100.0, 160.0], [180.0, 160.0], [180.0, 100.0]])
    vis = np.ones(4, bool)
    turned = predicted[HALF_TURN] + 2.0
    out, out_vis, relabelled = resolve_half_turn(turned, vis, predicted, 0.05)
    assert relabelled and np.allclose(out, predicted + 2.0) and out_vis.all()
    for yaw_std in (HALF_TURN_MAX_YAW_STD, 1.0, float("nan")):   # heading not known: as given
        assert not resolve_half_turn(turned, vis, predicted, yaw_std)[2]
    assert not resolve_half_turn(turned, vis, None, 0.05)[2]      # no prediction
    assert not resolve_half_turn(predicted + 2.0, vis, predicted, 0.05)[2]   # fits as given
    # a visibility mask travels with its corners: k1 hidden in the half-turned labelling is k3
    hidden = np.array([False, True, True, True])
    out, out_vis, relabelled = resolve_half_turn(turned, hidden, predicted, 0.05)
    assert relabelled and list(out_vis) == [True, True, False, True]
    # a degenerate view where both labellings lie equally far: as given
    middle = np.repeat(predicted.mean(axis=0, keepdims=True), 4, axis=0)
    assert not resolve_half_turn(middle, vis, predicted, 0.05)[2]
