"""``ugv-recovery data merge`` / recovery.coco_merge: several COCO keypoint files as one."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from recovery.cli import main
from recovery.coco import CocoError, load_coco_keypoints
from recovery.coco_merge import merge_coco


def _set(root: Path, n: int, names: list[str], category_id: int, tag: int) -> Path:
    """n images in ROOT/images, one UGV each, keypoints listed in the order of ``names`` (a
    permutation of k1..k4), a ugv_gt record with true corners for each annotation."""
    (root / "images").mkdir(parents=True)
    corners = {"k1": (10.0, 5.0), "k2": (12.0, 40.0), "k3": (50.0, 42.0), "k4": (52.0, 6.0)}
    images, anns = [], []
    for i in range(n):
        cv2.imwrite(str(root / "images" / f"{tag}_{i}.png"), np.zeros((48, 64, 3), np.uint8))
        ann_id = 50 + 10 * i
        dx = tag % 7 + i                               # each image's UGV a little elsewhere
        kps = [v for k in names for v in (corners[k][0] + dx, corners[k][1], 2)]
        true = [[corners[k][0] + dx + 0.25, corners[k][1]] for k in ("k1", "k2", "k3", "k4")]
        images.append({"id": 7 + i, "file_name": f"{tag}_{i}.png", "width": 64, "height": 48,
                       "ugv_gt": {"ugvs": [{"annotation_id": ann_id, "corners_px": true}],
                                  "domain": {"tag": tag}}})
        anns.append({"id": ann_id, "image_id": 7 + i, "category_id": category_id,
                     "keypoints": kps, "num_keypoints": 4, "bbox": [10.0, 5.0, 42.0, 37.0],
                     "area": 1554.0, "iscrowd": 0})
    path = root / "set.json"
    path.write_text(json.dumps({"images": images, "annotations": anns, "categories": [
        {"id": category_id, "name": "ugv", "keypoints": names, "skeleton": []}]}))
    return path


@pytest.fixture()
def two(tmp_path):
    a = _set(tmp_path / "a", 3, ["k1", "k2", "k3", "k4"], 1, tag=0)
    b = _set(tmp_path / "b", 2, ["k3", "k1", "k4", "k2"], 9, tag=100)   # another order and id
    return a, b


def test_merge_takes_the_files_in_turn_in_canonical_form(two, tmp_path):
    a, b = two
    doc = merge_coco([a, b])
    names = [Path(im["file_name"]).name for im in doc["images"]]
    assert names == ["0_0.png", "100_0.png", "0_1.png", "100_1.png", "0_2.png"]
    assert all(Path(im["file_name"]).is_absolute() for im in doc["images"])
    assert [im["id"] for im in doc["images"]] == [1, 2, 3, 4, 5]
    assert [an["id"] for an in doc["annotations"]] == [1, 2, 3, 4, 5]
    assert doc["categories"][0]["keypoints"] == ["k1", "k2", "k3", "k4"]
    out = tmp_path / "merged.json"
    out.write_text(json.dumps(doc))
    merged = load_coco_keypoints(out)
    originals = [im for s in (load_coco_keypoints(a), load_coco_keypoints(b)) for im in s.images]
    by_name = {im.path.name: im for im in originals}
    for im in merged.images:
        src = by_name[im.path.name]
        np.testing.assert_allclose(im.ugvs[0].keypoints, src.ugvs[0].keypoints)   # k1..k4
        np.testing.assert_allclose(im.ugvs[0].true_corners, src.ugvs[0].true_corners)
        assert im.extra["domain"] == src.extra["domain"]


def test_merge_can_concatenate(two):
    a, b = two
    doc = merge_coco([a, b], interleave=False)
    names = [Path(im["file_name"]).name for im in doc["images"]]
    assert names == ["0_0.png", "0_1.png", "0_2.png", "100_0.png", "100_1.png"]
    assert doc["info"]["order"] == "concatenated"


def test_merge_cli_writes_the_file_and_refuses_bad_input(two, tmp_path, capsys):
    a, b = two
    out = tmp_path / "out" / "merged.json"
    assert main(["data", "merge", str(a), str(b), "--out", str(out)]) == 0
    assert "5 images, 5 UGV annotations from 2 files (interleaved)" in capsys.readouterr().out
    assert len(load_coco_keypoints(out).images) == 5
    assert main(["data", "merge", str(a), "--out", str(a)]) == 2          # would overwrite
    assert "is one of the inputs" in capsys.readouterr().err
    broken = tmp_path / "broken.json"
    broken.write_text("{not json")
    assert main(["data", "merge", str(a), str(broken), "--out", str(out)]) == 2
    assert "broken.json" in capsys.readouterr().err
    with pytest.raises(CocoError):
        merge_coco([a, broken])
    with pytest.raises(ValueError, match="no input"):
        merge_coco([])
