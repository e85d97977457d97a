"""Behaviour shared by both trackers: start, converge, gate, dropouts, late input, bad input."""

import math

import numpy as np
import pytest

from estimators import EkfTracker, NotInitialisedError, make_tracker
from estimators.smoother import FixedLagSmootherTracker
from tests.estimators.fixtures import default_camera, noisy_corners, straight_drive

KINDS = ["ekf", "smoother"]
P0 = np.diag([0.05, 0.05, 0.05]) ** 2


def _started(kind, times, states, **kw):
    tr = make_tracker(kind, default_camera(), **kw)
    tr.reset(times[0], states[0, :3], P0, v=states[0, 3], omega=states[0, 4])
    return tr


def _run(tr, times, states, rng, start=1, stop=None):
    cam = tr.camera
    for k in range(start, len(times) if stop is None else stop):
        px, vis = noisy_corners(cam, states[k], rng)
        tr.predict(times[k])
        tr.update_corners(times[k], px, vis, 2.2)


@pytest.mark.parametrize("kind", KINDS)
def test_converges_on_a_drive(kind):
    times, states = straight_drive()
    tr = _started(kind, times, states)
    _run(tr, times, states, np.random.default_rng(1))
    e = tr.estimate()
    assert e.t == pytest.approx(times[-1])
    err = math.hypot(e.x - states[-1, 0], e.y - states[-1, 1])
    assert err < 3 * e.position_std and err < 0.05
    assert abs(e.v - states[-1, 3]) < 3 * math.sqrt(e.cov[3, 3])
    assert e.cov.shape == (5, 5) and np.all(np.linalg.eigvalsh(e.cov) > 0)
    assert e.stats.updates == len(times) - 1


@pytest.mark.parametrize("kind", KINDS)
def test_starts_from_corners_alone(kind):
    times, states = straight_drive(n=10)
    tr = make_tracker(kind, default_camera())
    assert not tr.initialised
    with pytest.raises(NotInitialisedError):
        tr.estimate()
    rng = np.random.default_rng(2)
    px, vis = noisy_corners(tr.camera, states[0], rng)
    two = vis.copy()
    two[[0, 1]] = False
    assert tr.update_corners(0.0, px, two, 2.2).reason == "not initialised"
    out = tr.update_corners(0.0, px, vis, 2.2)
    assert out.reason == "initialised" and tr.initialised
    e = tr.estimate()
    assert math.hypot(e.x - states[0, 0], e.y - states[0, 1]) < 0.05
    assert abs(math.remainder(e.yaw - states[0, 2], 2 * math.pi)) < 0.05


@pytest.mark.parametrize("kind", KINDS)
def test_partial_corner_sets_update_the_state(kind):
    times, states = straight_drive(n=40)
    tr = _started(kind, times, states)
    rng = np.random.default_rng(3)
    for k in range(1, 40):
        px, vis = noisy_corners(tr.camera, states[k], rng)
        keep = vis.copy()
        keep[: 1 + k % 3] = False          # 3, 2 or 1 visible corners
        tr.predict(times[k])
        out = tr.update_corners(times[k], px, keep, 2.2)
        assert out.accepted and out.used_corners == keep.sum()
    e = tr.estimate()
    assert math.hypot(e.x - states[-1, 0], e.y - states[-1, 1]) < 3 * e.position_std


@pytest.mark.parametrize("kind", KINDS)
def test_planted_outliers_are_gated_and_counted(kind):
    times, states = straight_drive()
    tr = _started(kind, times, states)
    rng = np.random.default_rng(4)
    _run(tr, times, states, rng, stop=60)
    before = tr.estimate()
    px, vis = noisy_corners(tr.camera, states[60], rng)
    px[1] += (35.0, -20.0)                     # one corner 40 px off
    tr.predict(times[60])
    out = tr.update_corners(times[60], px, vis, 2.2)
    assert out.accepted and out.rejected_corners == 1 and out.used_corners == 3
    assert out.corners_used == (True, False, True, True)
    assert tr.stats.rejected_corners == before.stats.rejected_corners + 1
    # a whole pose measurement 1 m off is rejected
    out = tr.update_pose(times[61], states[61, :3] + (1.0, 0.0, 0.0), P0 / 4)
    assert not out.accepted and out.reason == "gated"
    assert tr.stats.rejected_measurements == before.stats.rejected_measurements + 1
    assert tr.stats.consecutive_rejections == 1
    e = tr.estimate(times[61])
    assert math.hypot(e.x - states[61, 0], e.y - states[61, 1]) < 3 * e.position_std


