"""PnP: LM, EPnP and the ground-constrained solve."""

import math

import cv2
import numpy as np
import pytest

from estimators.angles import wrap_angle
from recovery.config import load_config
from recovery.geometry import Scene, euler_zxy_to_matrix, make_transform
from recovery.pose import PoseError, solve_epnp, solve_ground, solve_lm, solve_lm_from


@pytest.fixture(scope="module")
def scene() -> Scene:
    return Scene.from_config(load_config())


def poses(scene, n=40, seed=0):
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        x, y, yaw = rng.uniform(-1.5, 1.5), rng.uniform(0.0, 6.0), rng.uniform(-math.pi, math.pi)
        T = scene.ugv_pose(x, y, yaw)
        px, front = scene.project_corners(T)
        if front.all() and scene.camera.in_image(px, 2).all():
            out.append((T, px))
    return out


def test_noiseless_corners_give_the_exact_pose(scene):
    for T, px in poses(scene):
        for result in (solve_lm(px, scene), solve_ground(px, None, scene)):
            assert result.ok
            np.testing.assert_allclose(result.T_world_ugv, T, atol=1e-5)
            assert result.reproj_px < 1e-3
        # EPnP is the paper's baseline: on 4 coplanar corners it is not exact even without noise.
        epnp = solve_epnp(px, scene)
        assert epnp.ok and math.isfinite(epnp.reproj_px)


def test_lm_avoids_the_ippe_offset_of_corners_off_the_plane(scene):
    """IPPE fed the corners at z = +H/2 has returned poses ~100 px off; our solve must not."""
    worst_raw, worst_ours = 0.0, 0.0
    for _, px in poses(scene, seed=3):
        ours = solve_lm(px, scene)
        worst_ours = max(worst_ours, ours.reproj_px)
        n, rvecs, tvecs, _ = cv2.solvePnPGeneric(scene.corners_ugv, px.reshape(-1, 1, 2),
                                                 scene.camera.K, scene.camera.distortion,
                                                 flags=cv2.SOLVEPNP_IPPE)
        for i in range(n):
            proj, _ = cv2.projectPoints(scene.corners_ugv, rvecs[i], tvecs[i], scene.camera.K,
                                        scene.camera.distortion)
            worst_raw = max(worst_raw, float(np.abs(proj.reshape(-1, 2) - px).max()))
    assert worst_ours < 1e-3
    # Documents the pitfall on this OpenCV: note when it goes away.
    print(f"raw IPPE with off-plane corners: worst reprojection {worst_raw:.1f} px")


def test_planar_ambiguity_keeps_the_upright_solution(scene):
    rng = np.random.default_rng(5)
    for _, px in poses(scene, n=30, seed=5):
        result = solve_lm(px + rng.normal(0, 2.2, px.shape), scene)
        assert result.T_world_ugv[2, 2] > 0.9  # the UGV's up axis points up
        assert result.ambiguity_ratio is None or result.ambiguity_ratio > 0


def test_ground_solve_from_two_and_three_corners(scene):
    T, px = poses(scene, n=1, seed=7)[0]
    for visible in ([True, True, True, False], [False, True, True, False],
                    [True, False, False, True]):
        r = solve_ground(px, visible, scene)
        assert r.ok and r.n_corners == sum(visible)
        np.testing.assert_allclose(r.T_world_ugv, T, atol=1e-5)
    # NaN pixels of corners marked invisible are ignored.
    px_nan = px.copy()
    px_nan[3] = np.nan
    assert solve_ground(px_nan, [True, True, True, False], scene).ok


def test_ground_covariance_predicts_the_error(scene):
    """NEES of the ground solve over noisy trials is near its 3 degrees of freedom."""
    rng = np.random.default_rng(11)
    nees = []
    for T, px in poses(scene, n=60, seed=11):
        for _ in range(5):
            r = solve_ground(px + rng.normal(0, 2.2, px.shape), None, scene, sigma_px=2.2)
            e = r.pose_xy_yaw - np.array([T[0, 3], T[1, 3], math.atan2(T[1, 0], T[0, 0])])
            e[2] = wrap_angle(e[2])
            nees.append(e @ np.linalg.solve(r.cov_xy_yaw, e))
    assert 2.4 < np.mean(nees) < 3.6
    assert np.any(np.abs(r.cov_xy_yaw[0, 1:]) > 1e-9)  # full, not a diagonal stand-in


