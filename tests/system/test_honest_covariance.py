"""Honest covariances (issue 14, finding 9): the camera-to-world calibration's uncertainty is
carried into the world-frame estimate, so replay NEES against ground truth is near its 3 dof
instead of 15-36."""

from __future__ import annotations

import logging

import cv2
import numpy as np
import pytest

from hil.scenario import Scenario, ScenarioParams
from recovery.calibration import calibrate
from recovery.calibration_cov import calibration_covariance, world_pose_covariance
from recovery.config import load_config
from recovery.geometry import Scene, invert_transform
from recovery.offline.recording import RecordingWriter
from recovery.offline.replay import load_recording, replay
from recovery.pose import solve_ground

#: The synthetic perception's corner noise (ScenarioParams.corner_noise_px): replays score the
#: covariance with the noise the data has (the shipped 2.2 px is a conservative default).
SYNTHETIC_SIGMA_PX = 1.5


def _error6(T_est: np.ndarray, T_true: np.ndarray) -> np.ndarray:
    """delta with T_true = T_est @ exp(delta): (rotation vector, translation)."""
    E = invert_transform(T_est) @ T_true
    rv, _ = cv2.Rodrigues(E[:3, :3])
    return np.r_[rv.ravel(), E[:3, 3]]


@pytest.mark.parametrize("hidden", [None, 1])
def test_calibration_covariance_matches_the_calibration_error(hidden):
    """Monte Carlo: noisy calibration frames, the realised camera error's Mahalanobis distance
    under the covariance averages 6 (6 dof); also with one corner hidden in every frame (3
    corners: exactly determined, a larger covariance that still holds)."""
    config = load_config()
    scene = Scene.from_config(config)
    T_true = invert_transform(scene.T_cam_world)
    truth_px, _ = scene.project_corners(np.eye(4))
    rng = np.random.default_rng(3)
    maha = []
    for _ in range(120):
        frames = truth_px + rng.normal(0.0, SYNTHETIC_SIGMA_PX, (10, 4, 2))
        if hidden is not None:
            frames[:, hidden] = np.nan
        cal = calibrate(frames, scene, min_corners=3 if hidden is not None else 4)
        calibrated = Scene.from_config(config, T_world_cam=cal.T_world_cam)
        cov = calibration_covariance(frames, calibrated)
        d = _error6(cal.T_world_cam, T_true)
        maha.append(float(d @ np.linalg.solve(cov, d)))
    assert 4.8 < np.mean(maha) < 7.2, np.mean(maha)


def test_a_systematic_detector_error_is_covered_by_the_bias_term():
    """A detector that errs the same way in every frame of the static scene (the shipped one on
    rendered frames scatters < 1 px between frames): the frames' scatter says nothing, the
    bias term does."""
    config = load_config()
    scene = Scene.from_config(config)
    T_true = invert_transform(scene.T_cam_world)
    truth_px, _ = scene.project_corners(np.eye(4))
    rng = np.random.default_rng(4)
    maha = {0.0: [], 1.0: []}
    for _ in range(120):
        bias = rng.normal(0.0, 1.0, (4, 2))
        frames = truth_px + bias + rng.normal(0.0, 0.1, (10, 4, 2))
        cal = calibrate(frames, scene)
        calibrated = Scene.from_config(config, T_world_cam=cal.T_world_cam)
        d = _error6(cal.T_world_cam, T_true)
        for b in maha:
            cov = calibration_covariance(frames, calibrated, bias_px=b)
            maha[b].append(float(d @ np.linalg.solve(cov, d)))
    assert np.mean(maha[0.0]) > 20.0
    assert 4.5 < np.mean(maha[1.0]) < 7.5, np.mean(maha[1.0])


def test_world_pose_covariance_predicts_the_ground_plane_error():
    """The ground-plane pose solved through a calibration that is off by delta is off by what
    the covariance says: NEES of (x, y, yaw) over draws of delta averages 3."""
    config = load_config()
    scene = Scene.from_config(config)
    T_world_cam = invert_transform(scene.T_cam_world)
    truth_px, _ = scene.project_corners(np.eye(4))
    frames = truth_px + np.random.default_rng(0).normal(0.0, 1.5, (10, 4, 2))
    cov6 = calibration_covariance(frames, scene)
    L = np.linalg.cholesky(cov6)
    rng = np.random.default_rng(1)
    pose = (0.4, 3.5, 0.6)
    P = world_pose_covariance(scene, cov6, *pose)
    nees = []
    for _ in range(150):
        d = L @ rng.standard_normal(6)
        E = np.eye(4)
        E[:3, :3] = cv2.Rodrigues(d[:3])[0]
        E[:3, 3] = d[3:]
        true_scene = Scene.from_config(config, T_world_cam=T_world_cam @ E)  # the real camera
        px, _ = true_scene.project_corners(true_scene.ugv_pose(*pose))
        solved = solve_ground(px, None, scene, sigma_px=0.01)        # through the calibrated one
        e = solved.pose_xy_yaw - np.array(pose)
        nees.append(float(e @ np.linalg.solve(P, e)))
    assert 2.4 < np.mean(nees) < 3.6, np.mean(nees)
    # metres from the camera the calibration's part is centimetres; at the dock it vanishes
    assert np.sqrt(P[1, 1]) > 0.02
    assert np.sqrt(world_pose_covariance(scene, cov6, 0.0, 0.0, 0.0)[:2, :2].max()) < 0.01


def _replay_nees(tmp_path, seeds, perception: str = "synthetic") -> list[float]:
    logging.disable(logging.WARNING)
    try:
        out = []
        for seed in seeds:
            path = tmp_path / f"s{seed}.mcap"
            params = ScenarioParams(seed=seed, perception=perception,
                                    max_time_s=30.0 if perception == "synthetic" else 45.0)
            with RecordingWriter(path) as rec:
                result = Scenario(load_config(), params, recording=rec).run()
            assert result.docked, result.summary()   # the honest std does not stop the run
            overrides = ({"noise.corner_sigma_px": SYNTHETIC_SIGMA_PX}
                         if perception == "synthetic" else None)
            r = replay(load_recording(path), load_config(), "ekf", overrides)
            out.append(r.metrics().nees_mean)
        return out
    finally:
        logging.disable(logging.NOTSET)


def test_replayed_nees_is_near_3_dof(tmp_path):
    """Three synthetic closed-loop runs (calibration error 3-6 cm): before, NEES 12-16."""
    nees = _replay_nees(tmp_path, (0, 1, 2))
    assert 1.0 < np.mean(nees) < 6.0, nees


@pytest.mark.slow
def test_replayed_nees_bar_over_10_runs(tmp_path):
    """The issue's bar: median NEES (3 dof) within [1.5, 4.5] over 10 replays (measured 1.67;
    before: 14.7)."""
    nees = _replay_nees(tmp_path, range(10))
    assert 1.5 <= np.median(nees) <= 4.5, nees


@pytest.mark.slow
def test_replayed_nees_bar_over_10_rendered_runs(tmp_path):
    """The bar on rendered runs with the shipped detector and configuration (about 15 min here;
    measured 1.97, before: 15.5)."""
    nees = _replay_nees(tmp_path, range(10), perception="rendered")
    assert 1.5 <= np.median(nees) <= 4.5, nees
