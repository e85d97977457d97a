"""Monte-Carlo consistency: mean NEES inside the 95 % chi-square interval on drives drawn from
the motion model the trackers assume, with the pixel noise they assume."""

import math

import numpy as np
import pytest

from estimators import make_tracker
from estimators.consistency import chi2_interval, nees, nis, state_error
from estimators.motion import CommandLog, MotionModel, TrackSpeeds
from estimators.simulate import sample_drive
from tests.estimators.fixtures import default_camera, noisy_corners

P0 = np.diag([0.05, 0.05, 0.05]) ** 2
SPEED0, TURN0, SLIP0 = 0.3, 0.3, 0.1


def _command_log(times, rng):
    log = CommandLog()
    phase = rng.uniform(0, 6)
    for t in times:
        vc = 0.3 + 0.1 * math.sin(0.9 * t + phase)
        wc = 0.6 * math.sin(0.6 * t + phase)
        log.add(TrackSpeeds(float(t), vc - 0.2 * wc, vc + 0.2 * wc))
    return log


def _monte_carlo(kind: str, runs: int, frames: int, seed: int, measure: str = "corners",
                 commands: bool = False):
    cam = default_camera()
    model = MotionModel()
    times = np.arange(frames) / 30.0
    nees_runs, nis_per_dof = [], []
    for r in range(runs):
        rng = np.random.default_rng(seed + r)
        slip = 1.0 + SLIP0 * rng.standard_normal(2) if commands else (1.0, 1.0)
        x0 = np.array([rng.uniform(-0.5, 0.5), rng.uniform(2.5, 4.0), math.pi + rng.uniform(-1, 1),
                       0.3, 0.0, *slip])
        log = _command_log(times, rng) if commands else None
        states = sample_drive(model, x0, times, rng, commands=log)
        tr = make_tracker(kind, cam, motion=model, init_speed_sigma=SPEED0,
                          init_turn_sigma=TURN0, init_slip_sigma=SLIP0)
        start = states[0, :3] + rng.multivariate_normal(np.zeros(3), P0)
        tr.reset(0.0, start, P0, v=states[0, 3] + SPEED0 * rng.standard_normal(),
                 omega=states[0, 4] + TURN0 * rng.standard_normal())
        values = []
        for k in range(1, frames):
            if log is not None:
                c = log.active(float(times[k - 1]))[0]
                tr.update_control(c.t, c.v_left, c.v_right)
            if measure == "corners":
                px, vis = noisy_corners(cam, states[k], rng)
                if vis.sum() == 0:
                    break
                out = tr.update_corners(times[k], px, vis, 2.2)
            else:
                R = np.diag([0.03, 0.03, 0.03]) ** 2
                z = states[k, :3] + rng.multivariate_normal(np.zeros(3), R)
                out = tr.update_pose(times[k], z, R)
            if out.accepted:
                nis_per_dof.append(out.nis / out.dof)
            e = tr.estimate()
            values.append(nees(state_error(states[k, :5], e.state5), e.cov))
        nees_runs.append(np.mean(values[10:]))
    return float(np.mean(nees_runs)), float(np.mean(nis_per_dof))


@pytest.mark.parametrize("kind", ["ekf", "smoother"])
def test_corner_trackers_are_consistent(kind):
    runs = 6
    mean_nees, mean_nis = _monte_carlo(kind, runs, 75, seed=1000)
    lo, hi = chi2_interval(5, runs)
    assert lo <= mean_nees <= hi, (mean_nees, lo, hi)
    assert 0.7 < mean_nis < 1.3


def test_ekf_on_poses_is_consistent():
    runs = 6
    mean_nees, mean_nis = _monte_carlo("ekf", runs, 75, seed=2000, measure="pose")
    lo, hi = chi2_interval(5, runs)
    assert lo <= mean_nees <= hi, (mean_nees, lo, hi)
    assert 0.7 < mean_nis < 1.3


@pytest.mark.parametrize("kind", ["ekf", "smoother"])
def test_corner_trackers_are_consistent_with_commands_and_slip(kind):
    runs = 6
    mean_nees, mean_nis = _monte_carlo(kind, runs, 75, seed=4000, commands=True)
    lo, hi = chi2_interval(5, runs)
    assert lo <= mean_nees <= hi, (mean_nees, lo, hi)
    assert 0.7 < mean_nis < 1.3


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["ekf", "smoother"])
def test_corner_trackers_are_consistent_many_runs(kind):
    runs = 40
    mean_nees, _ = _monte_carlo(kind, runs, 150, seed=3000)
    lo, hi = chi2_interval(5, runs)
    assert lo <= mean_nees <= hi, (mean_nees, lo, hi)


def test_metric_helpers():
    assert nees(np.array([1.0, 2.0]), np.diag([1.0, 4.0])) == pytest.approx(2.0)
    assert nis(np.array([3.0]), np.array([[9.0]])) == pytest.approx(1.0)
    e = state_error(np.array([0.0, 0.0, math.pi - 0.1]), np.array([1.0, 0.0, -math.pi + 0.1]))
    np.testing.assert_allclose(e, (1.0, 0.0, 0.2), atol=1e-12)
    lo, hi = chi2_interval(3, 10)
    assert lo < 3.0 < hi and hi - lo < 3.5
    with pytest.raises(ValueError, match="covariance"):
        nees(np.zeros(2), np.eye(3))
