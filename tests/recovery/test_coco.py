"""COCO keypoint reader: our files, third-party files, and validation errors."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np
import pytest

from recovery.coco import (
    KEYPOINT_ALIASES,
    CocoError,
    check_coco_keypoints,
    keypoint_order,
    load_coco_keypoints,
    normalise_keypoint_name,
    to_coco_dict,
)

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


# --- keypoint names, image roots (CVAT / Label Studio exports) ---------------------------------

REAL = Path(__file__).resolve().parents[1] / "data" / "real_ugv" / "labels.json"

#: k1..k4 of one UGV in a 64 x 48 image (our order)
CORNERS = [[10.0, 5.0], [12.0, 40.0], [50.0, 42.0], [52.0, 6.0]]


def write_cvat_export(root: Path, names=("rear_right", "Front Left", "front-right", "rl"),
                      subset_folder: bool = False) -> Path:
    """A CVAT 'COCO Keypoints 1.0' export: annotations/person_keypoints_default.json and
    images/<file> (images/default/<file> with ``subset_folder``), the keypoint names in
    another order than ours; returns the JSON's path."""
    import cv2

    img_dir = root / "images" / ("default" if subset_folder else "")
    img_dir.mkdir(parents=True, exist_ok=True)
    (root / "annotations").mkdir(parents=True, exist_ok=True)
    # our corner index of each file position (unknown names: by position)
    order = [KEYPOINT_ORDER_OF.get(n, pos) for pos, n in enumerate(names)]
    images, anns = [], []
    for i in range(2):
        fn = f"frame_{i:06d}.png"
        cv2.imwrite(str(img_dir / fn), np.full((48, 64, 3), 40 * (i + 1), np.uint8))
        images.append({"id": i + 1, "file_name": fn, "width": 64, "height": 48,
                       "license": 0, "flickr_url": "", "coco_url": "", "date_captured": 0})
        kps: list[float] = []
        for c in order:
            x, y = CORNERS[c]
            kps += [x + i, y, 2 if c != 2 else 1]
        anns.append({"id": 10 + i, "image_id": i + 1, "category_id": 1, "segmentation": [],
                     "area": 1800.0, "bbox": [10.0 + i, 5.0, 42.0, 37.0], "iscrowd": 0,
                     "attributes": {"occluded": False}, "keypoints": kps, "num_keypoints": 4})
    data = {"licenses": [{"name": "", "id": 0, "url": ""}], "info": {"description": ""},
            "categories": [{"id": 1, "name": "UGV", "supercategory": "",
                            "keypoints": list(names), "skeleton": [[1, 4], [4, 2], [2, 3]]}],
            "images": images, "annotations": anns}
    path = root / "annotations" / "person_keypoints_default.json"
    path.write_text(json.dumps(data))
    return path


#: the test's names -> our corner index (0 = k1)
KEYPOINT_ORDER_OF = {"rear_right": 2, "Front Left": 0, "front-right": 3, "rl": 1,
                     "1": 0, "2": 1, "3": 2, "4": 3, "top_front_left": 0, "port_rear": 1,
                     "starboard-rear": 2, "FR": 3}


@pytest.mark.parametrize("subset_folder", [False, True])
def test_cvat_export_names_in_another_order(tmp_path: Path, subset_folder: bool) -> None:
    path = write_cvat_export(tmp_path / "export", subset_folder=subset_folder)
    ds = load_coco_keypoints(path)
    assert [im.image_id for im in ds.images] == [1, 2]
    folder = tmp_path / "export" / "images" / ("default" if subset_folder else "")
    assert ds.images[0].path == folder / "frame_000000.png"
    u = ds.images[1].ugvs[0]
    np.testing.assert_allclose(u.keypoints, np.array(CORNERS) + [1, 0])   # k1..k4, our order
    np.testing.assert_array_equal(u.visibility, [2, 2, 1, 2])
    assert u.area == 1800.0


@pytest.mark.parametrize("names", [("1", "2", "3", "4"),
                                   ("FR", "top_front_left", "starboard-rear", "port_rear")])
def test_numbers_and_aliases(tmp_path: Path, names) -> None:
    ds = load_coco_keypoints(write_cvat_export(tmp_path, names=names))
    np.testing.assert_allclose(ds.images[0].ugvs[0].keypoints, CORNERS)


