"""The shipped ONNX models with only onnxruntime: names, SHA-256 integrity, providers, and
`ugv-recovery detect IMAGE` with the default configuration."""

from __future__ import annotations

import json
import shutil

import cv2
import numpy as np
import pytest

from recovery.cli import main
from recovery.keypoints import model as model_mod
from recovery.keypoints.detector import KeypointDetector
from recovery.keypoints.model import (
    SHIPPED,
    ModelError,
    default_model_path,
    file_sha256,
    open_session,
    read_sums,
    resolve_model,
)


@pytest.fixture(scope="module")
def rendered_image(tmp_path_factory):
    from hil.render import SimulatedCamera
    from recovery.config import load_config
    from recovery.geometry import Scene

    scene = Scene.from_config(load_config())
    frame = SimulatedCamera(scene, seed=3).capture(scene.ugv_pose(0.2, 2.5, 0.4)).image
    path = tmp_path_factory.mktemp("img") / "frame.png"
    cv2.imwrite(str(path), frame)
    return path


def test_names_resolve_to_the_shipped_files_and_paths_pass_through(tmp_path):
    assert resolve_model("star") == default_model_path("star")
    assert resolve_model("full") == resolve_model(None) == resolve_model("") \
        == default_model_path("full")
    assert resolve_model(str(tmp_path / "m.onnx")) == tmp_path / "m.onnx"
    assert resolve_model(tmp_path / "star") == tmp_path / "star"  # a Path is always a path


@pytest.mark.parametrize("name", sorted(SHIPPED))
def test_shipped_models_load_by_name_and_match_their_sums(name):
    session, info = open_session(name, threads=1)
    assert info.path == default_model_path(name)
    assert info.sha256 == read_sums()[SHIPPED[name]] == file_sha256(info.path)
    assert info.providers[0] == "CPUExecutionProvider"


