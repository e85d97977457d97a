"""Replay: a recorded closed-loop run re-run offline reproduces the live estimates exactly."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from hil.scenario import Scenario, ScenarioParams
from recovery.cli import main
from recovery.config import load_config
from recovery.offline.recording import RecordingWriter
from recovery.offline.replay import RecordingError, load_recording, override_config, replay


def record_run(path: Path, seed: int = 1, tracker: str = "ekf", max_time_s: float = 6.0) -> Path:
    """A short synthetic closed-loop run recorded to ``path`` (it need not dock)."""
    params = ScenarioParams(seed=seed, perception="synthetic", tracker=tracker,
                            max_time_s=max_time_s)
    with RecordingWriter(path) as rec:
        Scenario(load_config(), params, recording=rec).run()
    return path


@pytest.fixture(scope="module")
def recordings(tmp_path_factory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("rec")
    return {kind: record_run(d / f"{kind}.mcap", tracker=kind) for kind in ("ekf", "smoother")}


@pytest.mark.parametrize("kind", ["ekf", "smoother"])
def test_replay_reproduces_live_estimates(recordings, kind):
    rec = load_recording(recordings[kind])
    assert rec.calibration is not None and rec.calibration_t is not None
    result = replay(rec, load_config(), kind)
    live = np.all(np.isfinite(result.live), axis=1)
    assert live.sum() >= 40  # the run tracked the UGV for many frames
    assert np.max(np.abs(result.est[live] - result.live[live])) <= 1e-9
    assert np.max(np.abs(result.cov[live] - result.live_cov[live])) <= 1e-9
    m = result.metrics()
    assert m.live_max_abs_diff <= 1e-9
    assert 0 < m.position_rmse_m < 0.5 and 0 < m.yaw_rmse_deg < 10
    assert m.updates > 30 and math.isfinite(m.nees_mean) and math.isfinite(m.nis_per_dof)


def test_recomputed_calibration_matches_recorded(recordings):
    rec = load_recording(recordings["ekf"])
    bare = dataclasses.replace(rec, calibration=None, calibration_t=None)
    result = replay(bare, load_config(), "ekf")
    assert result.calibration_t == rec.calibration_t
    assert result.metrics().live_max_abs_diff <= 1e-9


def test_a_recorded_calibration_replays_whatever_the_mount_tolerance(recordings):
    """The recorded calibration is what the live system used: replay does not check it against
    [mount] again (a recording from before the check, or a mount tolerance set tighter since,
    still replays as it ran)."""
    from recovery.calibration import Calibration
    from recovery.geometry import make_transform

    rec = load_recording(recordings["ekf"])
    config = load_config()
    tight = dataclasses.replace(config, supervisor=dataclasses.replace(
        config.supervisor, calibration_max_mount_shift_m=1e-4,
        calibration_max_mount_turn_deg=1e-4))
    moved = Calibration(rec.calibration.T_world_cam @ make_transform(np.eye(3), (0, 0, -0.01)),
                        rec.calibration.reproj_px, rec.calibration.n_frames)
    result = replay(dataclasses.replace(rec, calibration=moved), tight, "ekf")
    assert np.isfinite(result.est).any()


def test_other_noise_changes_the_estimates_and_nis(recordings):
    rec = load_recording(recordings["ekf"])
    base = replay(rec, load_config(), "ekf").metrics()
    # Synthetic corners have 1.5 px noise; the default assumes 2.2 px, so NIS/dof < 1, and a
    # smaller assumed sigma moves it up by about (2.2 / 1.5)^2.
    tuned = replay(rec, load_config(), "ekf", {"noise.corner_sigma_px": 1.5}).metrics()
    assert base.nis_per_dof < 0.8
    assert tuned.nis_per_dof == pytest.approx(base.nis_per_dof * (2.2 / 1.5) ** 2, rel=0.25)
    assert tuned.live_max_abs_diff > 1e-6


def test_override_config_refuses_bad_keys():
    config = load_config()
    assert override_config(config, {"noise.accel_sigma": 0.3}).noise.accel_sigma == 0.3
    with pytest.raises(ValueError, match="no key"):
        override_config(config, {"noise.nope": 1.0})
    with pytest.raises(ValueError, match="section"):
        override_config(config, {"camera.fx": 1.0})
    with pytest.raises(ValueError, match="finite"):
        override_config(config, {"noise.accel_sigma": math.nan})


def test_load_recording_refuses_non_recordings(tmp_path):
    with pytest.raises(RecordingError, match="no such"):
        load_recording(tmp_path / "missing.mcap")
    (tmp_path / "junk.mcap").write_bytes(b"not an mcap file at all")
    with pytest.raises(RecordingError, match="MCAP"):
        load_recording(tmp_path / "junk.mcap")
    with RecordingWriter(tmp_path / "empty.mcap") as rec:
        rec.write("/ground_truth", 0.0, {"x": 0.0, "y": 0.0, "yaw": 0.0})
    with pytest.raises(RecordingError, match="no /detection"):
        load_recording(tmp_path / "empty.mcap")


def test_cli_json(recordings, capsys):
    assert main(["replay", str(recordings["ekf"]), "--tracker", "ekf", "--json"]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    m = out["trackers"]["ekf"]
    assert out["calibration"] == "recorded" and m["live_max_abs_diff"] <= 1e-9
    assert m["position_rmse_m"] > 0 and m["frames"] > 0
    assert main(["replay", str(recordings["ekf"]), "--set", "noise.accel_sigma"]) == 2