def test_keypoint_order_and_aliases() -> None:
    assert keypoint_order(["k1", "k2", "k3", "k4"]) == (0, 1, 2, 3)
    assert keypoint_order(["k4", "k3", "k2", "k1"]) == (3, 2, 1, 0)
    assert keypoint_order(["Front Left", "rear-left", "REAR_RIGHT", "front.right"]) == (0, 1, 2, 3)
    assert keypoint_order(["fl", "fl", "rr", "fr"]) is None           # two names, one corner
    assert keypoint_order(["a", "b", "c", "d"]) is None
    assert keypoint_order(["k1", "k2", "k3"]) is None
    seen = set()
    for corner, aliases in KEYPOINT_ALIASES.items():
        assert corner in aliases
        for a in aliases:                                          # one corner per alias
            assert normalise_keypoint_name(a) == a and a not in seen
            seen.add(a)


def test_unmapped_names_are_an_error_naming_file_and_names(tmp_path: Path) -> None:
    path = write_cvat_export(tmp_path, names=("nose", "tail", "k3", "k4"))
    with pytest.raises(CocoError) as exc:
        load_coco_keypoints(path)
    msg = str(exc.value)
    assert "person_keypoints_default.json" in msg and "'nose'" in msg and "'tail'" in msg
    path = write_cvat_export(tmp_path, names=("fl", "front_left", "k3", "k4"))
    with pytest.raises(CocoError, match="do not map"):
        load_coco_keypoints(path)


def test_images_root(tmp_path: Path) -> None:
    src = write_cvat_export(tmp_path / "export")
    labels = tmp_path / "labels" / "set.json"                      # the JSON moved away
    labels.parent.mkdir()
    labels.write_text(src.read_text())
    with pytest.raises(CocoError) as exc:
        load_coco_keypoints(labels)
    msg = str(exc.value)
    assert "image 1" in msg and "'frame_000000.png' not found" in msg
    assert f"looked in: {labels.parent}, {labels.parent / 'images'}" in msg
    pics = tmp_path / "export" / "images"
    for root in (pics, tmp_path / "export"):                       # the folder or above it
        ds = load_coco_keypoints(labels, images_root=root)
        assert ds.images[1].path == pics / "frame_000001.png"
    with pytest.raises(CocoError) as exc:
        load_coco_keypoints(labels, images_root=tmp_path / "nowhere")
    assert str(tmp_path / "nowhere") in str(exc.value)


def test_images_root_takes_the_base_name_of_a_server_path(tmp_path: Path) -> None:
    path = write_cvat_export(tmp_path / "export")
    d = json.loads(path.read_text())
    d["images"][0]["file_name"] = "/data/upload/3/frame_000000.png"   # Label Studio style
    d["images"][1]["file_name"] = "C:\\labels\\frame_000001.png"
    path.write_text(json.dumps(d))
    with pytest.raises(CocoError, match="not found"):
        load_coco_keypoints(path)
    ds = load_coco_keypoints(path, images_root=tmp_path / "export" / "images")
    assert [im.path.name for im in ds.images] == ["frame_000000.png", "frame_000001.png"]


def test_crowd_skipped_and_lenient_mode(tmp_path: Path) -> None:
    data = _third_party(tmp_path)
    data["annotations"].append(dict(data["annotations"][0], id=72, iscrowd=1))
    data["annotations"].append(dict(data["annotations"][0], id=73, image_id=99))
    p = _write(tmp_path, data)
    with pytest.raises(CocoError, match="unknown image_id 99"):
        load_coco_keypoints(p)
    ds = load_coco_keypoints(p, strict=False)
    assert [u.annotation_id for u in ds.images[0].ugvs] == [70]


def test_to_coco_dict_is_canonical(tmp_path: Path) -> None:
    ds = load_coco_keypoints(write_cvat_export(tmp_path))
    d = to_coco_dict(ds)
    assert d["categories"][0]["keypoints"] == ["k1", "k2", "k3", "k4"]
    a = d["annotations"][0]
    assert a["category_id"] == 1 and a["num_keypoints"] == 4 and a["area"] == 1800.0
    assert a["keypoints"][:3] == [10.0, 5.0, 2] and a["keypoints"][6:9] == [50.0, 42.0, 1]


