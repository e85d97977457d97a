"""recovery.loop.roi: where the detector searches in each state."""

import numpy as np
import pytest

from recovery.config import load_config
from recovery.geometry import Scene
from recovery.loop.roi import detection_roi, to_image_pixels
from recovery.supervisor import State

DOCKED = np.array([[300.0, 200.0], [300.0, 250.0], [340.0, 250.0], [340.0, 200.0]])
TRACK = DOCKED + 50.0


@pytest.fixture(scope="module")
def scene():
    return Scene.from_config(load_config())


def roi(scene, state, calibrated, use_roi=True, predicted=TRACK, size=(640, 360)):
    return detection_roi(state, calibrated, use_roi, scene, *size, lambda: DOCKED,
                         lambda: predicted)


def test_calibrate_searches_where_the_mount_puts_the_docked_ugv(scene):
    np.testing.assert_allclose(roi(scene, State.CALIBRATE, calibrated=False), DOCKED)


def test_a_track_is_searched_around_its_prediction_unless_docked(scene):
    np.testing.assert_allclose(roi(scene, State.APPROACH, calibrated=True), TRACK)
    assert roi(scene, State.DOCKED, calibrated=True) is None
    assert roi(scene, State.APPROACH, calibrated=True, use_roi=False) is None
    assert roi(scene, State.WAIT, calibrated=True, predicted=None) is None


def test_regions_scale_to_the_image_with_the_pixel_centre_convention(scene):
    big = roi(scene, State.APPROACH, calibrated=True, size=(1920, 1080))
    np.testing.assert_allclose(big, (TRACK + 0.5) * 3.0 - 0.5)
    np.testing.assert_allclose(to_image_pixels(TRACK, scene, 640, 360), TRACK)
