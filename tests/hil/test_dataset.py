"""COCO dataset writer: layout, pycocotools, reader round trip, determinism, resume, bad --out."""

from __future__ import annotations

import json
import os
from pathlib import Path

import cv2
import numpy as np
import pytest

from hil.dataset import (
    RENDERER_VERSION,
    DatasetError,
    assign_splits,
    parse_mix,
    parse_splits,
    write_dataset,
)
from hil.poses import sample_frames
from recovery.cli import main
from recovery.coco import load_coco_keypoints
from recovery.config import load_config
from recovery.geometry import Scene

N = 14


def _files(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file() and ".render" not in p.parts}


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("render") / "ds"
    # Seed 4 with 14 frames covers a drive, random placements and at least one negative.
    write_dataset(out, N, seed=4, splits={"train": 0.5, "val": 0.5}, workers=1, progress=False)
    return out


def test_layout_and_pycocotools(dataset: Path) -> None:
    from pycocotools.coco import COCO
    total = 0
    for split in ("train", "val"):
        js = dataset / f"{split}.json"
        assert js.is_file()
        coco = COCO(str(js))
        cat = coco.loadCats(1)[0]
        assert cat["name"] == "ugv" and cat["keypoints"] == ["k1", "k2", "k3", "k4"]
        assert cat["skeleton"] == [[1, 2], [2, 3], [3, 4], [4, 1]]
        for img in coco.loadImgs(coco.getImgIds()):
            assert img["file_name"] == f"images/{split}/{img['id']:06d}.jpg"
            im = cv2.imread(str(dataset / img["file_name"]))
            assert im.shape == (360, 640, 3)
            total += 1
        for ann in coco.loadAnns(coco.getAnnIds()):
            assert len(ann["keypoints"]) == 12
            assert ann["num_keypoints"] == sum(v > 0 for v in ann["keypoints"][2::3])
    assert total == N


def test_reader_round_trip(dataset: Path) -> None:
    n_ann = n_neg = n_out = 0
    for split in ("train", "val"):
        raw = json.loads((dataset / f"{split}.json").read_text())
        assert raw["info"]["renderer_version"] == RENDERER_VERSION  # which renderer drew it
        ds = load_coco_keypoints(dataset / f"{split}.json")
        assert len(ds.images) == len(raw["images"])
        anns = {a["id"]: a for a in raw["annotations"]}
        for img in ds.images:
            assert img.path.is_file()
            gt = img.extra
            assert gt is not None and gt["camera"]["fx"] == 480.0
            assert np.asarray(gt["T_cam_world"]).shape == (4, 4)
            if not img.ugvs:
                n_neg += 1
            for u in img.ugvs:
                n_ann += 1
                a = anns[u.annotation_id]
                kp = np.asarray(a["keypoints"], float).reshape(4, 3)
                np.testing.assert_array_equal(u.visibility, kp[:, 2].astype(int))
                np.testing.assert_allclose(u.keypoints, kp[:, :2])
                lab = u.visibility > 0
                np.testing.assert_allclose(u.keypoints[lab], u.true_corners[lab], atol=1e-3)
                assert np.all(u.keypoints[~lab] == 0)
                for c in np.nonzero(~lab)[0]:           # v = 0: truly outside (or behind)
                    n_out += 1
                    x, y = u.true_corners[c]
                    assert not (0 <= x <= 639 and 0 <= y <= 359)
                x, y, w, h = u.bbox
                assert 0 <= x <= 640 and 0 <= y <= 360
                assert x + w <= 640 + 1e-6 and y + h <= 360 + 1e-6
                rec = next(r for r in gt["ugvs"] if r["annotation_id"] == u.annotation_id)
                assert rec["visibility"] == u.visibility.tolist()
                # The stored pose projects to the stored corners.
                scene = Scene.from_config(load_config())
                px, _ = scene.camera.project(
                    (np.asarray(rec["T_cam_ugv"]) @ np.column_stack(
                        [scene.corners_ugv, np.ones(4)]).T).T[:, :3])
                np.testing.assert_allclose(px, u.true_corners, atol=1e-3)
    assert n_ann > 0 and n_neg > 0 and n_out > 0


def test_same_seed_same_bytes_any_workers(dataset: Path, tmp_path: Path) -> None:
    out = tmp_path / "again"
    write_dataset(out, N, seed=4, splits={"train": 0.5, "val": 0.5}, workers=2, progress=False)
    assert _files(out) == _files(dataset)


def test_resume_after_interruption(dataset: Path, tmp_path: Path) -> None:
    import shutil
    out = tmp_path / "resume"
    shutil.copytree(dataset, out)
    before = _files(out)
    victim = sorted((out / "images").rglob("*.jpg"))[3]
    image_id = int(victim.stem)
    victim.unlink()
    (out / ".render" / "records" / f"{image_id:06d}.json").unlink()
    (out / "train.json").unlink()
    write_dataset(out, N, seed=4, splits={"train": 0.5, "val": 0.5}, workers=1, progress=False)
    assert _files(out) == before