@pytest.mark.skipif(not REAL.is_file(), reason="tests/data/real_ugv is not in this checkout")
def test_real_labels_load_and_check_clean() -> None:
    ds = load_coco_keypoints(REAL)
    assert len(ds) == 4 and all(len(im.ugvs) == 1 for im in ds.images)
    rep = check_coco_keypoints(REAL)
    assert rep.ok and rep.usable_annotations == 4
    assert rep.category["order"] == ["k1", "k2", "k3", "k4"]


def test_docs_list_the_aliases() -> None:
    """docs/data.md's alias table is KEYPOINT_ALIASES."""
    doc = (Path(__file__).resolve().parents[2] / "docs" / "data.md").read_text(encoding="utf-8")
    rows = {}
    for line in doc.splitlines():
        if line.startswith("| k") and "`" in line:
            corner, names = line.strip("|").split("|")[:2]
            rows[corner.split()[0]] = tuple(names.replace("`", " ").split())
    assert rows == KEYPOINT_ALIASES


def test_several_four_point_categories(tmp_path: Path) -> None:
    path = write_cvat_export(tmp_path)
    d = json.loads(path.read_text())
    d["categories"].append({"id": 2, "name": "marker", "keypoints": ["a", "b", "c", "d"]})
    path.write_text(json.dumps(d))
    ds = load_coco_keypoints(path)                       # the only one whose names map
    np.testing.assert_allclose(ds.images[0].ugvs[0].keypoints, CORNERS)
    d["categories"].append({"id": 3, "name": "other", "keypoints": ["k1", "k2", "k3", "k4"]})
    path.write_text(json.dumps(d))
    with pytest.raises(CocoError, match="several 4-keypoint categories"):
        load_coco_keypoints(path)


# ---------------------------------------------------------------------- writer
def test_corner_annotation_clips_its_box_to_the_image_and_skips_unseen_ugvs():
    from recovery.coco import corner_annotation

    px = np.array([[-20.0, 10.0], [40.0, 10.0], [40.0, 50.0], [-20.0, 50.0]])
    ann = corner_annotation(11, 1, px, np.array([1, 2, 2, 1]), 640, 360)
    assert ann["bbox"] == [0.0, 10.0, 40.0, 40.0] and ann["area"] == 1600.0
    assert ann["num_keypoints"] == 4 and ann["keypoints"][:3] == [-20.0, 10.0, 1]
    outside = px + np.array([1000.0, 0.0])
    assert corner_annotation(12, 1, outside, np.array([2, 2, 2, 2]), 640, 360) is None
    assert corner_annotation(13, 1, px, np.zeros(4, int), 640, 360) is None
    behind = px.copy()
    behind[0] = np.nan  # a corner behind the camera: the quad of the other three
    tri = corner_annotation(14, 1, behind, np.array([0, 2, 2, 2]), 640, 360)
    assert tri["area"] == pytest.approx(1600 - 0.5 * 40 * 80 / 3, abs=1e-3)
    assert tri["keypoints"][:3] == [0.0, 0.0, 0] and tri["num_keypoints"] == 3


def test_written_files_read_back_in_the_contract(tmp_path):
    import cv2

    from recovery.coco import coco_document, corner_annotation, load_coco_keypoints, write_coco

    cv2.imwrite(str(tmp_path / "a.png"), np.zeros((360, 640, 3), np.uint8))
    px = np.array([[100.0, 100.0], [200.0, 100.0], [200.0, 150.0], [100.0, 150.0]])
    ann = corner_annotation(11, 1, px, np.array([2, 2, 2, 2]), 640, 360)
    doc = coco_document([{"id": 1, "file_name": "a.png", "width": 640, "height": 360}], [ann],
                        {"description": "test", "renderer_version": 99})
    path = write_coco(tmp_path / "t.json", doc)
    ds = load_coco_keypoints(path)
    assert len(ds.images) == 1 and len(ds.images[0].ugvs) == 1
    np.testing.assert_allclose(ds.images[0].ugvs[0].keypoints, px)
    assert not (tmp_path / "t.json.tmp").exists()
