"""``ugv-recovery data check`` (every drop reason, exit codes, JSON) and ``--images`` for train
and eval on CVAT-style exports."""

from __future__ import annotations

import copy
import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from recovery.cli import build_parser, main
from recovery.coco import REASONS

REAL = Path(__file__).resolve().parents[1] / "data" / "real_ugv" / "labels.json"
NAMES = ["front_right", "rear_left", "front_left", "rear_right"]   # k4, k2, k1, k3
CORNERS = {"k1": (10.0, 5.0), "k2": (12.0, 40.0), "k3": (50.0, 42.0), "k4": (52.0, 6.0)}


def _kps(dx: float = 0.0) -> list[float]:
    out: list[float] = []
    for n in ("k4", "k2", "k1", "k3"):            # the order of NAMES
        x, y = CORNERS[n]
        out += [x + dx, y, 2]
    return out


def _clean(root: Path) -> dict:
    """A clean CVAT-style set: 3 images in ROOT/images, one UGV each, one person box."""
    (root / "images").mkdir(parents=True, exist_ok=True)
    (root / "annotations").mkdir(exist_ok=True)
    images, anns = [], []
    for i in range(3):
        cv2.imwrite(str(root / "images" / f"f{i}.png"), np.full((48, 64, 3), 50 * i, np.uint8))
        images.append({"id": i + 1, "file_name": f"f{i}.png", "width": 64, "height": 48})
        anns.append({"id": 100 + i, "image_id": i + 1, "category_id": 7, "keypoints": _kps(i),
                     "num_keypoints": 4, "bbox": [10.0, 5.0, 42.0, 37.0], "area": 1554.0,
                     "iscrowd": 0})
    anns.append({"id": 900, "image_id": 1, "category_id": 2, "bbox": [0, 0, 5, 5],
                 "iscrowd": 0})
    return {"images": images, "annotations": anns,
            "categories": [{"id": 2, "name": "person"},
                           {"id": 7, "name": "ugv", "keypoints": list(NAMES),
                            "skeleton": [[3, 2], [2, 4], [4, 1], [1, 3]]}]}


def _write(root: Path, data: dict) -> Path:
    p = root / "annotations" / "person_keypoints_default.json"
    p.write_text(json.dumps(data))
    return p


def _check(capsys, *argv: str) -> tuple[int, dict, str]:
    rc = main(["data", "check", *argv, "--json"])
    cap = capsys.readouterr()
    return rc, json.loads(cap.out.strip().splitlines()[-1]), cap.err


def test_data_is_a_subcommand():
    args = build_parser().parse_args(["data", "check", "set.json", "--images", "pics"])
    assert args.coco.name == "set.json" and args.images.name == "pics"


def test_clean_set_exits_0(tmp_path, capsys):
    p = _write(tmp_path, _clean(tmp_path))
    rc, rep, err = _check(capsys, str(p))
    assert rc == 0 and rep["ok"] and rep["counts"] == {} and rep["issues"] == []
    assert (rep["images"], rep["usable_images"], rep["annotations"],
            rep["usable_annotations"], rep["other_category_annotations"]) == (3, 3, 3, 3, 1)
    assert rep["category"]["order"] == ["front_left", "rear_left", "rear_right", "front_right"]
    assert "OK: everything is usable" in err                        # the report, on stderr
    assert main(["data", "check", str(p)]) == 0
    assert "k1 = 'front_left'" in capsys.readouterr().out


def _img(d, i):
    return d["images"][i]


def _ann(d, i):
    return d["annotations"][i]


def _garbage(root: Path, d: dict) -> None:
    (root / "images" / "f1.png").write_bytes(b"\x89PNG not an image")