@pytest.mark.parametrize("kind", KINDS)
def test_dropout_grows_covariance_and_recovers(kind):
    times, states = straight_drive(n=150)
    tr = _started(kind, times, states)
    rng = np.random.default_rng(5)
    _run(tr, times, states, rng, stop=60)
    std_before = tr.estimate().position_std
    tr.predict(times[120])                     # 2 s without frames
    e = tr.estimate()
    assert e.position_std > 5 * std_before
    # the prediction carried the UGV along (constant velocity on an arc: exact here)
    assert math.hypot(e.x - states[120, 0], e.y - states[120, 1]) < 3 * e.position_std
    _run(tr, times, states, rng, start=120)
    assert tr.stats.rejected_measurements == 0
    e = tr.estimate()
    assert math.hypot(e.x - states[-1, 0], e.y - states[-1, 1]) < 3 * e.position_std


@pytest.mark.parametrize("kind", KINDS)
def test_pose_updates_with_yaw_across_pi(kind):
    tr = make_tracker(kind, default_camera())
    tr.reset(0.0, (0.0, 3.0, math.pi - 0.01), P0)
    for k in range(1, 30):
        yaw = math.remainder(math.pi - 0.01 + 0.01 * k, 2 * math.pi)  # wraps to -pi
        out = tr.update_pose(k / 30, (0.0, 3.0, yaw), P0)
        assert out.accepted, out
    e = tr.estimate()
    assert abs(math.remainder(e.yaw - (math.pi + 0.28), 2 * math.pi)) < 0.05
    assert -math.pi < e.yaw <= math.pi


@pytest.mark.parametrize("kind", KINDS)
def test_too_old_measurements_are_dropped(kind):
    times, states = straight_drive(n=40)
    tr = _started(kind, times, states, max_measurement_age_s=0.3)
    rng = np.random.default_rng(6)
    _run(tr, times, states, rng, stop=30)
    px, vis = noisy_corners(tr.camera, states[10], rng)
    out = tr.update_corners(times[10], px, vis, 2.2)
    assert out.reason == "too old" and not out.accepted
    assert tr.stats.too_old == 1


def test_ekf_late_measurement_equals_in_order_processing():
    times, states = straight_drive(n=60)
    rng = np.random.default_rng(7)
    meas = [noisy_corners(default_camera(), s, rng) for s in states]
    a = _started("ekf", times, states)
    b = _started("ekf", times, states)
    for k in range(1, 60):
        a.update_corners(times[k], *meas[k], 2.2)
    order = list(range(1, 60))
    order.remove(40)
    order.insert(order.index(45) + 1, 40)      # frame 40 arrives after frame 45 (0.17 s late)
    outs = {k: b.update_corners(times[k], *meas[k], 2.2) for k in order}
    assert outs[40].late and outs[40].accepted
    assert b.stats.late == 1
    ea, eb = a.estimate(), b.estimate()
    np.testing.assert_allclose(eb.state5, ea.state5, atol=1e-10)
    np.testing.assert_allclose(eb.cov, ea.cov, atol=1e-12)
    # the filtered past is available too
    np.testing.assert_allclose(b.estimate(times[55]).state5, a.estimate(times[55]).state5,
                               atol=1e-10)


def test_smoother_late_measurement_lands_in_place():
    times, states = straight_drive(n=60)
    rng = np.random.default_rng(8)
    meas = [noisy_corners(default_camera(), s, rng) for s in states]
    a = _started("smoother", times, states)
    b = _started("smoother", times, states)
    c = _started("smoother", times, states)   # never gets frames 38..41
    late = [38, 39, 40, 41]
    for k in range(1, 60):
        a.update_corners(times[k], *meas[k], 2.2)
        if k not in late:
            b.update_corners(times[k], *meas[k], 2.2)
            c.update_corners(times[k], *meas[k], 2.2)
        if k == 45:
            for j in late:
                assert b.update_corners(times[j], *meas[j], 2.2).late
    assert b.stats.late == 4
    sa = {round(e.t, 6): e for e in a.smoothed()}
    sb = {round(e.t, 6): e for e in b.smoothed()}
    sc = {round(e.t, 6): e for e in c.smoothed()}
    t40 = round(times[40], 6)
    assert t40 in sb and t40 not in sc          # a state was inserted at the late frame's time
    sig = math.sqrt(sa[t40].cov[0, 0])
    assert abs(sb[t40].x - sa[t40].x) < 0.3 * sig
    # with the late frames, the smoothed state there is as certain as in-order processing
    assert sb[t40].cov[0, 0] == pytest.approx(sa[t40].cov[0, 0], rel=0.05)


def test_smoother_window_and_graph_stay_bounded():
    times, states = straight_drive(n=150)
    tr = _started("smoother", times, states, lag_s=1.0)
    rng = np.random.default_rng(9)
    sizes = []
    for k in range(1, 150):
        px, vis = noisy_corners(tr.camera, states[k], rng)
        tr.update_corners(times[k], px, vis, 2.2)
        sizes.append(tr._smoother.getFactors().size())
    window = tr.smoothed()
    assert window[-1].t - window[0].t <= 1.0 + 1e-6
    assert len(window) <= 32
    assert max(sizes[-40:]) <= max(sizes[40:80]) + 2


