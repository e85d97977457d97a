"""recovery.loop.intake: stamps, CALIBRATE frames, the tracker and the detection streak."""

from types import SimpleNamespace

import numpy as np
import pytest

from recovery.components import make_intake, system_settings
from recovery.config import load_config
from recovery.geometry import Scene
from recovery.loop.calibration_step import expected_docked_corners


@pytest.fixture()
def setup():
    config = load_config()
    return make_intake(config, system_settings(config, calibration_frames=2)), \
        Scene.from_config(config)


def detection(px, visible=(True, True, True, True)):
    mask = np.array(visible)
    return SimpleNamespace(corners=px, visible_mask=lambda: mask, scores=np.where(mask, 0.9, 0.0))


class Tracker:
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


def test_the_streak_counts_accepted_frames_and_a_drop_ends_it(setup):
    intake, scene = setup
    px = expected_docked_corners(scene)
    tracker = Tracker([(True, "")] * 3 + [(False, "too old")])
    for t in (0.1, 0.2, 0.3):
        intake.observe(detection(px), t, None, None, scene, tracker)
    assert intake.take() == (True, 3)
    assert intake.take() == (False, 3)          # each detection is seen by one tick
    assert intake.observe(detection(px), 0.4, None, None, scene, tracker)[0] == "too old"
    assert intake.take() == (False, 0) and intake.clock.dropped_frames == {"too old": 1}
    assert intake.observe(detection(px), 0.4, None, None, scene, tracker)[0] == \
        "stamp not increasing"
    assert intake.clock.dropped_run == 2
