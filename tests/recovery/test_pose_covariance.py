"""The PnP covariances are robust (issue 14, finding 9): a fit that an outlier corner bends
reports a covariance that covers its error, instead of the nominal-noise one."""

from __future__ import annotations

import numpy as np
import pytest

from recovery.config import load_config
from recovery.geometry import Scene
from recovery.pose import solve_ground, solve_lm


def _nees(solver, outlier_px: float, n: int = 200, seed: int = 5) -> float:
    scene = Scene.from_config(load_config())
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        truth = np.array([rng.uniform(-0.8, 0.8), rng.uniform(1.5, 4.0), rng.uniform(-3, 3)])
        px, _ = scene.project_corners(scene.ugv_pose(*truth))
        px = px + rng.normal(0.0, 2.2, px.shape)
        if outlier_px:
            px[rng.integers(4)] += outlier_px * rng.choice([-1.0, 1.0], 2)
        r = solver(px, scene)
        if not r.ok:
            continue
        e = r.pose_xy_yaw - truth
        e[2] = (e[2] + np.pi) % (2 * np.pi) - np.pi
        if abs(e[2]) > 1.0:
            continue   # the other branch of the planar ambiguity: not a covariance matter
        out.append(float(e @ np.linalg.solve(r.cov_xy_yaw, e)))
    assert len(out) > n // 2
    return float(np.median(out))


SOLVERS = {"ground": lambda px, scene: solve_ground(px, None, scene, sigma_px=2.2),
           "lm": lambda px, scene: solve_lm(px, scene, sigma_px=2.2)}


@pytest.mark.parametrize("name", sorted(SOLVERS))
def test_an_outlier_corner_does_not_make_the_covariance_lie(name):
    # chi-square 3 dof: median 2.37; without outliers the nominal covariance is about right
    clean = _nees(SOLVERS[name], 0.0)
    assert 1.0 < clean < 4.5, clean
    bent = _nees(SOLVERS[name], 20.0)
    assert bent < 6.0, bent
