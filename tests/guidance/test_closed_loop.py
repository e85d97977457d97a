"""Closed loop on the kinematic model: both controllers dock; interface details."""

from __future__ import annotations

import math

import numpy as np
import pytest

from guidance.baseline import GracefulController, graceful_curvature
from guidance.controller import ControllerParams, TrackCommand
from guidance.frame import FrameGeometry
from guidance.kinematics import TrackLimits, TrackParams
from guidance.mpc import MpcParams
from guidance.mpc_controller import MpcController
from guidance.path import PathParams
from guidance.sim import PlantParams, run_episode

F = FrameGeometry()
TRACK = TrackParams(gauge=0.40)
LIM = TrackLimits()
EXACT = PlantParams(track=TRACK, delay=0.0, pos_sigma=0.0, yaw_sigma=0.0)
#: Closed-loop runs have no wall-clock solver deadline (a late solve on a slow machine would
#: change the trajectory); the deadline itself is tested in test_mpc.py.
NO_DEADLINE = None
HARD = PlantParams(track=TrackParams(gauge=0.40 * 1.25, eta=0.93), delay=0.05, pos_sigma=0.02,
                   yaw_sigma=math.radians(1.0))


@pytest.fixture(scope="module")
def mpc() -> MpcController:
    return MpcController(F, TRACK, LIM, PathParams(), ControllerParams(), MpcParams(),
                         deadline_s=NO_DEADLINE)


@pytest.fixture(scope="module")
def mpc_delay() -> MpcController:
    return MpcController(F, TRACK, LIM, PathParams(),
                         ControllerParams(delay=0.05, measurement_blend=0.4), MpcParams(),
                         deadline_s=NO_DEADLINE)


def _assert_docked(ep, lateral=0.03, yaw_deg=2.0) -> None:
    assert ep.docked and ep.success, ep
    assert abs(ep.final_pose[0]) <= lateral
    assert abs(math.degrees(F.dock_errors(*ep.final_pose)[2])) <= yaw_deg
    assert not ep.rail_violation


def test_mpc_docks_exact_model(mpc: MpcController) -> None:
    ep = run_episode(mpc, F, LIM, EXACT, (1.5, 3.0, 2.0), np.random.default_rng(0))
    _assert_docked(ep, lateral=0.005, yaw_deg=0.5)
    assert ep.statuses.get("fallback", 0) == 0
    assert mpc.docked


def test_mpc_docks_with_slip_noise_delay(mpc_delay: MpcController) -> None:
    ep = run_episode(mpc_delay, F, LIM, HARD, (-2.0, 4.0, -2.5), np.random.default_rng(1))
    _assert_docked(ep)


def test_mpc_forward_entry() -> None:
    fwd = FrameGeometry(entry="forward")
    ctrl = MpcController(fwd, TRACK, LIM, PathParams(), ControllerParams(),
                         MpcParams(horizon_steps=15), deadline_s=NO_DEADLINE)
    ep = run_episode(ctrl, fwd, LIM, EXACT, (1.0, 2.5, 0.5), np.random.default_rng(2))
    assert ep.success
    assert abs(math.remainder(ep.final_pose[2] - math.pi, 2 * math.pi)) < math.radians(2)


def test_baseline_docks_exact_model() -> None:
    ctrl = GracefulController(F, TRACK, LIM, PathParams(), ControllerParams())
    ep = run_episode(ctrl, F, LIM, EXACT, (1.5, 3.0, 2.0), np.random.default_rng(0))
    _assert_docked(ep)
    assert ctrl.predicted_trajectory().shape == (2, 3)


def test_graceful_law_turns_towards_target() -> None:
    # heading left of the line of sight -> turn right (negative curvature), and vice versa
    assert graceful_curvature(1.0, 0.0, 0.3, 3.0, 2.0) < 0
    assert graceful_curvature(1.0, 0.0, -0.3, 3.0, 2.0) > 0
    assert graceful_curvature(1.0, 0.0, 0.0, 3.0, 2.0) == 0.0


def test_docked_latch_and_reset(mpc: MpcController) -> None:
    mpc.reset()
    assert not mpc.docked
    cmds = [mpc.step(0.1 * k, (0.0, 0.0, 0.0, 0.0, 0.0)) for k in range(8)]
    assert cmds[-1].docked and mpc.docked
    assert cmds[-1].v_left == 0.0 and cmds[-1].v_right == 0.0
    assert mpc.is_docked(0.01, 0.01, 0.01)
    mpc.reset()
    assert not mpc.docked and mpc.reference_path is None


def test_delay_compensation_predicts_forward() -> None:
    ctrl = GracefulController(F, TRACK, LIM, PathParams(), ControllerParams(delay=0.2))
    ctrl.reset()
    ctrl._emit(0.0, np.array([0.4, 0.4]), "ok")
    pose = ctrl._predict(0.1, np.array([0.0, 3.0, 0.0, 0.0, 0.0]))
    # command sent at 0 acts from 0.2: over [0.1, 0.3] it moves 0.1 s at 0.4 m/s along +Y
    assert pose == pytest.approx([0.0, 3.04, 0.0])


def test_track_command_validation() -> None:
    with pytest.raises(ValueError, match="status"):
        TrackCommand(0.0, 0.0, 0.0, status="maybe")
    with pytest.raises(ValueError, match="finite"):
        TrackCommand(0.0, float("nan"), 0.0)


def test_bad_controller_params() -> None:
    with pytest.raises(ValueError, match="measurement_blend"):
        ControllerParams(measurement_blend=0.0)
    with pytest.raises(ValueError, match="period"):
        ControllerParams(period=0.0)


def test_mpc_faster_control_rate() -> None:
    ctrl = MpcController(F, TRACK, LIM, PathParams(), ControllerParams(period=0.05),
                         MpcParams(horizon_steps=15), deadline_s=NO_DEADLINE)
    ep = run_episode(ctrl, F, LIM, EXACT, (0.5, 2.5, 0.3), np.random.default_rng(3), period=0.05)
    _assert_docked(ep)
    assert ep.statuses.get("fallback", 0) == 0
