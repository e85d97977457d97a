"""Frame, docked/staging poses and the entry corridor on hand-made poses."""

from __future__ import annotations

import math

import numpy as np
import pytest

from guidance.frame import FrameGeometry

F = FrameGeometry()  # 0.90 x 0.65 frame, 0.72 x 0.48 UGV, staging 1.2 m, reverse entry


def test_poses_and_entry() -> None:
    assert F.dock_pose() == pytest.approx([0.0, 0.0, 0.0])
    assert F.staging_pose() == pytest.approx([0.0, 1.2, 0.0])
    assert F.entry_direction == -1
    fwd = FrameGeometry(entry="forward")
    assert fwd.dock_yaw == pytest.approx(math.pi)
    assert fwd.entry_direction == 1
    assert F.rail_x == pytest.approx(0.325)


def test_corners_docked() -> None:
    c = F.corner_array(0.0, 0.0, 0.0)
    # k1 (-W/2, +L/2): port-front
    assert c[0] == pytest.approx([-0.24, 0.36])
    assert c[2] == pytest.approx([0.24, -0.36])
    # turned by pi the same set of points, k1 now at starboard-rear
    c2 = F.corner_array(0.0, 0.0, math.pi)
    assert c2[0] == pytest.approx([0.24, -0.36])


def test_docked_has_clearance_per_side() -> None:
    m = F.rail_margins(0.0, 0.0, 0.0)
    assert m == pytest.approx([0.085] * 4)
    assert not F.rail_violation(0.0, 0.0, 0.0)


def test_lateral_offset_on_frame_violates() -> None:
    assert not F.rail_violation(0.08, 0.0, 0.0)
    assert F.rail_violation(0.09, 0.0, 0.0)   # 0.24 + 0.09 > 0.325
    assert F.rail_violation(-0.09, 0.2, math.pi)


def test_yawed_on_frame_violates() -> None:
    # corner |x| = 0.24 cos(yaw) + 0.36 sin(yaw): 0.288 m at 8 deg, 0.349 m at 20 deg
    assert not F.rail_violation(0.0, 0.0, math.radians(8))
    assert F.rail_violation(0.0, 0.0, math.radians(20))


def test_corridor_widens_away_from_frame() -> None:
    assert F.half_width(0.0) == pytest.approx(0.325)
    assert F.half_width(0.45) == pytest.approx(0.325)
    assert F.half_width(0.6) == pytest.approx(0.325 + 0.075)
    assert F.half_width(F.mouth_y) == pytest.approx(0.475)
    # in the widened part an offset that would violate on the frame is allowed
    y = F.mouth_y - 0.05 + 0.36  # rear corners near the mouth
    assert not F.rail_violation(0.15, y, 0.0)
    assert F.rail_violation(0.15, 0.1, 0.0)


def test_beside_or_beyond_corridor_is_free() -> None:
    assert not F.rail_violation(1.5, 0.0, 0.3)       # wholly beside the frame
    assert not F.rail_violation(0.0, 2.0, 1.0)       # beyond the mouth
    assert not F.rail_violation(0.0, 1.2, math.pi / 2)  # turning at staging clears the mouth


def test_straddling_a_rail_violates() -> None:
    # centre outside the corridor, but a corner inside it: across the rail
    assert F.rail_violation(0.5, 0.0, 0.0)


def test_is_docked() -> None:
    assert F.is_docked(0.02, 0.04, math.radians(1.5))
    assert not F.is_docked(0.035, 0.0, 0.0)
    assert not F.is_docked(0.0, 0.0, math.radians(2.5))
    assert FrameGeometry(entry="forward").is_docked(0.0, 0.0, -math.pi + 0.01)


@pytest.mark.parametrize("kwargs, key", [({"entry": "sideways"}, "entry"),
                                         ({"ugv_width": 0.7}, "ugv_width"),
                                         ({"staging_distance": 0.3}, "staging_distance"),
                                         ({"corridor_length": 0.0}, "corridor_length")])
def test_bad_geometry(kwargs, key) -> None:
    with pytest.raises(ValueError, match=key):
        FrameGeometry(**kwargs)


def test_corners_generic_matches_array() -> None:
    xs, ys = F.corners(np.array([0.1, 0.2]), np.array([1.0, 2.0]), np.array([0.3, -0.4]))
    for i in range(2):
        c = F.corner_array([0.1, 0.2][i], [1.0, 2.0][i], [0.3, -0.4][i])
        assert np.allclose([x[i] for x in xs], c[:, 0])
        assert np.allclose([y[i] for y in ys], c[:, 1])
