"""The docking OCP and the MPC controller: bounds, rate limits, warm starts, slacks, failures."""

from __future__ import annotations

import math

import numpy as np
import pytest

from guidance.controller import ControllerParams
from guidance.frame import FrameGeometry
from guidance.kinematics import TrackLimits, TrackParams
from guidance.mpc import NR, DockingOcp, MpcParams, MpcSolution
from guidance.mpc_controller import MpcController
from guidance.path import PathParams

F = FrameGeometry()
TRACK = TrackParams(gauge=0.40)
LIM = TrackLimits(speed_max=0.6, accel_max=0.8)
N = 12
PARAMS = MpcParams(horizon_steps=N, dt=0.1)
#: No wall-clock solver deadline in these tests: a solve's wall time depends on the machine (a
#: garbage warm start took 55-85 ms on a slower one). Only test_late_solve_counts_as_failure
#: sets a deadline, and that one is tested with an impossible 1e-9 s.
NO_DEADLINE = None


@pytest.fixture(scope="module")
def ocp() -> DockingOcp:
    return DockingOcp(F, TRACK, LIM, PARAMS)


@pytest.fixture(scope="module")
def controller() -> MpcController:
    return MpcController(F, TRACK, LIM, PathParams(), ControllerParams(), PARAMS,
                         deadline_s=NO_DEADLINE)


def _refs_straight_in(y0: float) -> np.ndarray:
    refs = np.zeros((N + 1, NR))
    refs[:, 1] = np.maximum(y0 - 0.3 * 0.1 * np.arange(N + 1), 0.0)
    refs[:, 3:5] = -0.3
    refs[:, 5] = 1.0
    return refs


def _cold_guess(ocp: DockingOcp, x_init: np.ndarray) -> np.ndarray:
    controls = np.zeros((N, 3))
    return ocp.pack(ocp.rollout(x_init, controls), controls)


def _check_limits(sol: MpcSolution, x_init: np.ndarray) -> None:
    u = sol.controls[:, :2]
    assert np.all(np.isfinite(sol.states)) and np.all(np.isfinite(sol.controls))
    assert np.max(np.abs(u)) <= LIM.speed_max + 1e-6
    prev = np.vstack([x_init[3:5], u[:-1]])
    assert np.max(np.abs(u - prev)) <= LIM.accel_max * PARAMS.dt + 1e-6
    assert np.all(sol.controls[:, 2] >= -1e-8)
    assert sol.states[0] == pytest.approx(x_init, abs=1e-6)


def test_pack_unpack_roundtrip(ocp: DockingOcp) -> None:
    rng = np.random.default_rng(0)
    states, controls = rng.normal(size=(N + 1, 5)), rng.normal(size=(N, 3))
    s2, c2 = ocp.unpack(ocp.pack(states, controls))
    assert np.array_equal(s2, states) and np.array_equal(c2, controls)


def test_respects_bounds_and_rate_limits(ocp: DockingOcp) -> None:
    # a reference far ahead asks for more than the limits allow
    x_init = np.array([0.0, 3.0, 0.0, 0.0, 0.0])
    refs = np.zeros((N + 1, NR))
    refs[:, 1] = 3.0 - 2.0 * np.arange(N + 1) * 0.1
    refs[:, 3:5] = -1.0
    sol = ocp.solve(x_init, refs, _cold_guess(ocp, x_init))
    assert sol.success, sol.status
    _check_limits(sol, x_init)
    # it does use the limits: tracks accelerate at the rate limit at first
    assert sol.controls[0, 0] == pytest.approx(-LIM.accel_max * PARAMS.dt, abs=1e-3)


def test_prediction_matches_model(ocp: DockingOcp) -> None:
    x_init = np.array([0.3, 2.0, 0.2, 0.1, 0.2])
    refs = _refs_straight_in(2.0)
    sol = ocp.solve(x_init, refs, _cold_guess(ocp, x_init))
    assert sol.success
    rolled = ocp.rollout(x_init, sol.controls)
    assert np.allclose(rolled, sol.states, atol=1e-5)


