"""Tuning: Optuna over the trackers' noise on recordings, shared RDB studies, the TOML snippet."""

from __future__ import annotations

import json
import math
import tomllib

import pytest

from recovery.cli import main
from recovery.config import load_config
from recovery.offline.replay import load_recording, override_config
from recovery.offline.tuning import (
    SEARCH_SPACE,
    evaluate,
    objective,
    overrides_of,
    space_for,
    toml_snippet,
    tune,
)
from tests.recovery.offline.test_replay import record_run


@pytest.fixture(scope="module")
def paths(tmp_path_factory):
    d = tmp_path_factory.mktemp("tune")
    return [record_run(d / f"run{s}.mcap", seed=s, max_time_s=4.0) for s in (2, 3)]


def test_tune_finds_no_worse_than_defaults(paths):
    config = load_config()
    train = [load_recording(paths[0])]
    result = tune(train, config, "ekf", trials=4, seed=0)
    default = evaluate(train, config, "ekf")
    assert result.trials == 4
    # The first trial is the defaults, so the best is at most their score.
    assert result.best_value <= default.objective + 1e-9
    assert set(result.best) == set(SEARCH_SPACE)
    for key, value in result.best.items():
        lo, hi = SEARCH_SPACE[key]
        if key == "noise.gate_probability":
            assert 1 - hi - 1e-12 <= value <= 1 - lo + 1e-12
        else:
            assert lo <= value <= hi
    tuned = evaluate(train, config, "ekf", result.best)
    assert tuned.objective == pytest.approx(result.best_value)


def test_shared_sqlite_study_accumulates_trials(paths, tmp_path):
    url = f"sqlite:///{tmp_path / 'study.db'}"
    train = [load_recording(paths[0])]
    config = load_config()
    first = tune(train, config, "ekf", trials=2, storage=url, study_name="shared", seed=1)
    second = tune(train, config, "ekf", trials=2, storage=url, study_name="shared", seed=2)
    assert first.trials == 2 and second.trials == 4
    assert second.best_value <= first.best_value
    import optuna
    study = optuna.load_study(study_name="shared", storage=url)
    assert len(study.trials) == 4


def test_snippet_is_valid_toml_with_the_best_values():
    config = load_config()
    best = {"noise.corner_sigma_px": 1.61234, "noise.gate_probability": 0.9991234}
    text = toml_snippet(config, best, ["a header"])
    data = tomllib.loads(text)
    assert set(data) == {"noise"}
    assert data["noise"]["corner_sigma_px"] == pytest.approx(1.612, abs=1e-3)
    assert data["noise"]["accel_sigma"] == config.noise.accel_sigma  # untouched keys kept
    flat = {f"noise.{k}": v for k, v in data["noise"].items()}
    assert override_config(config, flat).noise.gate_probability == pytest.approx(0.999123)


def test_objective_and_space_checks():
    with pytest.raises(ValueError, match="no recordings"):
        objective([])
    with pytest.raises(ValueError, match="tracker"):
        space_for("kalman")
    assert "tracker.lag_s" in space_for("smoother") and "tracker.lag_s" not in space_for("ekf")
    assert overrides_of({"noise.gate_miss": 0.01}) == {"noise.gate_probability": 0.99}
    with pytest.raises(ValueError, match="trials"):
        tune([object()], load_config(), trials=0)


def test_cli_writes_snippet_and_reports_held_out_gain(paths, tmp_path, capsys):
    out = tmp_path / "tuned.toml"
    url = f"sqlite:///{tmp_path / 'cli.db'}"
    assert main(["tune", *map(str, paths), "--trials", "3", "--storage", url,
                 "--out", str(out), "--json"]) == 0
    report = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert report["train"] == 1 and report["holdout"] == 1 and report["trials"] == 3
    assert math.isfinite(report["gain_percent"])
    assert report["default"]["objective"] > 0 and report["tuned"]["objective"] > 0
    data = tomllib.loads(out.read_text())
    assert data["noise"]["accel_sigma"] == pytest.approx(report["best"]["noise.accel_sigma"],
                                                         rel=1e-3)
    assert main(["tune", str(paths[0]), "--trials", "0"]) == 2
    assert main(["tune", str(paths[0]), "--holdout", "1", "--out", str(out)]) == 2
    assert main(["tune", str(paths[0]), "--trials", "1", "--storage", "nosuchdb://x/y",
                 "--out", str(out)]) == 2