# reason -> (mutation of the clean set, images dropped, UGV annotations dropped)
CASES = {
    "missing_image": (lambda r, d: _img(d, 1).update(file_name="gone.png"), 1, 1),
    "unreadable_image": (_garbage, 1, 1),
    "size_mismatch": (lambda r, d: _img(d, 1).update(width=640), 1, 1),
    "bad_image_entry": (lambda r, d: _img(d, 1).pop("height"), 1, 1),
    "duplicate_image_id": (lambda r, d: d["images"].append(dict(_img(d, 0))), 1, 0),
    "bad_annotation_entry": (lambda r, d: _ann(d, 1).update(id="a101"), 0, 1),
    "duplicate_annotation_id": (lambda r, d: d["annotations"].append(
        dict(_ann(d, 0), image_id=2)), 0, 1),
    "unknown_image": (lambda r, d: _ann(d, 1).update(image_id=42), 0, 1),
    "crowd": (lambda r, d: _ann(d, 1).update(iscrowd=1), 0, 1),
    "keypoint_count": (lambda r, d: _ann(d, 1).update(keypoints=_kps()[:9]), 0, 1),
    "bad_keypoints": (lambda r, d: _ann(d, 1)["keypoints"].__setitem__(0, "x"), 0, 1),
    "visibility": (lambda r, d: _ann(d, 1)["keypoints"].__setitem__(5, 3), 0, 1),
    "outside_image": (lambda r, d: _ann(d, 1)["keypoints"].__setitem__(6, 80.0), 0, 1),
    "bad_bbox": (lambda r, d: _ann(d, 1).update(bbox=[1, 2, 3]), 0, 1),
    "bad_ugv_gt": (lambda r, d: _img(d, 1).update(
        ugv_gt={"ugvs": [{"annotation_id": 101, "corners_px": [[1, 2]]}]}), 0, 1),
    "unmapped_names": (lambda r, d: d["categories"][1].update(
        keypoints=["nose", "tail", "front_left", "rear_right"]), 0, 3),
}


def test_every_reason_has_a_case():
    assert set(CASES) == set(REASONS)


@pytest.mark.parametrize("reason", list(CASES))
def test_each_drop_reason(tmp_path, capsys, reason):
    data = _clean(tmp_path)
    mutate, n_img, n_ann = CASES[reason]
    mutate(tmp_path, data)
    p = _write(tmp_path, data)
    rc, rep, err = _check(capsys, str(p))
    assert rc == 1 and not rep["ok"]
    assert rep["counts"] == {reason: 1}, rep["counts"]
    assert (rep["dropped_images"], rep["dropped_annotations"]) == (n_img, n_ann)
    assert rep["usable_annotations"] == 3 - n_ann + (reason == "duplicate_annotation_id")
    (issue,) = rep["issues"]
    assert issue["reason"] == reason and "person_keypoints_default.json" in issue["message"]
    assert rep["examples"][reason] == [issue["message"]]
    assert f"{reason}: 1 ({REASONS[reason]})" in err and issue["message"] in err
    if reason == "unmapped_names":
        assert "'nose'" in issue["message"] and "'tail'" in issue["message"]


def test_many_drops_counted_with_a_few_examples(tmp_path, capsys):
    data = _clean(tmp_path)
    for i in range(3):
        data["annotations"][i]["keypoints"][5] = 7
    data["annotations"][0]["iscrowd"] = 1
    p = _write(tmp_path, data)
    assert main(["data", "check", str(p), "--examples", "1"]) == 1
    out = capsys.readouterr().out
    assert "would drop 0 images and 3 UGV annotations" in out
    assert "visibility: 2 (" in out and "crowd: 1 (" in out and "... 1 more" in out
    rc, rep, _ = _check(capsys, str(p), "--examples", "1")
    assert rc == 1 and rep["counts"] == {"crowd": 1, "visibility": 2}
    assert len(rep["examples"]["visibility"]) == 1 and len(rep["issues"]) == 3


def test_no_decode_only_checks_existence(tmp_path, capsys):
    data = _clean(tmp_path)
    _garbage(tmp_path, data)
    p = _write(tmp_path, data)
    assert _check(capsys, str(p))[0] == 1
    assert _check(capsys, str(p), "--no-decode")[0] == 0


def test_unreadable_file_exits_2(tmp_path, capsys):
    bad = tmp_path / "bad.json"
    bad.write_text("{nope")
    rc, rep, err = _check(capsys, str(bad))
    assert rc == 2 and not rep["ok"] and "not valid JSON" in rep["error"] and "bad.json" in err
    assert main(["data", "check", str(tmp_path / "missing.json")]) == 2
    data = _clean(tmp_path)
    data["categories"] = [{"id": 7, "name": "ugv", "keypoints": ["a", "b"]}]
    rc, rep, _ = _check(capsys, str(_write(tmp_path, data)))
    assert rc == 2 and "4 keypoints" in rep["error"]


