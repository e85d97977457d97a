"""A model file carries the assembly thresholds tuned for it; the detector and eval use them."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

onnx = pytest.importorskip("onnx", reason="onnx (test extra) writes the metadata")

from recovery.keypoints.detector import KeypointDetector  # noqa: E402
from recovery.keypoints.model import ModelError  # noqa: E402

DATA = Path(__file__).parent / "data"


def _with_metadata(tmp_path: Path, value: str | None) -> Path:
    path = tmp_path / "m.onnx"
    shutil.copy(DATA / "encoder.onnx", path)
    proto = onnx.load(str(path))
    if value is not None:
        entry = proto.metadata_props.add()
        entry.key, entry.value = "assembler", value
    onnx.save(proto, str(path))
    return path


def test_the_model_thresholds_are_the_detector_default(tmp_path):
    det = KeypointDetector(_with_metadata(tmp_path, '{"peak_threshold": 0.22}'), threads=1)
    assert det.assembler.peak_threshold == pytest.approx(0.22)
    plain = KeypointDetector(_with_metadata(tmp_path, None), threads=1)
    assert plain.assembler.peak_threshold == pytest.approx(0.4)   # the code's default


@pytest.mark.parametrize("bad", ['{"peak_threshold": 2.0}', '[1, 2]', '{"nonsense": 1}', "{"])
def test_bad_threshold_metadata_names_the_file(tmp_path, bad):
    with pytest.raises(ModelError, match="assembler"):
        KeypointDetector(_with_metadata(tmp_path, bad), threads=1)