def test_detect_image_with_the_default_config(rendered_image, capsys):
    assert main(["detect", str(rendered_image), "--json"]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert len(out["images"]) == 1 and "error" not in out["images"][0]
    assert out["model"]["path"].endswith(SHIPPED["star-dr-wide"])  # the config's detector.model


def test_detect_says_when_the_image_is_not_from_the_configured_camera(rendered_image, capsys):
    """A real hand-held photo through the carrier's configured camera: the ground-plane pose
    misses its corners by far more than their noise, and detect says why; a frame of the
    configured camera gets no such note."""
    from pathlib import Path

    real = Path(__file__).resolve().parents[2] / "data" / "real_ugv" / "real-018.jpg"
    assert main(["detect", str(real)]) == 0
    out = capsys.readouterr().out
    assert "1 UGV(s)" in out and "not where [mount] puts it" in out
    assert main(["detect", str(real), "--json"]) == 0
    ugv = json.loads(capsys.readouterr().out.strip().splitlines()[-1])["images"][0]["ugvs"][0]
    assert "not where [mount] puts it" in ugv["pose_note"]
    assert main(["detect", str(rendered_image)]) == 0
    out = capsys.readouterr().out
    assert "pose ground" in out and "[mount]" not in out


def test_the_camera_note_needs_a_ground_misfit_that_the_6dof_pose_does_not_share():
    from recovery.cli.detect import _camera_note

    assert "14.4 px" in _camera_note({"ground": {"reproj_px": 14.4}, "lm": {"reproj_px": 1.6}},
                                     6.6)
    assert _camera_note({"ground": {"reproj_px": 5.0}, "lm": {"reproj_px": 1.6}}, 6.6) is None
    assert _camera_note({"ground": {"reproj_px": 14.4}, "lm": {"reproj_px": 9.0}}, 6.6) is None
    assert _camera_note({"ground": {"reproj_px": 14.4}, "lm": None}, 6.6) is None


def _corrupt(path, n=64):
    data = bytearray(path.read_bytes())
    mid = len(data) // 2  # inside the weights
    for i in range(mid, mid + n):
        data[i] ^= 0xFF
    path.write_bytes(bytes(data))


def test_a_corrupted_shipped_model_is_refused_at_load(tmp_path, monkeypatch):
    shipped = tmp_path / "models"
    shipped.mkdir()
    src = default_model_path("star")
    shutil.copyfile(src, shipped / src.name)
    shutil.copyfile(model_mod.SUMS_FILE, shipped / "SHA256SUMS")
    _corrupt(shipped / src.name)
    # Without the check onnxruntime loads and runs it silently (issue 14, finding 8) ...
    session, _ = open_session(shipped / src.name, threads=1)
    hm, _ = session.run(None, {"image": np.zeros((1, 3, 360, 640), np.float32)})[:2]
    assert np.isfinite(hm).all()
    # ... with the models folder as the shipped one, the sums file refuses it, naming the fix.
    monkeypatch.setattr(model_mod, "MODELS_DIR", shipped)
    with pytest.raises(ModelError, match=r"corrupt: SHA-256 [0-9a-f]{64} does not match"):
        KeypointDetector(shipped / src.name)
    # a shipped-folder file that the sums file does not list is refused too
    shutil.copyfile(src, shipped / "new.onnx")
    with pytest.raises(ModelError, match="--write-sums"):
        KeypointDetector(shipped / "new.onnx")
    # one command updates the sums after replacing a model on purpose
    assert model_mod.main(["--check"]) == 1
    assert model_mod.main(["--write-sums"]) == 0
    assert model_mod.main(["--check"]) == 0
    KeypointDetector(shipped / "new.onnx", threads=1)
    KeypointDetector(shipped / src.name, threads=1, validate=False)


def test_a_users_model_is_checked_against_detector_sha256(tmp_path):
    path = tmp_path / "mine.onnx"
    shutil.copyfile(default_model_path("star"), path)
    good = file_sha256(path)
    KeypointDetector(path, threads=1, sha256=good.upper(), validate=False)
    _corrupt(path)
    with pytest.raises(ModelError, match="detector.sha256"):
        KeypointDetector(path, threads=1, sha256=good)


def test_detector_sha256_from_config(tmp_path, rendered_image, capsys):
    import tomllib

    import tomli_w

    from recovery.config import default_config_path

    data = tomllib.loads(default_config_path().read_text())
    path = tmp_path / "mine.onnx"
    shutil.copyfile(default_model_path("star"), path)
    data["detector"]["model"] = str(path)
    data["detector"]["sha256"] = "0" * 64
    cfg = tmp_path / "c.toml"
    cfg.write_text(tomli_w.dumps(data))
    assert main(["detect", str(rendered_image), "--config", str(cfg)]) == 2
    assert "does not match" in capsys.readouterr().err
    data["detector"]["sha256"] = file_sha256(path)
    cfg.write_text(tomli_w.dumps(data))
    assert main(["detect", str(rendered_image), "--config", str(cfg)]) == 0


def test_an_unavailable_provider_is_a_clear_error():
    with pytest.raises(ModelError, match=r"'NoSuchExecutionProvider' is not available.*"
                                         r"CPUExecutionProvider"):
        KeypointDetector("star", providers=["NoSuchExecutionProvider", "CPUExecutionProvider"])
    det = KeypointDetector("star", providers=["CPUExecutionProvider"], validate=False)
    assert det.info.providers == ("CPUExecutionProvider",)


def test_bench_detector_prints_the_providers(capsys):
    assert main(["bench", "detector", "--model", "star", "--frames", "1", "--warmup", "0",
                 "--json"]) == 0
    out = capsys.readouterr().out
    figs = json.loads(out.strip().splitlines()[-1])
    entry = figs["models"][SHIPPED["star"]]
    assert entry["providers"] == ["CPUExecutionProvider"]
    assert "CPUExecutionProvider" in out.split("\n", 1)[0] or "providers" in out


def test_every_shipped_onnx_file_is_in_the_sums_file():
    """Fails after a model is replaced or added without `python -m recovery.keypoints.model
    --write-sums`."""
    listed = read_sums()
    for path in model_mod.MODELS_DIR.glob("*.onnx"):
        assert listed.get(path.name) == file_sha256(path), \
            f"{path.name}: run python -m recovery.keypoints.model --write-sums"


def test_from_config_passes_providers_and_sha256():
    """The system builds its detector with KeypointDetector.from_config: [detector] providers and
    sha256 reach onnxruntime and the integrity check."""
    import dataclasses

    from recovery.config import load_config

    cfg = load_config().detector
    assert cfg.model == "star-dr-wide" and cfg.providers == ("CPUExecutionProvider",)
    det = KeypointDetector.from_config(cfg, validate=False)
    assert det.info.path == default_model_path("star-dr-wide")
    with pytest.raises(ModelError, match="not available"):
        KeypointDetector.from_config(dataclasses.replace(cfg, providers=("NoSuchProvider",)))
    with pytest.raises(ModelError, match="detector.sha256"):
        KeypointDetector.from_config(dataclasses.replace(cfg, sha256="0" * 64))


def test_from_config_overrides():
    """Keywords replace the configuration's: another model drops the configured model's
    checksum, threads and second looks change, None leaves the configuration's."""
    import dataclasses

    from recovery.config import load_config

    cfg = dataclasses.replace(load_config().detector, sha256="0" * 64)
    det = KeypointDetector.from_config(cfg, model_path="star", threads=1, zoom_out_scale=0.0,
                                       validate=False)
    assert det.info.path == default_model_path("star") and det.threads == 1
    assert not det.zoom.out_enabled and det.zoom.small_px == cfg.zoom_small_px
    det = KeypointDetector.from_config(dataclasses.replace(cfg, sha256=""), model_path=None,
                                       threads=None, validate=False)
    assert det.info.path == default_model_path("star-dr-wide") and det.threads == cfg.threads
    assert det.zoom.out_scale == cfg.zoom_out_scale
    with pytest.raises(ModelError, match="detector.sha256"):   # the given checksum is kept
        KeypointDetector.from_config(cfg, model_path="star", sha256="0" * 64)
    with pytest.raises(ValueError, match="zoom_out_scale"):
        KeypointDetector.from_config(cfg, model_path="star", zoom_out_scale=2.0)