def test_bad_out(dataset: Path, tmp_path: Path) -> None:
    f = tmp_path / "a_file"
    f.write_text("x")
    with pytest.raises(DatasetError, match="not a directory"):
        write_dataset(f, 2, progress=False)
    busy = tmp_path / "busy"
    busy.mkdir()
    (busy / "notes.txt").write_text("mine")
    with pytest.raises(DatasetError, match="not empty"):
        write_dataset(busy, 2, progress=False)
    with pytest.raises(DatasetError, match="other arguments"):
        write_dataset(dataset, N, seed=5, splits={"train": 0.5, "val": 0.5}, progress=False)
    write_dataset(busy, 2, seed=1, force=True, workers=1, progress=False)
    assert (busy / "notes.txt").exists()          # --force replaces only our outputs
    assert (busy / "train.json").exists()
    with pytest.raises(DatasetError, match="--n"):
        write_dataset(tmp_path / "zero", 0, progress=False)
    if hasattr(os, "geteuid") and os.geteuid() != 0:
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o500)
        try:
            with pytest.raises(DatasetError, match="not writable"):
                write_dataset(ro / "sub", 2, progress=False)
        finally:
            ro.chmod(0o700)


def test_splits() -> None:
    assert parse_splits("train:0.75,val:0.25") == {"train": 0.75, "val": 0.25}
    assert parse_splits("a:3,b:1") == {"a": 0.75, "b": 0.25}
    for bad, msg in (("train", "NAME:SHARE"), ("train:x", "not a number"), ("a:1,a:2", "twice"),
                     ("a:-1", "> 0"), ("", "nothing given")):
        with pytest.raises(DatasetError, match=msg):
            parse_splits(bad)
    scene = Scene.from_config(load_config())
    samples = sample_frames(400, 3, scene)
    split = assign_splits(samples, {"train": 0.75, "val": 0.25}, 3)
    by_group: dict[int, set[str]] = {}
    for s, name in zip(samples, split, strict=True):
        by_group.setdefault(s.group, set()).add(name)
    assert all(len(v) == 1 for v in by_group.values())          # a drive is never cut
    share = split.count("train") / len(split)
    assert 0.68 < share < 0.82


def test_mix() -> None:
    assert parse_mix("random:0.3, dock:0.2,edge:0") == {"random": 0.3, "dock": 0.2, "edge": 0.0}
    for bad, msg in (("dock", "NAME:SHARE"), ("dock:-0.1", ">= 0"), ("docking:0.1", "unknown"),
                     ("random:0.7,dock:0.5", "sum to 1.200"), ("", "nothing given")):
        with pytest.raises(DatasetError, match=msg):
            parse_mix(bad)


def test_mix_is_part_of_the_render(tmp_path: Path) -> None:
    out = tmp_path / "dock"
    write_dataset(out, 6, seed=2, splits={"train": 1.0}, workers=1, progress=False,
                  mix={"dock": 1.0})
    manifest = json.loads((out / ".render" / "manifest.json").read_text())
    assert manifest["mix"] == {"dock": 1.0}
    coco = json.loads((out / "train.json").read_text())
    assert len(coco["images"]) == 6 and len(coco["annotations"]) == 6  # one UGV per dock frame
    with pytest.raises(DatasetError, match="other arguments"):     # another mix: not a resume
        write_dataset(out, 6, seed=2, splits={"train": 1.0}, workers=1, progress=False)
    with pytest.raises(DatasetError, match="unknown frame kinds"):  # checked before writing
        write_dataset(tmp_path / "bad", 6, progress=False, mix={"docking": 0.5})
    assert not (tmp_path / "bad").exists()


def test_cli(tmp_path: Path, capsys) -> None:
    out = tmp_path / "cli"
    sheet = tmp_path / "sheet.png"
    rc = main(["render", "--n", "3", "--out", str(out), "--seed", "2", "--workers", "1",
               "--no-progress", "--preview", str(sheet), "--split", "train:1"])
    assert rc == 0
    assert (out / "train.json").exists() and sheet.exists()
    assert cv2.imread(str(sheet)) is not None
    rc = main(["render", "--n", "3", "--out", str(out), "--seed", "3", "--no-progress"])
    assert rc == 2
    assert "--force" in capsys.readouterr().err
    assert main(["render", "--n", "3"]) == 2
    sheet2 = tmp_path / "fresh.png"
    assert main(["render", "--preview", str(sheet2), "--seed", "1"]) == 0
    im = cv2.imread(str(sheet2))
    assert im.shape == (4 * 180, 4 * 320, 3)
    capsys.readouterr()
    assert main(["render", "--n", "3", "--out", str(tmp_path / "m"), "--mix", "docked:0.5",
                 "--no-progress"]) == 2
    assert "unknown frame kinds ['docked']" in capsys.readouterr().err
