"""recovery.components: config -> components, the one place the configuration is mapped."""

import dataclasses
import math

import pytest

from guidance.baseline import GracefulController
from guidance.mpc_controller import MpcController
from recovery.components import (
    FROM_CONFIG,
    frame_geometry,
    make_controller,
    make_intake,
    make_supervisor,
    make_tracker,
    solver_deadline,
    system_settings,
    track_model,
)
from recovery.config import load_config, replace
from recovery.geometry import Scene
from recovery.system import RecoverySystem


@pytest.fixture(scope="module")
def config():
    return load_config()


def with_guidance(config, **kw):
    return replace(config, guidance=dataclasses.replace(config.guidance, **kw))


def test_the_controller_kind_and_deadline_come_from_the_config(config):
    mpc = make_controller(config)
    assert isinstance(mpc, MpcController) and mpc.deadline_s == 0.05
    assert isinstance(make_controller(with_guidance(config, controller="baseline")),
                      GracefulController)
    none = make_controller(with_guidance(config, solver_deadline_s=0.0))
    assert none.deadline_s is None and solver_deadline(with_guidance(config,
                                                                     solver_deadline_s=0.0)) is None


def test_the_controller_carries_the_configured_geometry_and_tolerances(config):
    ctrl = make_controller(config, "baseline", period=0.2, delay=0.05)
    s = config.supervisor
    assert ctrl.params.period == 0.2 and ctrl.params.delay == 0.05
    assert ctrl.params.lateral_tol == s.docked_lateral_tol
    assert ctrl.params.yaw_tol == pytest.approx(math.radians(s.docked_yaw_tol_deg))
    assert ctrl.params.max_retries == s.max_retries
    assert ctrl.frame.frame_length == config.frame.length
    assert ctrl.frame.staging_distance == config.guidance.staging_distance
    assert ctrl.limits.speed_max == config.limits.track_speed_max


def test_overrides_reach_the_controller(config):
    ctrl = make_controller(config, "mpc", deadline_s=None, measurement_blend=0.4)
    assert ctrl.deadline_s is None and ctrl.params.measurement_blend == 0.4
    with pytest.raises(ValueError, match="kind"):
        make_controller(config, "pid")


def test_frame_and_track_model(config):
    frame = frame_geometry(config)
    assert (frame.frame_length, frame.frame_width, frame.entry) == (
        config.frame.length, config.frame.width, config.guidance.entry)
    track, limits = track_model(config)
    assert track.gauge == config.limits.track_gauge
    assert (limits.speed_max, limits.accel_max) == (config.limits.track_speed_max,
                                                    config.limits.track_accel_max)


def test_system_settings_take_the_config_unless_overridden(config):
    st = system_settings(config)
    assert (st.tracker, st.controller, st.calibration_frames, st.calibration_gate_px,
            st.calibration_bias_px, st.max_future_s, st.max_dropped_frames,
            st.solver_deadline_s) == ("ekf", "mpc", 10, 40.0, 1.0, 0.5, 5, 0.05)
    st = system_settings(config, tracker="smoother", controller="baseline", calibration_frames=3,
                         calibration_gate_px=None, solver_deadline_s=None)
    assert (st.tracker, st.controller, st.calibration_frames, st.calibration_gate_px,
            st.solver_deadline_s) == ("smoother", "baseline", 3, 40.0, None)
    assert system_settings(config, solver_deadline_s=FROM_CONFIG).solver_deadline_s == 0.05


@pytest.mark.parametrize("kw, error, match", [
    ({"tracker": "ukf"}, ValueError, "tracker must be 'ekf' or 'smoother'"),
    ({"controller": "pid"}, ValueError, "controller must be 'mpc' or 'baseline'"),
    ({"calibration_frame": 3}, TypeError, "unknown settings"),
])
def test_system_settings_refuse_bad_overrides(config, kw, error, match):
    with pytest.raises(error, match=match):
        system_settings(config, **kw)


def test_the_intake_and_supervisor_carry_the_configured_values(config):
    intake = make_intake(config, system_settings(config, max_dropped_frames=7))
    assert intake.clock.max_future_s == config.tracker.max_future_s
    assert intake.clock.max_dropped_frames == 7
    assert (intake.calibration.frames, intake.calibration.gate_px) == (10, 40.0)
    assert intake.corner_sigma_px == config.noise.corner_sigma_px
    assert intake._recent.maxlen == make_supervisor(config).acquire_window == 8
    assert config.supervisor.acquire_window == 8
    assert make_supervisor(config).config == config.supervisor


def test_make_tracker_defaults_to_the_configured_kind(config):
    from estimators import EkfTracker

    assert isinstance(make_tracker(None, Scene.from_config(config), config), EkfTracker)


def test_the_system_builds_from_the_config(config):
    cfg = replace(with_guidance(config, controller="baseline"),
                  supervisor=dataclasses.replace(config.supervisor, calibration_frames=4,
                                                 calibration_gate_px=25.0))
    system = RecoverySystem(cfg)
    assert isinstance(system.controller, GracefulController)
    assert system.settings.calibration_frames == 4 and system.settings.calibration_gate_px == 25
    # keywords still override the configuration
    system = RecoverySystem(cfg, controller="mpc", solver_deadline_s=None, calibration_frames=2)
    assert isinstance(system.controller, MpcController) and system.controller.deadline_s is None
    assert system.settings.calibration_frames == 2
