"""Pose sampler: determinism, the capture protocol's mix, view coverage."""

from __future__ import annotations

import numpy as np
import pytest

from hil.poses import Y_RANGE, ViewChecker, sample_frames
from recovery.config import load_config
from recovery.geometry import Scene


@pytest.fixture(scope="module")
def scene() -> Scene:
    return Scene.from_config(load_config())


@pytest.fixture(scope="module")
def frames(scene: Scene):
    return sample_frames(600, 11, scene)


def test_deterministic_and_sized(scene: Scene, frames) -> None:
    assert len(frames) == 600
    assert [f.index for f in frames] == list(range(600))
    assert sample_frames(600, 11, scene) == frames
    assert sample_frames(600, 12, scene) != frames


def test_mix_of_kinds(frames) -> None:
    kinds = {k: sum(f.kind == k for f in frames) for k in ("drive", "random", "edge", "negative",
                                                             "multi")}
    assert all(v > 0 for v in kinds.values()), kinds
    assert 0.03 < kinds["negative"] / 600 < 0.15
    assert all(not f.ugvs for f in frames if f.kind == "negative")
    assert all(len(f.ugvs) == 2 for f in frames if f.kind == "multi")
    assert 0.05 < sum(f.occluded for f in frames) / 600 < 0.3


def test_edge_frames_are_partly_out_of_view(scene: Scene, frames) -> None:
    view = ViewChecker(scene)
    edge = [f for f in frames if f.kind == "edge"]
    for f in edge:
        u = f.ugvs[0]
        assert 1 <= view.corners_in_view(u.x, u.y, u.yaw) <= 3
    for f in frames:
        if f.kind == "random":
            u = f.ugvs[0]
            assert view.corners_in_view(u.x, u.y, u.yaw) == 4


def test_drives_are_continuous_and_span_far_to_near(frames) -> None:
    groups: dict[int, list] = {}
    for f in frames:
        if f.kind == "drive":
            groups.setdefault(f.group, []).append(f)
    assert len(groups) >= 5
    spans = []
    for members in groups.values():
        idx = [m.index for m in members]
        assert idx == list(range(idx[0], idx[0] + len(idx)))      # contiguous
        ys = np.array([m.ugvs[0].y for m in members])
        steps = np.hypot(np.diff([m.ugvs[0].x for m in members]), np.diff(ys))
        assert np.all(steps < 4.0)
        speeds = [np.hypot(m.ugvs[0].vx, m.ugvs[0].vy) for m in members]
        assert 0.25 < min(speeds) and max(speeds) < 0.75
        spans.append(ys.max() - ys.min())
    assert max(spans) > 4.0
    all_y = [u.y for f in frames for u in f.ugvs]
    assert min(all_y) >= Y_RANGE[0] - 0.2 and max(all_y) <= Y_RANGE[1] + 0.1
    assert min(all_y) < 1.0 and max(all_y) > 7.0


def test_bad_arguments(scene: Scene) -> None:
    with pytest.raises(ValueError, match="n must be"):
        sample_frames(-1, 0, scene)
    with pytest.raises(ValueError, match="mix"):
        sample_frames(5, 0, scene, mix={"random": 0.9, "edge": 0.5})


def test_dock_frames_line_up_with_the_frame(scene: Scene) -> None:
    frames = sample_frames(300, 4, scene, mix={"dock": 0.5, "negative": 0.1})
    dock = [f for f in frames if f.kind == "dock"]
    assert 0.35 < len(dock) / len(frames) < 0.65
    assert not any(f.kind in ("random", "edge", "multi") for f in frames)  # left out: none
    view = ViewChecker(scene)
    for f in dock:
        (u,) = f.ugvs
        assert -0.1 <= u.y <= 1.8 and abs(u.x) < 0.6
        facing = min(abs(u.yaw), abs(abs(u.yaw) - np.pi))     # lined up: yaw near 0 or pi
        assert facing < 0.8
        assert view.corners_in_view(u.x, u.y, u.yaw) >= 2
    assert sum(abs(f.ugvs[0].y) < 0.3 for f in dock) > 10       # docked poses are among them


def test_unknown_kind_in_mix(scene: Scene) -> None:
    with pytest.raises(ValueError, match="unknown frame kinds"):
        sample_frames(5, 0, scene, mix={"docking": 0.2})
