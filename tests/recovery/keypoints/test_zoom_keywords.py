"""The zoom keywords of a configuration with an override on top: shared by eval and
leave-one-out, bad keys and values named."""

from __future__ import annotations

import pytest

from recovery.config import load_config
from recovery.keypoints.zoom import ZOOM_KEYS, zoom_keywords


def test_the_configs_zoom_with_an_override_on_top():
    detector = load_config().detector
    shipped = zoom_keywords(detector)
    assert tuple(shipped) == ZOOM_KEYS and shipped["zoom_small_px"] == detector.zoom_small_px
    assert zoom_keywords(detector, {"zoom_small_px": 0}) == {**shipped, "zoom_small_px": 0}


@pytest.mark.parametrize("override, says", [({"zoom_px": 3}, "keys among"),
                                            ([1, 2], "keys among"),
                                            ({"zoom_factor": 0.5}, "zoom_factor"),
                                            ({"zoom_max_passes": "three"}, "")])
def test_a_bad_override_is_named(override, says):
    with pytest.raises(ValueError, match=says):
        zoom_keywords(load_config().detector, override)