def test_solves_from_poor_warm_start(ocp: DockingOcp) -> None:
    x_init = np.array([0.02, 1.2, 0.03, -0.1, -0.1])
    refs = _refs_straight_in(1.2)
    good = ocp.solve(x_init, refs, _cold_guess(ocp, x_init))
    rng = np.random.default_rng(1)
    states = ocp.unpack(_cold_guess(ocp, x_init))[0] + rng.normal(0, 0.3, (N + 1, 5))
    controls = rng.uniform(-0.6, 0.6, (N, 3))
    poor = ocp.solve(x_init, refs, ocp.pack(states, controls))
    assert good.success and poor.success, poor.status
    _check_limits(poor, x_init)
    assert poor.controls[:, :2] == pytest.approx(good.controls[:, :2], abs=2e-3)


def test_controller_recovers_from_garbage_warm_start(controller: MpcController) -> None:
    state = (0.02, 1.2, 0.03, 0.0, 0.0)
    controller.reset()
    clean = controller.step(0.0, state)
    clean2 = controller.step(0.1, state)
    controller.reset()
    controller.step(0.0, state)
    rng = np.random.default_rng(1)
    controller.set_warm_start(rng.uniform(-5, 5, (N + 1, 5)), rng.uniform(-2, 2, (N, 3)), 0.0)
    cmd = controller.step(0.1, state)
    assert clean.status == "ok" and cmd.status == "ok"
    assert (cmd.v_left, cmd.v_right) == pytest.approx((clean2.v_left, clean2.v_right), abs=2e-3)


def test_infeasible_start_uses_slack(ocp: DockingOcp) -> None:
    # on the frame, across a rail: the corridor constraint cannot hold at stage 0
    x_init = np.array([0.15, 0.3, 0.15, 0.0, 0.0])
    assert F.rail_violation(*x_init[:3])
    refs = _refs_straight_in(0.3)
    sol = ocp.solve(x_init, refs, _cold_guess(ocp, x_init))
    assert sol.success, sol.status
    _check_limits(sol, x_init)
    assert sol.controls[0, 2] > 0.05  # the slack takes the violation
    margins = min(np.min(F.rail_margins(*x_init[:3])), 0.0)
    assert sol.controls[0, 2] == pytest.approx(-margins, abs=0.02)


def test_rejects_non_finite_inputs(ocp: DockingOcp) -> None:
    x_init = np.array([0.0, 1.0, np.nan, 0.0, 0.0])
    with pytest.raises(ValueError, match="non-finite"):
        ocp.solve(x_init, _refs_straight_in(1.0), np.zeros(ocp.n_var))
    with pytest.raises(ValueError, match="want"):
        ocp.solve(np.zeros(3), _refs_straight_in(1.0), np.zeros(ocp.n_var))


@pytest.mark.parametrize("solver", ["ipopt", "sqpmethod"])
def test_other_solvers_agree(solver: str, ocp: DockingOcp) -> None:
    other = DockingOcp(F, TRACK, LIM, MpcParams(horizon_steps=N, dt=0.1, solver=solver))
    x_init = np.array([0.05, 1.5, -0.05, -0.1, -0.1])
    refs = _refs_straight_in(1.5)
    a = ocp.solve(x_init, refs, _cold_guess(ocp, x_init))
    b = other.solve(x_init, refs, _cold_guess(other, x_init))
    assert a.success and b.success, (a.status, b.status)
    assert b.controls[:, :2] == pytest.approx(a.controls[:, :2], abs=5e-3)


