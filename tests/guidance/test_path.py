"""Reference paths: staging then straight in, turns in place, timing, projection."""

from __future__ import annotations

import math

import numpy as np
import pytest

from guidance.frame import FrameGeometry
from guidance.kinematics import TrackParams, track_speeds, wrap_angle
from guidance.path import PathParams, plan_path

F = FrameGeometry()
PP = PathParams()


def _check_common(path, frame: FrameGeometry) -> None:
    assert np.all(np.diff(path.t) > 0)
    assert path.x[-1] == pytest.approx(0.0, abs=1e-9)
    assert path.y[-1] == pytest.approx(0.0, abs=1e-9)
    assert abs(wrap_angle(path.yaw[-1] - frame.dock_yaw)) < 1e-6
    assert path.v[-1] == 0.0 and path.omega[-1] == 0.0
    # the outer track never exceeds the cruise speed
    ul, ur = track_speeds(path.v, path.omega, TrackParams(gauge=PP.gauge))
    assert np.max(np.maximum(np.abs(ul), np.abs(ur))) <= PP.cruise_speed + 1e-6
    poses = zip(path.x, path.y, path.yaw, strict=True)
    assert not any(frame.rail_violation(a, b, c) for a, b, c in poses)


@pytest.mark.parametrize("start", [(0.0, 5.0, 0.0), (3.0, 4.0, 1.0), (-4.0, 6.0, math.pi),
                                   (2.0, 1.5, -1.5), (-3.0, 2.0, 0.5)])
def test_paths_reach_dock_through_staging(start) -> None:
    path = plan_path(*start, F, PP)
    _check_common(path, F)
    i = path.staging_index
    assert i > 0
    assert (path.x[i], path.y[i]) == pytest.approx((0.0, F.staging_distance), abs=1e-9)
    # from staging on: straight along the frame axis, reversing, with the docked heading
    assert np.allclose(path.x[i:], 0.0, atol=1e-9)
    assert np.all(np.diff(path.y[i:]) <= 1e-12)
    assert np.all(path.v[i:-1] <= 1e-12)
    assert np.allclose(wrap_angle(path.yaw[i:] - F.dock_yaw), 0.0, atol=1e-9)


def test_turn_in_place_at_staging_when_shorter() -> None:
    # facing the frame, far out: drive forward, turn in place at staging, reverse in
    path = plan_path(0.0, 5.0, math.pi, F, PP)
    i = path.staging_index
    assert "fwd" in path.label
    before = path.direction[:i]
    turn = (path.direction == 0) & (np.abs(path.y - F.staging_distance) < 1e-9)
    assert np.any(turn), "expected a turn in place at the staging pose"
    assert np.all(before[before != 0] == 1)
    turned = abs(path.yaw[i] - path.yaw[i - np.count_nonzero(turn)])
    assert turned == pytest.approx(math.pi, abs=1e-6)


def test_no_turn_when_backing_from_axis() -> None:
    # facing away from the frame on its axis: reverse all the way, no turn in place
    path = plan_path(0.0, 3.0, 0.0, F, PathParams(reverse_penalty=0.0))
    assert np.all(path.direction[:-1] == -1)


def test_straight_in_shortcut_near_axis() -> None:
    path = plan_path(0.02, 1.0, 0.01, F, PP)
    assert path.label == "straight-in"
    assert path.staging_index == -1
    _check_common(path, F)


def test_forward_entry() -> None:
    fwd = FrameGeometry(entry="forward")
    path = plan_path(2.0, 5.0, 2.0, fwd, PP)
    _check_common(path, fwd)
    i = path.staging_index
    assert np.all(path.v[i:-1] >= -1e-12)


def test_speed_profile_stops_at_cusps_and_turns() -> None:
    path = plan_path(0.0, 5.0, math.pi, F, PP)
    change = np.nonzero(np.diff(path.direction[:-1]) != 0)[0] + 1
    for j in change:
        assert abs(path.v[j - 1]) < 0.1 and abs(path.v[j]) < 0.1


def test_sample_and_project() -> None:
    path = plan_path(1.0, 4.0, 0.3, F, PP)
    ref = path.sample(np.array([-1.0, 0.0, path.duration / 2, path.duration + 5]))
    assert ref.shape == (4, 5)
    assert ref[0, :3] == pytest.approx([path.x[0], path.y[0], path.yaw[0]])
    assert ref[-1, :2] == pytest.approx([0.0, 0.0], abs=1e-9)
    assert ref[-1, 3] == 0.0
    k = len(path.t) // 2
    t, dist, dyaw = path.project(path.x[k] + 0.01, path.y[k], path.yaw[k], path.t[k] - 0.2)
    assert t == pytest.approx(path.t[k], abs=0.3)
    assert dist < 0.05 and dyaw < 0.05


def test_path_arrays_for_plots() -> None:
    path = plan_path(1.0, 4.0, 0.3, F, PP)
    arr = path.as_array()
    assert arr.shape == (len(path.t), 6)
    assert path.length > math.hypot(1.0, 4.0 - 1.2)


def test_bad_pose() -> None:
    with pytest.raises(ValueError, match="finite"):
        plan_path(float("nan"), 1.0, 0.0, F, PP)