def test_lm_covariance_is_full_and_positive(scene):
    T, px = poses(scene, n=1, seed=2)[0]
    r = solve_lm(px, scene)
    assert r.cov.shape == (6, 6) and np.all(np.linalg.eigvalsh(r.cov) > 0)
    corr = r.cov / np.sqrt(np.outer(np.diag(r.cov), np.diag(r.cov)))
    assert np.max(np.abs(corr - np.eye(6))) > 0.3  # depth couples with attitude


def test_ground_is_more_accurate_than_lm_far_away(scene):
    rng = np.random.default_rng(4)
    err_lm, err_ground = [], []
    for _ in range(60):
        T = scene.ugv_pose(rng.uniform(-0.5, 0.5), 5.0 + rng.uniform(-0.2, 0.2),
                           rng.uniform(-math.pi, math.pi))
        px, _ = scene.project_corners(T)
        noisy = px + rng.normal(0, 2.2, px.shape)
        err_lm.append(np.hypot(*(solve_lm(noisy, scene).T_world_ugv[:2, 3] - T[:2, 3])))
        err_ground.append(np.hypot(*(solve_ground(noisy, None, scene).T_world_ugv[:2, 3]
                                     - T[:2, 3])))
    assert np.median(err_ground) < np.median(err_lm) / 3


@pytest.mark.parametrize("pixels, visible, message", [
    (np.full((4, 2), np.nan), None, "NaN"),
    (np.zeros((3, 2)), None, "shape"),
    (np.array([[100.0, 100], [100, 100], [100.5, 100], [100, 100.5]]), None, "degenerate"),
    (np.array([[100.0, 100], [150, 150], [200, 200], [250, 250]]), None, "degenerate"),
])
def test_bad_input_raises_pose_error(scene, pixels, visible, message):
    for solve in (lambda p: solve_lm(p, scene), lambda p: solve_epnp(p, scene),
                  lambda p: solve_ground(p, visible, scene)):
        with pytest.raises(PoseError, match=message):
            solve(pixels)


def _nudged(T, seed):
    """``T`` moved by a few cm and a couple of degrees: a start near the true pose."""
    rng = np.random.default_rng(seed)
    d = make_transform(euler_zxy_to_matrix(*rng.uniform(-0.03, 0.03, 3)),
                       rng.uniform(-0.05, 0.05, 3))
    return d @ T


def test_lm_from_a_near_start_solves_three_or_four_corners_exactly(scene):
    for n, (T, px) in enumerate(poses(scene, n=20, seed=4)):
        for hidden in (None, n % 4):
            visible = np.ones(4, bool)
            if hidden is not None:
                visible[hidden] = False
            shown = np.where(visible[:, None], px, np.nan)   # a hidden corner's row is NaN
            result = solve_lm_from(shown, visible, scene, _nudged(T, n))
            assert result.ok and result.n_corners == visible.sum()
            np.testing.assert_allclose(result.T_world_ugv, T, atol=1e-5)
            assert result.reproj_px < 1e-3
            assert result.cov.shape == (6, 6) and np.all(np.isfinite(result.cov))
            assert np.all(np.linalg.eigvalsh(result.cov) > 0)


def test_three_corners_leave_the_pose_less_certain_than_four(scene):
    T, px = poses(scene, n=1, seed=5)[0]
    four = solve_lm_from(px, None, scene, T)
    three = solve_lm_from(px, [True, True, True, False], scene, T)
    assert np.trace(three.cov) > np.trace(four.cov)


def test_lm_from_refuses_what_it_cannot_solve(scene):
    T, px = poses(scene, n=1)[0]
    with pytest.raises(PoseError, match="needs at least 3"):
        solve_lm_from(px, [True, True, False, False], scene, T)
    with pytest.raises(PoseError, match="NaN"):
        solve_lm_from(np.where([[1], [1], [1], [0]], px, np.nan), None, scene, T)
    with pytest.raises(PoseError, match="start pose"):
        solve_lm_from(px, None, scene, np.full((4, 4), np.nan))


def test_too_few_corners(scene):
    T, px = poses(scene, n=1)[0]
    with pytest.raises(PoseError, match="needs at least 2"):
        solve_ground(px, [True, False, False, False], scene)


def test_corners_above_the_horizon_have_no_ground_pose(scene):
    px = np.array([[300.0, -150.0], [340.0, -150.0], [340.0, -200.0], [300.0, -200.0]])
    with pytest.raises(PoseError, match="horizon"):
        solve_ground(px, None, scene)
