"""tools/probes/recolour.py: a COCO set recoloured as a whole, the labels unchanged."""

import importlib.util
import json
from pathlib import Path

import cv2
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
REAL = ROOT / "tests/data/real_ugv/labels.json"


def _probe():
    spec = importlib.util.spec_from_file_location("recolour", ROOT / "tools/probes/recolour.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _hue_deg(bgr: tuple[int, int, int]) -> float:
    px = np.array([[bgr]], np.uint8)
    return 2.0 * float(cv2.cvtColor(px, cv2.COLOR_BGR2HSV)[0, 0, 0])


def test_hue_turn_moves_colours_and_keeps_greys():
    probe = _probe()
    img = np.zeros((4, 8, 3), np.uint8)
    img[:, :4] = (40, 40, 200)      # red (BGR)
    img[:, 4:] = (128, 128, 128)    # grey
    out = probe.recolour(img, hue_deg=120.0)
    assert abs(_hue_deg(tuple(int(v) for v in out[0, 0])) - 120.0) <= 4.0   # red -> green
    assert np.abs(out[:, 4:].astype(int) - 128).max() <= 1
    gray = probe.recolour(img, gray=True)
    assert (gray[..., 0] == gray[..., 1]).all() and (gray[..., 1] == gray[..., 2]).all()
    flat = probe.recolour(img, saturation=0.0)
    assert np.ptp(flat[0, 0].astype(int)) <= 1                # no saturation left: a grey


def test_recoloured_set_keeps_the_labels(tmp_path, capsys):
    probe = _probe()
    probe.main([str(REAL), str(tmp_path), "--hue", "60"])
    assert "4 frames" in capsys.readouterr().out
    src, out = json.loads(REAL.read_text()), json.loads((tmp_path / "test.json").read_text())
    assert out["annotations"] == src["annotations"]
    for a, b in zip(src["images"], out["images"], strict=True):
        orig = cv2.imread(str(REAL.parent / a["file_name"]))
        new = cv2.imread(str(tmp_path / b["file_name"]))
        assert new.shape == orig.shape and not np.array_equal(new, orig)
    with pytest.raises(SystemExit):
        probe.main([str(REAL), str(tmp_path / "x"), "--saturation", "-1"])
