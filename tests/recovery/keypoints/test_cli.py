"""`ugv-recovery detect`, `eval` and `bench detector` end to end with the map-encoder model."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from recovery.cli import main
from recovery.keypoints.preprocess import grid_to_input

from .models import encoder_model
from .synth import QUAD_A, QUAD_B, add_ugv, blank_maps, encode_maps_image


@pytest.fixture(scope="module")
def coco_set(tmp_path_factory):
    """3 encoded PNG images (UGV B; A and B; none), a COCO file, and the encoder model."""
    root = tmp_path_factory.mktemp("coco")
    (root / "images" / "val").mkdir(parents=True)
    scenes = [[QUAD_B], [QUAD_A, QUAD_B], []]
    images, anns = [], []
    for i, quads in enumerate(scenes, start=1):
        hm, pafs = blank_maps()
        for q in quads:
            add_ugv(hm, pafs, q)
        name = f"images/val/{i:06d}.png"
        cv2.imwrite(str(root / name), encode_maps_image(hm, pafs))
        images.append({"id": i, "file_name": name, "width": 640, "height": 360})
        for k, q in enumerate(quads):
            px = grid_to_input(q, 8)
            x0, y0 = px.min(0)
            x1, y1 = px.max(0)
            anns.append({"id": 10 * i + k, "image_id": i, "category_id": 1,
                         "keypoints": [v for x, y in px for v in (float(x), float(y), 2)],
                         "num_keypoints": 4, "bbox": [x0, y0, x1 - x0, y1 - y0],
                         "area": float((x1 - x0) * (y1 - y0)), "iscrowd": 0})
    coco = {"images": images, "annotations": anns,
            "categories": [{"id": 1, "name": "ugv", "supercategory": "vehicle",
                            "keypoints": ["k1", "k2", "k3", "k4"],
                            "skeleton": [[1, 2], [2, 3], [3, 4], [4, 1]]}]}
    (root / "val.json").write_text(json.dumps(coco))
    return root, encoder_model(root / "enc.onnx")


def _last_json(capsys):
    return json.loads(capsys.readouterr().out.strip().splitlines()[-1])


def test_detect_prints_corners_pose_and_writes_overlay(coco_set, tmp_path, capsys):
    root, model = coco_set
    img = root / "images" / "val" / "000002.png"
    rc = main(["detect", str(img), "--model", str(model), "--overlay", str(tmp_path), "--json"])
    assert rc == 0
    out = _last_json(capsys)["images"][0]
    assert len(out["ugvs"]) == 2
    errors = [np.abs(np.array(u["corners"]) - grid_to_input(QUAD_A, 8)).max() for u in out["ugvs"]]
    assert min(errors) < 1.5
    assert set(out["ugvs"][0]["pose"]) == {"ground", "lm"}
    # the configuration's detector: its second looks (zoom in, zoom out) ran, as in the system
    assert {"zoom_network", "zoom_out_network"} <= set(out["timings_ms"])
    overlay = cv2.imread(out["overlay"])
    assert overlay is not None and overlay.shape == (360, 640, 3)


def test_detect_reports_unreadable_image_and_missing_model(coco_set, tmp_path, capsys):
    _, model = coco_set
    rc = main(["detect", str(tmp_path / "nope.png"), "--model", str(model), "--json"])
    assert rc == 1 and "cannot read" in _last_json(capsys)["images"][0]["error"]
    assert main(["detect", str(tmp_path / "nope.png"), "--model", str(tmp_path / "m.onnx")]) == 2
    assert "not found" in capsys.readouterr().err


def test_eval_prints_the_table_row(coco_set, capsys):
    pytest.importorskip("pycocotools")
    root, model = coco_set
    assert main(["eval", "--data", str(root / "val.json"), "--model", str(model), "--json"]) == 0
    row = _last_json(capsys)
    for key in ("params_m", "gflops", "precision", "recall", "iou", "dist_px", "fps"):
        assert key in row
    assert row["precision"] == 1.0 and row["recall"] == 1.0
    assert (row["tp"], row["fp"], row["fn"]) == (3, 0, 0)
    assert row["iou"] > 0.95 and row["dist_px"] < 1.5
    if importlib.util.find_spec("onnx") is not None:  # graph_stats counts with onnx
        assert row["gflops"] == pytest.approx(13 * 45 * 80 * 192 / 1e9)
        assert row["params_m"] == pytest.approx((13 * 192 + 13) / 1e6)
    else:
        assert row["gflops"] is None and row["params_m"] is None
    assert row["oks_ap"] > 0.9 and row["fps"] > 0
    assert row["data_info"] == {}  # a hand-made file: no render info


def test_eval_writes_each_images_outcomes(coco_set, tmp_path, capsys):
    """--matches: one line per image, each UGV found or missed, for a paired comparison."""
    from recovery.offline.keypoint_eval.paired import read_outcomes

    root, model = coco_set
    out = tmp_path / "m.jsonl"
    assert main(["eval", "--data", str(root / "val.json"), "--model", str(model),
                 "--matches", str(out), "--json"]) == 0
    row = _last_json(capsys)
    lines = read_outcomes(out)
    assert len(lines) == row["n_images"]
    assert sum(len(x["ugvs"]) for x in lines) == row["n_gt"]
    assert sum(u["found"] for x in lines for u in x["ugvs"]) == row["tp"]
    assert sum(x["false"] for x in lines) == row["fp"]
    images = json.loads((root / "val.json").read_text())["images"]
    assert [x["file_name"] for x in lines] == [Path(im["file_name"]).name for im in images]
    missing = tmp_path / "no" / "m.jsonl"
    assert main(["eval", "--data", str(root / "val.json"), "--model", str(model),
                 "--matches", str(missing)]) == 2
    assert "--matches: no folder" in capsys.readouterr().err
    assert main(["eval", "--data", str(root / "val.json"), "--model", str(model),
                 "--matches", str(tmp_path)]) == 2
    assert "is a folder" in capsys.readouterr().err


def test_eval_roi_mode_and_tune(coco_set, capsys):
    root, model = coco_set
    # Image 1 only: UGV B is small enough for a 320 x 192 crop at scale 1, which the encoder
    # model decodes exactly (a scaled crop would scramble its encoding).
    assert main(["eval", "--data", str(root / "val.json"), "--model", str(model), "--limit", "1",
                 "--roi-jitter", "4", "--json"]) == 0
    row = _last_json(capsys)
    assert row["recall"] == 1.0 and row["precision"] == 1.0 and row["roi_used"] == 1
    assert main(["eval", "--data", str(root / "val.json"), "--model", str(model), "--tune",
                 "--json"]) == 0
    row = _last_json(capsys)
    assert row["tuned"]["recall"] == 1.0 and row["tuned"]["trials"] > 10


def test_bench_detector_json(coco_set, capsys):
    _, model = coco_set
    assert main(["bench", "detector", "--model", str(model), "--frames", "3", "--warmup", "1",
                 "--json"]) == 0
    figs = _last_json(capsys)
    e = figs["models"]["enc.onnx"]
    assert e["input"] == "360x640" and e["roi_input"] == "192x320"
    for mode in ("full", "looks", "roi"):
        assert e[mode]["network_ms"]["median"] > 0 and e[mode]["fps"] > 0
    # the bare full frame runs no second look; the configured one runs the zoom out (always,
    # a second whole-frame pass) and counts it in its total
    assert not any(k.startswith("zoom") for k in e["full"])
    assert e["second_looks"]["zoom_out_scale"] == 0.5
    looks = e["looks"]
    assert looks["zoom_out_network_ms"]["median"] > 0
    assert looks["total_ms"]["median"] >= looks["network_ms"]["median"] \
        + looks["zoom_out_network_ms"]["median"]


def test_bench_detector_defaults_to_the_configured_model(capsys):
    from recovery.keypoints.model import SHIPPED

    assert main(["bench", "detector", "--frames", "1", "--warmup", "0", "--json"]) == 0
    figs = _last_json(capsys)
    assert list(figs["models"]) == [SHIPPED["star-dr-wide"]]


def test_eval_defaults_to_the_configured_model(coco_set, capsys):
    """`eval` without --model runs the config's detector.model (star-dr-wide), as detect does."""
    from recovery.keypoints.model import SHIPPED

    root, _ = coco_set
    assert main(["eval", "--data", str(root / "val.json"), "--limit", "1", "--json"]) == 0
    out = capsys.readouterr().out
    row = json.loads(out.strip().splitlines()[-1])
    assert row["model"].endswith(SHIPPED["star-dr-wide"])
    assert "(shipped 'star-dr-wide', architecture star)" in out.splitlines()[0]


def test_eval_runs_the_configurations_input_size(coco_set, tmp_path, capsys):
    """eval measures the detector the configuration makes: its full-frame input size too (a
    smaller one, here 192 x 320, is what a user's config would ask for)."""
    from recovery.config import default_config_path

    root, model = coco_set
    text = default_config_path().read_text(encoding="utf-8")
    small = text.replace("input_width = 640", "input_width = 320").replace(
        "input_height = 360", "input_height = 192")
    assert small != text
    cfg = tmp_path / "small.toml"
    cfg.write_text(small, encoding="utf-8")
    args = ["eval", "--data", str(root / "val.json"), "--model", str(model), "--json"]
    assert main([*args, "--config", str(cfg)]) == 0
    assert _last_json(capsys)["input_size"] == [192, 320]
    assert main(args) == 0
    assert _last_json(capsys)["input_size"] == [360, 640]