@pytest.mark.parametrize("kind", KINDS)
def test_bad_input_raises(kind):
    times, states = straight_drive(n=5)
    tr = _started(kind, times, states)
    px, vis = noisy_corners(tr.camera, states[1], np.random.default_rng(0))
    bad = px.copy()
    bad[0, 0] = np.nan
    with pytest.raises(ValueError, match="finite"):
        tr.update_corners(0.1, bad, np.ones(4, bool), 2.2)
    vis2 = np.array([False, True, True, True])
    assert tr.update_corners(0.1, bad, vis2, 2.2).accepted   # NaN of a hidden corner is fine
    with pytest.raises(ValueError, match="t"):
        tr.update_corners(float("inf"), px, vis, 2.2)
    with pytest.raises(ValueError, match="sigma_px"):
        tr.update_corners(0.2, px, vis, 0.0)
    with pytest.raises(ValueError, match="visible"):
        tr.update_corners(0.2, px, np.ones(4), 2.2)
    with pytest.raises(ValueError, match="positive definite"):
        tr.update_pose(0.2, (0.0, 1.0, 0.0), np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(ValueError, match="pose_xy_yaw"):
        tr.update_pose(0.2, (0.0, np.nan, 0.0), P0)
    with pytest.raises(ValueError, match="v_right"):
        tr.update_control(0.2, 0.1, float("inf"))
    with pytest.raises(ValueError, match="before"):
        tr.predict(0.0)


def test_make_tracker_kinds():
    assert isinstance(make_tracker("ekf", default_camera(), lag_s=1.0), EkfTracker)
    assert isinstance(make_tracker("smoother", default_camera()), FixedLagSmootherTracker)
    with pytest.raises(ValueError, match="kind"):
        make_tracker("ukf", default_camera())


@pytest.mark.parametrize("kind", KINDS)
def test_recovers_from_a_confident_wrong_state(kind):
    """Rejected measurements do not update, so the covariance grows until the gate lets the
    corners in again; the counts show what happened meanwhile."""
    times, states = straight_drive(n=120)
    tr = make_tracker(kind, default_camera())
    tr.reset(0.0, states[0, :3] + (0.4, 0.0, 0.0), np.diag([0.005, 0.005, 0.005]) ** 2,
             v=states[0, 3], omega=states[0, 4])
    _run(tr, times, states, np.random.default_rng(10))
    assert tr.stats.rejected_measurements >= 1
    e = tr.estimate()
    assert math.hypot(e.x - states[-1, 0], e.y - states[-1, 1]) < 3 * e.position_std
    assert tr.stats.consecutive_rejections == 0


def test_ekf_late_measurement_after_a_dropout_with_commands_equals_in_order():
    """The restore point can be older than the history window (after a dropout); the commands
    in force since then must still be there for the re-filter."""
    times, states = straight_drive(n=150)
    rng = np.random.default_rng(11)
    meas = [noisy_corners(default_camera(), s, rng) for s in states]
    seen = [k for k in range(1, 150) if not 20 <= k < 110]     # a 3 s dropout
    a = _started("ekf", times, states)
    b = _started("ekf", times, states)
    late = seen.index(110)              # the first frame after the dropout comes late
    for n, k in enumerate(seen):
        for j in range(seen[n - 1] + 1 if n else 1, k + 1):   # commands all along, 30 Hz
            for tr in (a, b):
                tr.update_control(times[j] - 0.01, 0.3 + 0.1 * math.sin(j / 9), 0.45)
        a.update_corners(times[k], *meas[k], 2.2)
        if n == late:
            continue
        b.update_corners(times[k], *meas[k], 2.2)
        if n == late + 2:
            assert b.update_corners(times[110], *meas[110], 2.2).late
    np.testing.assert_allclose(b.estimate().state5, a.estimate().state5, atol=1e-10)


@pytest.mark.parametrize("robust", ["cauchy", "none"])
def test_smoother_robust_kernels(robust):
    times, states = straight_drive(n=60)
    tr = _started("smoother", times, states, robust=robust)
    _run(tr, times, states, np.random.default_rng(12))
    e = tr.estimate()
    assert math.hypot(e.x - states[-1, 0], e.y - states[-1, 1]) < 3 * e.position_std


def test_smoother_arguments_are_checked():
    cam = default_camera()
    with pytest.raises(ValueError, match="lag_s"):
        FixedLagSmootherTracker(cam, lag_s=0.0)
    with pytest.raises(ValueError, match="robust"):
        FixedLagSmootherTracker(cam, robust="tukey")
    with pytest.raises(ValueError, match="relinearize_threshold"):
        FixedLagSmootherTracker(cam, relinearize_threshold=(0.1, 0.1))
    with pytest.raises(ValueError, match="gate_probability"):
        EkfTracker(cam, gate_probability=1.0)
    with pytest.raises(TypeError, match="CornerCamera"):
        EkfTracker("camera")  # type: ignore[arg-type]