def test_controller_step_and_outputs(controller: MpcController) -> None:
    controller.reset()
    cmd = controller.step(0.0, (1.0, 3.0, 0.5, 0.0, 0.0))
    assert cmd.status == "ok" and not cmd.docked
    assert math.isfinite(cmd.v_left) and math.isfinite(cmd.v_right)
    assert abs(cmd.v_left) <= LIM.accel_max * 0.1 + 1e-9  # rate limit from rest
    assert cmd.solve_ms > 0
    assert controller.predicted_trajectory().shape == (N + 1, 3)
    assert controller.reference_path is not None
    cmd2 = controller.step(0.1, (1.0, 3.0, 0.5, 0.0, 0.0))
    assert abs(cmd2.v_left - cmd.v_left) <= LIM.accel_max * 0.1 + 1e-9


def test_controller_survives_nan_warm_start(controller: MpcController) -> None:
    controller.reset()
    controller.step(0.0, (0.02, 1.2, 0.0, 0.0, 0.0))
    controller.set_warm_start(np.full((N + 1, 5), np.nan), np.full((N, 3), np.nan), 0.0)
    cmd = controller.step(0.1, (0.02, 1.19, 0.0, -0.05, 0.0))
    assert cmd.status == "ok"
    assert math.isfinite(cmd.v_left) and math.isfinite(cmd.v_right)


def test_controller_infeasible_start_never_nan(controller: MpcController) -> None:
    controller.reset()
    for k in range(5):
        cmd = controller.step(0.1 * k, (0.15, 0.3, 0.15, 0.0, 0.0))
        assert math.isfinite(cmd.v_left) and math.isfinite(cmd.v_right)
        assert cmd.status in ("ok", "fallback")


def test_non_finite_state_stops(controller: MpcController) -> None:
    controller.reset()
    controller.step(0.0, (1.0, 3.0, 0.5, 0.0, 0.0))
    cmd = controller.step(0.1, (np.nan, 3.0, 0.5, 0.0, 0.0))
    assert cmd.status == "stop"
    assert math.isfinite(cmd.v_left)
    with pytest.raises(ValueError, match="state"):
        controller.step(0.2, (1.0, 2.0))


def test_failures_fall_back_then_stop(controller: MpcController, monkeypatch) -> None:
    controller.reset()
    t = 0.0
    for _ in range(5):  # build up speed with good solves
        cmd = controller.step(t, (0.0, 3.0, 0.0, 0.0, 0.0))
        t += 0.1
    assert cmd.status == "ok"
    plan_u = controller._plan.controls[:, :2].copy()

    def failing(x_init, refs, guess):
        n = controller.mpc.horizon_steps
        return MpcSolution(False, np.full((n + 1, 5), np.nan), np.full((n, 3), np.nan),
                           "forced failure", 0, 1e-3)

    monkeypatch.setattr(controller.ocp, "solve", failing)
    statuses = []
    prev = np.array([cmd.v_left, cmd.v_right])
    for k in range(6):
        c = controller.step(t, (0.0, 3.0, 0.0, 0.0, 0.0))
        statuses.append(c.status)
        u = np.array([c.v_left, c.v_right])
        assert np.all(np.isfinite(u))
        assert np.max(np.abs(u - prev)) <= LIM.accel_max * 0.1 + 1e-9
        if k == 0:
            assert u == pytest.approx(plan_u[1], abs=1e-9)  # the shifted previous plan
        prev = u
        t += 0.1
    assert statuses[:2] == ["fallback", "fallback"]
    assert statuses[2:] == ["stop"] * 4
    assert np.max(np.abs(prev)) < np.max(np.abs(plan_u[1]))  # ramping down
    controller.reset()
    monkeypatch.undo()
    assert controller.step(0.0, (0.0, 3.0, 0.0, 0.0, 0.0)).status == "ok"


