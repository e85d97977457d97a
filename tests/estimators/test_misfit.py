"""Corner sets that no ground pose fits to their nominal noise (a far sliver's short side a few
pixels off, a camera calibrated a degree off): the gate tests them against the track at the
noise their own fit shows, instead of rejecting every frame of a UGV the track started from."""

import math

import numpy as np
import pytest

from estimators import make_tracker
from estimators.ground import solve_ground_pose, variance_factor
from estimators.measurement import chi2_gates, gate_corners, misfit_factor
from tests.estimators.fixtures import default_camera

KINDS = ["ekf", "smoother"]
SIGMA = 2.2
#: a UGV 7.5 m from the camera, turned 131 deg (a run of the rendered sweep that locked out)
POSE = (-1.2, 5.5, math.radians(131.0))


def misfit_corners(cam, scale: float = 1.3) -> np.ndarray:
    """The UGV's corners with its quad grown ``scale`` about its centre: a shape the ground
    plane cannot give at any pose (RMS error 2.8 sigma at 1.3)."""
    px, _, front = cam.project(*POSE)
    assert front.all()
    centre = px.mean(axis=0)
    return centre + (px - centre) * scale


def test_the_set_misfits_beyond_the_nominal_gate_but_can_start_a_track():
    cam = default_camera()
    fit = solve_ground_pose(cam, misfit_corners(cam), np.ones(4, dtype=bool), SIGMA)
    assert fit.rms_px < 4.0 * SIGMA                          # a start takes fits up to 4 sigma
    misfit_nis = 4 * fit.rms_px ** 2 / SIGMA ** 2            # what no state can explain
    assert misfit_nis > chi2_gates(0.997)[8]
    assert variance_factor(fit.rms_px, 4, 3, SIGMA) > 5.0
    assert misfit_factor(cam, misfit_corners(cam), np.ones(4, dtype=bool), SIGMA) \
        == pytest.approx(variance_factor(fit.rms_px, 4, 3, SIGMA))


def prior_at_pose(position_std: float, yaw_std: float) -> tuple[np.ndarray, np.ndarray]:
    """A 7-state at :data:`POSE` and its covariance (m, rad; speeds and slips loosely known)."""
    x = np.zeros(7)
    x[:3] = POSE
    return x, np.diag([position_std, position_std, yaw_std, 0.1, 0.1, 0.01, 0.01]) ** 2


def test_a_set_that_fits_is_never_rescaled():
    cam = default_camera()
    px, _, _ = cam.project(*POSE)
    x, P = prior_at_pose(0.1, 0.05)
    g = gate_corners(cam, x, P, px, np.ones(4, dtype=bool), np.full(4, SIGMA), chi2_gates(0.997))
    assert g.accepted and g.noise_scale == 1.0
    assert np.allclose(np.diag(g.R), SIGMA ** 2)


def _misfit_run(kind):
    cam = default_camera()
    tr = make_tracker(kind, cam)
    rng = np.random.default_rng(3)
    base, vis = misfit_corners(cam), np.ones(4, dtype=bool)
    assert tr.update_corners(0.0, base, vis, SIGMA).reason == "initialised"
    outcomes = []
    for k in range(1, 30):
        tr.predict(0.1 * k)
        outcomes.append(tr.update_corners(0.1 * k, base + 0.3 * rng.standard_normal((4, 2)),
                                          vis, SIGMA))
    return tr, outcomes


@pytest.mark.parametrize("kind", KINDS)
def test_without_the_misfit_scale_the_track_locks_out(kind, monkeypatch):
    import estimators.ekf
    import estimators.smoother

    def nominal_only(*args):
        return gate_corners(*args, rescale_misfit=False)

    monkeypatch.setattr(estimators.ekf, "gate_corners", nominal_only)
    monkeypatch.setattr(estimators.smoother, "gate_corners", nominal_only)
    tr, outcomes = _misfit_run(kind)
    lost = [o for o in outcomes if not o.accepted or o.used_corners < 4]
    assert len(lost) > 20         # each frame of the UGV it started from rejected or cut down


@pytest.mark.parametrize("kind", KINDS)
def test_a_track_started_from_a_misfitting_set_keeps_taking_its_frames(kind):
    tr, outcomes = _misfit_run(kind)
    assert all(o.accepted and o.used_corners == 4 for o in outcomes), \
        [(o.reason, o.used_corners) for o in outcomes]
    assert all(o.noise_scale > 1.5 for o in outcomes)
    cam = tr.camera
    base, vis = misfit_corners(cam), np.ones(4, dtype=bool)
    assert tr.stats.consecutive_rejections == 0
    e = tr.estimate()
    fit = solve_ground_pose(cam, base, vis, SIGMA)
    assert math.hypot(e.x - fit.pose[0], e.y - fit.pose[1]) < 0.1


@pytest.mark.parametrize("kind", KINDS)
def test_a_misfitting_set_elsewhere_is_still_gated(kind):
    cam = default_camera()
    tr = make_tracker(kind, cam)
    vis = np.ones(4, dtype=bool)
    px, _, _ = cam.project(*POSE)
    assert tr.update_corners(0.0, px, vis, SIGMA).accepted
    for k in range(1, 10):                  # the track settles on the UGV
        tr.predict(0.1 * k)
        assert tr.update_corners(0.1 * k, px, vis, SIGMA).accepted
    tr.predict(1.0)
    away = misfit_corners(cam) + (25.0, 0.0)   # a misfitting quad 25 px to the side
    out = tr.update_corners(1.0, away, vis, SIGMA)
    assert not out.accepted and out.reason in ("gated", "no corners")


def test_a_set_with_a_corner_out_alone_is_not_rescaled():
    cam = default_camera()
    px, _, _ = cam.project(*POSE)
    x, P = prior_at_pose(0.02, 0.01)
    bad = px.copy()
    bad[1] += (12.0, 0.0)                      # an outlier corner: dropped, not diluted
    vis = np.ones(4, dtype=bool)
    assert misfit_factor(cam, bad, vis, SIGMA) > 2.0          # the outlier bends the fit
    g = gate_corners(cam, x, P, bad, vis, np.full(4, SIGMA), chi2_gates(0.997))
    assert g.rejected == 1 and not g.used[1] and g.noise_scale == 1.0
