"""Assembly on the training targets of recovery.kpnet.targets (the conventions must agree):
projected UGV poses -> circle-mask heatmaps + PAFs -> QuadAssembler -> the corners back."""

from __future__ import annotations

import numpy as np
import pytest

from recovery.config import load_config
from recovery.geometry import Scene
from recovery.keypoints.assembly import QuadAssembler
from recovery.keypoints.preprocess import grid_to_input
from recovery.kpnet import targets


def _poses(n, seed=7):
    rng = np.random.default_rng(seed)
    return [(rng.uniform(-0.8, 0.8), rng.uniform(-0.5, 3.0), rng.uniform(-np.pi, np.pi))
            for _ in range(n)]


@pytest.mark.parametrize("kind", ["circle", "gaussian"])
def test_training_targets_assemble_to_the_true_corners(kind):
    scene = Scene.from_config(load_config())
    spec = targets.TargetSpec(kind=kind)
    # refine_floor 0: a plain weighted centroid recovers the sub-cell position these targets
    # keep (the tuned default 0.5 suits the blurrier outputs of the trained network).
    asm = QuadAssembler(refine_floor=0.0)
    errors = []
    for x, y, yaw in _poses(12):
        px, front = scene.project_corners(scene.ugv_pose(x, y, yaw))
        assert front.all() and scene.camera.in_image(px, margin=2).all()
        hm, pafs = targets.make_targets([px], [np.ones(4, bool)], [np.ones(4, bool)], (45, 80),
                                        spec)
        dets = asm(hm, pafs)
        assert len(dets) == 1 and dets[0].visible_mask().all()
        errors.append(np.abs(grid_to_input(dets[0].corners, 8) - px).max())
    assert max(errors) < 1.0  # input pixels; the targets keep the sub-cell position


def test_two_training_target_ugvs_stay_apart():
    scene = Scene.from_config(load_config())
    a, _ = scene.project_corners(scene.ugv_pose(-0.6, 0.8, 0.3))
    b, _ = scene.project_corners(scene.ugv_pose(0.7, 2.0, -1.2))
    ones = np.ones(4, bool)
    hm, pafs = targets.make_targets([a, b], [ones, ones], [ones, ones], (45, 80))
    dets = QuadAssembler()(hm, pafs)
    assert len(dets) == 2
    got = sorted((grid_to_input(d.corners, 8) for d in dets), key=lambda c: c[:, 0].mean())
    want = sorted((a, b), key=lambda c: c[:, 0].mean())
    for g, w in zip(got, want, strict=True):
        assert np.abs(g - w).max() < 1.0
