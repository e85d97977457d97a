"""Configuration loading: the shipped defaults, and refusal of bad files with the key named."""

import tomllib

import pytest
import tomli_w

from recovery.config import ConfigError, config_from_dict, default_config_path, load_config


def defaults() -> dict:
    return tomllib.loads(default_config_path().read_text())


def test_shipped_defaults_model_the_papers_vehicle():
    c = load_config()
    assert (c.ugv.length, c.ugv.width, c.ugv.height) == (0.72, 0.48, 0.23)
    assert (c.frame.length, c.frame.width) == (0.90, 0.65)
    assert (c.camera.native_width, c.camera.native_height) == (1920, 1080)
    assert (c.camera.width, c.camera.height) == (640, 360)
    assert c.mount.z - (-(c.ugv.height / 2 + c.frame.height)) == pytest.approx(1.6)
    assert c.can.track_cmd_id == 0x101


def test_file_round_trip(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text(tomli_w.dumps(defaults()))
    assert load_config(path) == load_config()


@pytest.mark.parametrize("mutate, key", [
    (lambda d: d["ugv"].update(colour="red"), "ugv.colour: unknown key"),
    (lambda d: d["camera"].pop("fx"), "camera.fx: missing"),
    (lambda d: d["camera"].update(fx="480"), "camera.fx: expected a number"),
    (lambda d: d["camera"].update(fx=-1.0), "camera.fx: must be > 0"),
    (lambda d: d["ugv"].update(length=-0.72), "ugv.length: must be > 0"),
    (lambda d: d["ugv"].update(width=0.70), "ugv.width: must be < frame.width"),
    (lambda d: d["can"].update(status_id=0x900), "can.status_id: must be an 11-bit id"),
    (lambda d: d["tracker"].update(kind="ukf"), "tracker.kind"),
    (lambda d: d["camera"].update(width=640.5), "camera.width: expected an integer"),
    (lambda d: d.pop("noise"), "noise: missing"),
    (lambda d: d.update(extra={}), "extra: unknown key"),
    (lambda d: d["camera"].update(distortion=[0.1, 0.2]), "camera.distortion"),
    (lambda d: d["noise"].update(gate_probability=1.5), "noise.gate_probability"),
])
def test_bad_values_are_refused_naming_the_key(mutate, key):
    data = defaults()
    mutate(data)
    with pytest.raises(ConfigError, match=key.replace("(", r"\(").replace(".", r"\.")):
        config_from_dict(data)


def test_unreadable_and_malformed_files(tmp_path):
    with pytest.raises(ConfigError, match="cannot read"):
        load_config(tmp_path / "absent.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[ugv\nlength = 1")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(bad)


def test_check_opens_the_configured_model(tmp_path, capsys):
    """``config --check`` finds a model path that does not exist, a wrong SHA-256 or an
    unavailable provider before the vehicle runs, naming detector.model."""
    from recovery.cli import main
    data = tomllib.loads(default_config_path().read_text())
    path = tmp_path / "c.toml"
    path.write_text(tomli_w.dumps(data))
    assert main(["config", "--check", str(path)]) == 0
    assert "ugv_kpnet_star_dr_wide.onnx" in capsys.readouterr().out
    for key, value, words in (("model", str(tmp_path / "missing.onnx"), "not found"),
                              ("sha256", "0" * 64, "does not match"),
                              ("providers", ["NoSuchExecutionProvider"], "not available")):
        bad = tomllib.loads(default_config_path().read_text())
        bad["detector"][key] = value
        path.write_text(tomli_w.dumps(bad))
        assert main(["config", "--check", str(path)]) == 1, key
        err = capsys.readouterr().err
        assert "detector.model" in err and words in err, err