def test_images_root(tmp_path, capsys):
    data = _clean(tmp_path / "export")
    labels = tmp_path / "labels.json"
    labels.write_text(json.dumps(data))
    rc, rep, _ = _check(capsys, str(labels))
    assert rc == 1 and rep["counts"] == {"missing_image": 3}
    assert "looked in: " in rep["issues"][0]["message"]
    rc, rep, _ = _check(capsys, str(labels), "--images", str(tmp_path / "export" / "images"))
    assert rc == 0 and rep["search_roots"][0] == str(tmp_path / "export" / "images")


@pytest.mark.skipif(not REAL.is_file(), reason="tests/data/real_ugv is not in this checkout")
def test_real_labels_pass(capsys):
    rc, rep, _ = _check(capsys, str(REAL))
    assert rc == 0 and rep["usable_annotations"] == 4


def test_train_loads_samples_through_images(tmp_path, capsys, monkeypatch):
    pytest.importorskip("torch", reason="torch (the train extra) is not installed")
    from recovery.kpnet import train as kptrain

    data = _clean(tmp_path / "export")
    labels = tmp_path / "labels.json"
    labels.write_text(json.dumps(data))
    seen = {}

    def fake_run(self, progress=True):
        seen["trainer"] = self
        return {"epoch": 0}

    monkeypatch.setattr(kptrain.Trainer, "run", fake_run)
    argv = ["train", "--data", str(labels), "--val", str(labels), "--model", "star",
            "--out", str(tmp_path / "run"), "--input", "48x64", "--crop", "none",
            "--threads", "1", "--no-progress"]
    assert main(argv) == 2                                   # images not next to the JSON
    err = capsys.readouterr().err
    assert "not found; looked in" in err and "data check" in err
    assert main([*argv, "--images", str(tmp_path / "export" / "images")]) == 0
    t = seen["trainer"]
    assert t.cfg.images == str(tmp_path / "export" / "images")
    s = t.train_ds.samples[2]
    assert s.path == tmp_path / "export" / "images" / "f2.png"
    np.testing.assert_allclose(s.corners[0], [[12, 5], [14, 40], [52, 42], [54, 6]])  # k1..k4
    assert len(t.val_ds.samples) == 3
    x, hm, _, _ = t.train_ds.load(2)                         # the image reads, targets drawn
    assert x.shape == (3, 48, 64) and hm.shape[0] == 5


@pytest.mark.skipif(not REAL.is_file(), reason="tests/data/real_ugv is not in this checkout")
def test_eval_on_a_cvat_export_matches_the_original(tmp_path, capsys):
    """The real frames relabelled as a CVAT export (names permuted, category 5, images under
    another root): eval --images gives the same row as on the original file."""
    src = json.loads(REAL.read_text())
    pics = tmp_path / "pics"
    pics.mkdir()
    for im in src["images"]:
        shutil.copy(REAL.parent / im["file_name"], pics / im["file_name"])
    perm = [2, 0, 3, 1]                                      # file position -> our corner
    names = ["rear_right", "front_left", "front_right", "rear_left"]
    cvat = copy.deepcopy(src)
    cvat["categories"] = [{"id": 5, "name": "robot", "keypoints": names, "skeleton": []}]
    for a in cvat["annotations"]:
        k = np.asarray(a["keypoints"]).reshape(4, 3)
        a["keypoints"] = k[perm].ravel().tolist()
        a["category_id"] = 5
    (tmp_path / "export" / "annotations").mkdir(parents=True)
    labels = tmp_path / "export" / "annotations" / "person_keypoints_default.json"
    labels.write_text(json.dumps(cvat))

    def row(*argv):
        assert main(["eval", "--model", "star", "--json", *argv]) == 0
        r = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
        return {k: r[k] for k in ("n_gt", "tp", "fp", "fn", "iou", "dist_px", "oks_ap",
                                  "dist_per_corner")}

    assert row("--data", str(labels), "--images", str(pics)) == row("--data", str(REAL))
