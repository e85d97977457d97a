"""The smoother's GTSAM factors: analytic Jacobians against finite differences of their errors;
the corner measurement Jacobian of the 7-D state; the package's import boundary."""

import subprocess
import sys

import gtsam
import numpy as np
import pytest

from estimators.measurement import corner_model
from estimators.motion import CommandLog, MotionModel, TrackSpeeds
from estimators.smoother import _corner_error, _motion_error, _pose_error
from tests.estimators.fixtures import default_camera

X0 = np.array([0.3, 2.2, 2.8, 0.4, -0.3, 0.9, 0.8])
X1 = np.array([0.31, 2.19, 2.79, 0.41, -0.31, 0.91, 0.79])


def _check(func, keys, xs, h=1e-6, atol=1e-5):
    factor = gtsam.CustomFactor(gtsam.noiseModel.Unit.Create(7), keys, func)
    values = gtsam.Values()
    for k, x in zip(keys, xs, strict=True):
        values.insert(k, x)
    H = [None] * len(keys)
    e0 = func(factor, values, H)
    for n, (k, x) in enumerate(zip(keys, xs, strict=True)):
        num = np.zeros((len(e0), len(x)))
        for i in range(len(x)):
            for sign in (1, -1):
                v = gtsam.Values()
                for kk, xx in zip(keys, xs, strict=True):
                    xx = xx.copy()
                    if kk == k:
                        xx[i] += sign * h
                    v.insert(kk, xx)
                num[:, i] += sign * func(factor, v, None) / (2 * h)
        np.testing.assert_allclose(H[n], num, atol=atol)


@pytest.mark.parametrize("commanded", [False, True])
def test_motion_factor_jacobians(commanded):
    log = CommandLog()
    if commanded:
        log.add(TrackSpeeds(0.0, 0.3, 0.45))
    _check(_motion_error(MotionModel(), 0.0, 0.2, log), [1, 2], [X0, X1])


def test_corner_factor_jacobians():
    cam = default_camera((-0.08, 0.02, 0.004, -0.003, 0.006))
    for j in range(4):
        _check(_corner_error(cam, j, np.array([300.0, 200.0])), [5], [X0], atol=1e-3)


def test_pose_factor_jacobian_and_wrap():
    func = _pose_error(np.array([0.3, 2.2, -3.1]))
    _check(func, [7], [X0])
    factor = gtsam.CustomFactor(gtsam.noiseModel.Unit.Create(3), [7], func)
    v = gtsam.Values()
    v.insert(7, np.array([0.3, 2.2, 3.1, 0, 0, 1, 1]))
    assert abs(func(factor, v, None)[2] - (6.2 - 2 * np.pi)) < 1e-12


def test_corner_model_jacobian_of_the_state():
    cam = default_camera()
    _, H, _ = corner_model(cam, X0)
    h = 1e-6
    for i in range(7):
        d = np.zeros(7)
        d[i] = h
        num = (corner_model(cam, X0 + d)[0] - corner_model(cam, X0 - d)[0]) / (2 * h)
        np.testing.assert_allclose(H[:, :, i], num, atol=1e-4)


def test_estimators_imports_neither_recovery_nor_hil_nor_opencv():
    code = ("import sys, estimators, estimators.smoother, estimators.simulate, "
            "estimators.consistency; "
            "bad = [m for m in sys.modules if m.split('.')[0] in ('recovery', 'hil', 'cv2')]; "
            "print(bad); sys.exit(1 if bad else 0)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