def test_late_solve_counts_as_failure() -> None:
    ctrl = MpcController(F, TRACK, LIM, PathParams(), ControllerParams(), PARAMS,
                         max_failures=3, deadline_s=1e-9)
    state = (1.0, 3.0, 0.5, 0.0, 0.0)
    first = ctrl.step(0.0, state)
    # late but converged, nothing older: used, flagged as fallback
    assert first.status == "fallback"
    assert ctrl.predicted_trajectory().shape == (N + 1, 3)
    second = ctrl.step(0.1, state)
    assert second.status == "fallback"
    third = ctrl.step(0.2, state)
    assert third.status == "stop"
    assert abs(third.v_left) < abs(second.v_left) or second.v_left == 0.0


def test_failure_without_plan_brakes_not_nan(monkeypatch) -> None:
    ctrl = MpcController(F, TRACK, LIM, PathParams(), ControllerParams(), PARAMS, max_failures=3,
                         deadline_s=NO_DEADLINE)

    def failing(x_init, refs, guess):
        return MpcSolution(False, np.full((N + 1, 5), np.nan), np.full((N, 3), np.nan),
                           "forced failure", 0, 1e-3)

    monkeypatch.setattr(ctrl.ocp, "solve", failing)
    c1 = ctrl.step(0.0, (1.0, 3.0, 0.5, 0.3, 0.0))
    assert c1.status == "fallback"
    assert np.isfinite([c1.v_left, c1.v_right]).all()
    assert abs(c1.v_left) < 0.3  # braking from the measured 0.3 m/s
    assert ctrl.step(0.1, (1.0, 3.0, 0.5, 0.2, 0.0)).status == "fallback"
    assert ctrl.step(0.2, (1.0, 3.0, 0.5, 0.1, 0.0)).status == "stop"


def test_bad_params() -> None:
    with pytest.raises(ValueError, match="solver"):
        MpcParams(solver="osqp")
    with pytest.raises(ValueError, match="horizon_steps"):
        MpcParams(horizon_steps=1)
    with pytest.raises(ValueError, match="max_failures"):
        MpcController(F, TRACK, LIM, PathParams(), ControllerParams(), PARAMS, max_failures=0)


def _commands_at_rest_before_the_turn(reference_lead: float) -> list[tuple[float, float]]:
    """Plan from far out facing the carrier; the UGV drives the forward leg exactly (the states
    fed are the path's own, so the projection follows it) and then sits at rest 2.3 cm beside
    the end of the leg, where the path's next piece is the 180 deg turn in place at staging."""
    ctrl = MpcController(F, TRACK, LIM, PathParams(), ControllerParams(
        reference_lead=reference_lead), PARAMS, deadline_s=NO_DEADLINE)
    ctrl.step(0.0, (1.8, 6.4, math.radians(-164.0), 0.0, 0.0))
    path = ctrl.reference_path
    assert path.label == "fwd->staging(-Y)"
    leg_end = int(np.flatnonzero(path.direction != 1)[0]) - 1
    gap = np.hypot(path.x[:leg_end] - path.x[leg_end], path.y[:leg_end] - path.y[leg_end])
    i = int(np.flatnonzero(gap > 0.02)[-1])
    for j in [*range(5, i, 5), i]:  # along the leg on the reference: no re-plan
        ctrl.step(float(path.t[j]), (path.x[j], path.y[j], path.yaw[j], path.v[j], path.omega[j]))
    assert ctrl.reference_path is path
    at_rest = (path.x[i] - 0.023, path.y[i], path.yaw[i], 0.0, 0.0)
    t_i = float(path.t[i])
    return [(c.v_left, c.v_right)
            for c in (ctrl.step(t_i + 0.1 * k, at_rest) for k in range(1, 16))]


def test_the_reference_runs_on_when_the_ugv_waits_for_it() -> None:
    """At rest where the reference asks for almost nothing, the MPC would wait for ever (seen in
    a rendered closed-loop run: 40 s at staging); the reference's lead makes it turn."""
    turning = [abs(left - right) for left, right in _commands_at_rest_before_the_turn(0.5)]
    waiting = [abs(left - right) for left, right in _commands_at_rest_before_the_turn(1e-6)]
    assert max(turning) > 0.1 and max(waiting) < 0.05
