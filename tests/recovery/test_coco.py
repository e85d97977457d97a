"""COCO keypoint reader: our files, third-party files, and validation errors."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np
import pytest

from recovery.coco import CocoError, load_coco_keypoints

CAT = {"id": 3, "name": "ugv", "supercategory": "vehicle", "keypoints": ["k1", "k2", "k3", "k4"],
       "skeleton": [[1, 2], [2, 3], [3, 4], [4, 1]]}


def _third_party(tmp_path: Path) -> dict:
    (tmp_path / "imgs").mkdir(exist_ok=True)
    for name in ("a.jpg", "b.png"):
        (tmp_path / "imgs" / name).write_bytes(b"\xff\xd8 not really an image")
    return {"images": [{"id": 7, "file_name": "imgs/a.jpg", "width": 1920, "height": 1080},
                       {"id": 9, "file_name": "imgs/b.png", "width": 640, "height": 360}],
            "annotations": [{"id": 70, "image_id": 7, "category_id": 3,
                             "keypoints": [100, 200, 2, 150.5, 260, 1, 300, 250, 2, 0, 0, 0],
                             "num_keypoints": 3, "bbox": [100, 200, 200, 60], "area": 9000,
                             "iscrowd": 0},
                            {"id": 71, "image_id": 7, "category_id": 5, "keypoints": [],
                             "bbox": [0, 0, 1, 1]}],
            "categories": [CAT, {"id": 5, "name": "person"}]}


def _write(tmp_path: Path, data: dict, name: str = "set.json") -> Path:
    p = tmp_path / name
    p.write_text(json.dumps(data))
    return p


def test_third_party_file(tmp_path: Path) -> None:
    ds = load_coco_keypoints(_write(tmp_path, _third_party(tmp_path)))
    assert [im.image_id for im in ds.images] == [7, 9]
    a = ds.images[0]
    assert a.path == tmp_path / "imgs" / "a.jpg"
    assert (a.width, a.height, a.extra) == (1920, 1080, None)
    assert len(a.ugvs) == 1                     # the person annotation is not a UGV
    u = a.ugvs[0]
    assert u.annotation_id == 70 and u.true_corners is None
    np.testing.assert_array_equal(u.visibility, [2, 1, 2, 0])
    np.testing.assert_allclose(u.keypoints, [[100, 200], [150.5, 260], [300, 250], [0, 0]])
    assert u.bbox == (100.0, 200.0, 200.0, 60.0)
    assert ds.images[1].ugvs == ()             # negative


def test_ugv_gt_true_corners(tmp_path: Path) -> None:
    data = _third_party(tmp_path)
    data["images"][0]["ugv_gt"] = {"scene": "grass", "seed": 1, "ugvs": [
        {"annotation_id": 70, "corners_px": [[100, 200], [150.5, 260], [300, 250], None],
         "visibility": [2, 1, 2, 0]}]}
    ds = load_coco_keypoints(_write(tmp_path, data))
    tc = ds.images[0].ugvs[0].true_corners
    np.testing.assert_allclose(tc[:3], [[100, 200], [150.5, 260], [300, 250]])
    assert np.all(np.isnan(tc[3]))
    assert ds.images[0].extra["scene"] == "grass"


def _expect(tmp_path: Path, data: dict, *needles: str, check_images: bool = True) -> None:
    p = _write(tmp_path, data, "bad.json")
    with pytest.raises(CocoError) as exc:
        load_coco_keypoints(p, check_images=check_images)
    msg = str(exc.value)
    assert "bad.json" in msg
    for n in needles:
        assert n in msg, msg


def test_validation_errors(tmp_path: Path) -> None:
    base = _third_party(tmp_path)
    with pytest.raises(CocoError, match="no such file"):
        load_coco_keypoints(tmp_path / "missing.json")
    (tmp_path / "junk.json").write_text("{not json")
    with pytest.raises(CocoError, match="junk.json: not valid JSON"):
        load_coco_keypoints(tmp_path / "junk.json")

    d = copy.deepcopy(base)
    d["images"][1]["file_name"] = "imgs/gone.jpg"
    _expect(tmp_path, d, "image 9", "not found")
    load_coco_keypoints(_write(tmp_path, d), check_images=False)     # allowed when not checking

    d = copy.deepcopy(base)
    d["annotations"][0]["keypoints"] = [1, 2, 2] * 5
    _expect(tmp_path, d, "annotation 70", "12 keypoint values", "15")

    d = copy.deepcopy(base)
    d["annotations"][0]["keypoints"][5] = 3
    _expect(tmp_path, d, "annotation 70", "visibility")

    d = copy.deepcopy(base)
    d["annotations"][0]["keypoints"][0] = float("nan")
    p = tmp_path / "bad.json"
    p.write_text(json.dumps(d))                  # json.dumps writes NaN, json.loads reads it
    with pytest.raises(CocoError, match="annotation 70.*non-finite"):
        load_coco_keypoints(p)

    d = copy.deepcopy(base)
    d["annotations"][0]["keypoints"][0] = 5000
    _expect(tmp_path, d, "annotation 70", "k1", "outside")

    d = copy.deepcopy(base)
    d["annotations"][0]["image_id"] = 8
    _expect(tmp_path, d, "annotation 70", "unknown image_id 8")

    d = copy.deepcopy(base)
    d["categories"] = [{"id": 3, "name": "ugv", "keypoints": ["a", "b", "c"]}]
    _expect(tmp_path, d, "category", "4 keypoints")

    d = copy.deepcopy(base)
    d["images"].append(dict(d["images"][0]))
    _expect(tmp_path, d, "image 7", "duplicate")

    d = copy.deepcopy(base)
    del d["annotations"]
    _expect(tmp_path, d, "annotations")

    d = copy.deepcopy(base)
    d["images"][0]["width"] = 0
    _expect(tmp_path, d, "image 7", "width")


def test_outside_but_not_labelled_is_fine(tmp_path: Path) -> None:
    d = _third_party(tmp_path)
    d["annotations"][0]["keypoints"][9:12] = [5000, -300, 0]   # v = 0 may carry any position
    ds = load_coco_keypoints(_write(tmp_path, d))
    np.testing.assert_array_equal(ds.images[0].ugvs[0].keypoints[3], [0, 0])
