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
