"""The system's knobs in the configuration: [tracker] half_turn_by_motion, [guidance] controller
and solver_deadline_s,
[supervisor] acquire_max_misses, calibration_frames, calibration_gate_px, calibration_min_corners,
calibration_max_residual_px and the mount tolerance calibration_max_mount_shift_m /
calibration_max_mount_turn_deg (defaults, bounds, older files)."""

import tomllib

import pytest

from recovery.config import ConfigError, config_from_dict, default_config_path, load_config


def defaults() -> dict:
    return tomllib.loads(default_config_path().read_text())


def test_shipped_values():
    c = load_config()
    assert c.guidance.controller == "mpc" and c.guidance.solver_deadline_s == 0.05
    assert c.supervisor.calibration_frames == 10 and c.supervisor.calibration_gate_px == 40.0
    assert c.supervisor.calibration_min_corners == 3
    assert c.supervisor.calibration_max_residual_px == 3.0
    assert c.supervisor.calibration_max_mount_shift_m == 0.3
    assert c.supervisor.calibration_max_mount_turn_deg == 8.0
    assert c.tracker.half_turn_by_motion is True
    assert c.supervisor.acquire_frames == 5 and c.supervisor.acquire_max_misses == 3


def test_older_files_without_the_keys_load_with_the_shipped_values():
    data = defaults()
    for section, key in (("tracker", "half_turn_by_motion"),
                         ("guidance", "controller"), ("guidance", "solver_deadline_s"),
                         ("supervisor", "acquire_max_misses"),
                         ("supervisor", "calibration_frames"),
                         ("supervisor", "calibration_gate_px"),
                         ("supervisor", "calibration_min_corners"),
                         ("supervisor", "calibration_max_residual_px"),
                         ("supervisor", "calibration_max_mount_shift_m"),
                         ("supervisor", "calibration_max_mount_turn_deg")):
        del data[section][key]
    assert config_from_dict(data) == load_config()


@pytest.mark.parametrize("section, key, value, message", [
    ("tracker", "half_turn_by_motion", 1, "expected true/false"),
    ("guidance", "controller", "pid", "must be 'mpc' or 'baseline'"),
    ("guidance", "controller", 1, "expected a string"),
    ("guidance", "solver_deadline_s", -0.01, r"must lie in \[0, 1\] s"),
    ("guidance", "solver_deadline_s", 2.0, r"must lie in \[0, 1\] s"),
    ("supervisor", "acquire_max_misses", -1, r"must lie in \[0, acquire_frames = 5\]"),
    ("supervisor", "acquire_max_misses", 6, r"must lie in \[0, acquire_frames = 5\] \(a "
     "confirmation needs detections in at least half"),
    ("supervisor", "acquire_max_misses", 1.5, "expected an integer"),
    ("supervisor", "acquire_max_misses", True, "expected an integer"),
    ("supervisor", "calibration_frames", 0, r"must lie in \[1, 1000\]"),
    ("supervisor", "calibration_frames", 5000, r"must lie in \[1, 1000\]"),
    ("supervisor", "calibration_frames", 2.5, "expected an integer"),
    ("supervisor", "calibration_gate_px", 0.0, r"must lie in \(0, 200\] px"),
    ("supervisor", "calibration_gate_px", 500.0, r"must lie in \(0, 200\] px"),
    ("supervisor", "calibration_min_corners", 2, "must be 3 or 4"),
    ("supervisor", "calibration_min_corners", 5, "must be 3 or 4"),
    ("supervisor", "calibration_max_residual_px", -1.0, r"must lie in \[0, 200\] px"),
    ("supervisor", "calibration_max_residual_px", float("nan"), "must be finite"),
    ("supervisor", "calibration_max_mount_shift_m", -0.1, r"must lie in \[0, 5\] m"),
    ("supervisor", "calibration_max_mount_shift_m", float("nan"), "must be finite"),
    ("supervisor", "calibration_max_mount_turn_deg", 91.0, r"must lie in \[0, 90\] deg"),
    ("supervisor", "calibration_max_mount_turn_deg", float("inf"), "must be finite"),
])
def test_bad_values_are_refused_by_name(section, key, value, message):
    data = defaults()
    data[section][key] = value
    with pytest.raises(ConfigError, match=f"{section}.{key}: {message}"):
        config_from_dict(data)


@pytest.mark.parametrize("section, key, value", [
    ("tracker", "half_turn_by_motion", False),
    ("guidance", "controller", "baseline"), ("guidance", "solver_deadline_s", 0.0),
    ("guidance", "solver_deadline_s", 1.0), ("supervisor", "calibration_frames", 1),
    ("supervisor", "acquire_max_misses", 0), ("supervisor", "acquire_max_misses", 5),
    ("supervisor", "calibration_frames", 1000), ("supervisor", "calibration_gate_px", 200.0),
    ("supervisor", "calibration_min_corners", 4),
    ("supervisor", "calibration_max_residual_px", 0.0),
    ("supervisor", "calibration_max_residual_px", 200.0),
    ("supervisor", "calibration_max_mount_shift_m", 0.0),
    ("supervisor", "calibration_max_mount_shift_m", 5.0),
    ("supervisor", "calibration_max_mount_turn_deg", 0.0),
    ("supervisor", "calibration_max_mount_turn_deg", 90.0),
])
def test_the_bounds_themselves_load(section, key, value):
    data = defaults()
    data[section][key] = value
    assert getattr(getattr(config_from_dict(data), section), key) == value


def test_half_turn_by_motion_reaches_the_trackers():
    from estimators.base import HALF_TURN_SLIP
    from recovery.tracking import tracker_kwargs

    data = defaults()
    assert tracker_kwargs(config_from_dict(data))["half_turn_slip"] == HALF_TURN_SLIP
    data["tracker"]["half_turn_by_motion"] = False
    assert tracker_kwargs(config_from_dict(data))["half_turn_slip"] is None
