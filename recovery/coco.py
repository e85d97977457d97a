"""Reader of COCO keypoint files for the UGV (ours, with the ``ugv_gt`` record, or third-party).

Pure json + numpy. The contract is in docs/data.md: one category whose keypoints are the 4 top
corners k1..k4; per annotation 12 values (x, y, v) with v in {0, 1, 2}. Any violation raises
:class:`CocoError` naming the file and the image or annotation id.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

#: How far outside the image (px) a labelled keypoint (v > 0) may lie before it is an error.
OUTSIDE_TOLERANCE_PX = 2.0


class CocoError(ValueError):
    """A COCO keypoint file is missing, malformed or violates the contract."""


@dataclass(frozen=True)
class UgvAnnotation:
    """One annotated UGV: keypoints (4, 2) px (0, 0 where v == 0), visibility (4,) 0/1/2,
    the true projected corners (4, 2) from ``ugv_gt`` when present (NaN rows for corners behind
    the camera), and the COCO bbox (x, y, w, h) px."""

    annotation_id: int
    keypoints: np.ndarray
    visibility: np.ndarray
    true_corners: np.ndarray | None
    bbox: tuple[float, float, float, float]


@dataclass(frozen=True)
class CocoImage:
    """An image entry: resolved path, size (px), its UGVs and the ``ugv_gt`` record (or None)."""

    image_id: int
    path: Path
    width: int
    height: int
    ugvs: tuple[UgvAnnotation, ...]
    extra: dict | None


@dataclass(frozen=True)
class CocoKeypointDataset:
    """A loaded COCO keypoint file."""

    path: Path
    images: tuple[CocoImage, ...]

    def __len__(self) -> int:
        return len(self.images)


def _int_id(value, what: str, where: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise CocoError(f"{where}: {what} must be an integer, got {value!r}")
    return value


def _category_id(cats: list, name: str) -> int:
    """The id of the UGV category: the one with 4 keypoints (named 'ugv' when several)."""
    if not isinstance(cats, list) or not cats:
        raise CocoError(f"{name}: no categories")
    good = []
    for c in cats:
        if not isinstance(c, dict) or "id" not in c:
            raise CocoError(f"{name}: category without an id: {c!r}")
        kps = c.get("keypoints")
        if isinstance(kps, list) and len(kps) == 4:
            good.append(c)
    if not good:
        ids = [c.get("id") for c in cats]
        raise CocoError(f"{name}: category id(s) {ids}: none has the 4 keypoints k1..k4")
    if len(good) > 1:
        named = [c for c in good if c.get("name") == "ugv"]
        if len(named) != 1:
            raise CocoError(f"{name}: several 4-keypoint categories {[c['id'] for c in good]} "
                            "and not exactly one named 'ugv'")
        good = named
    return _int_id(good[0]["id"], "category id", name)


def _true_corners(ugv_gt: dict | None, ann_id: int, where: str) -> np.ndarray | None:
    if not isinstance(ugv_gt, dict):
        return None
    for u in ugv_gt.get("ugvs", []) or []:
        if isinstance(u, dict) and u.get("annotation_id") == ann_id:
            raw = u.get("corners_px")
            if not isinstance(raw, list) or len(raw) != 4:
                raise CocoError(f"{where}: ugv_gt corners_px must list 4 corners")
            out = np.full((4, 2), np.nan)
            for i, c in enumerate(raw):
                if c is None:
                    continue
                if not isinstance(c, list | tuple) or len(c) != 2:
                    raise CocoError(f"{where}: ugv_gt corners_px[{i}] must be [x, y] or null")
                out[i] = [float(c[0]), float(c[1])]
            return out
    return None


def load_coco_keypoints(path: str | Path, check_images: bool = True) -> CocoKeypointDataset:
    """Load and validate a COCO keypoint JSON file; image paths resolve relative to its folder.

    ``check_images`` also requires every image file to exist. Images without annotations are
    negatives (no UGV).
    """
    path = Path(path)
    name = str(path)
    if not path.is_file():
        raise CocoError(f"{name}: no such file")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise CocoError(f"{name}: not valid JSON ({exc})") from None
    except OSError as exc:
        raise CocoError(f"{name}: cannot read ({exc})") from None
    if not isinstance(data, dict):
        raise CocoError(f"{name}: top level must be a JSON object")
    for key in ("images", "annotations", "categories"):
        if not isinstance(data.get(key), list):
            raise CocoError(f"{name}: missing list {key!r}")
    cat_id = _category_id(data["categories"], name)
    root = path.parent
    images: dict[int, dict] = {}
    order: list[int] = []
    for img in data["images"]:
        if not isinstance(img, dict):
            raise CocoError(f"{name}: image entry is not an object: {img!r}")
        iid = _int_id(img.get("id"), "image id", f"{name}: image {img.get('id')!r}")
        where = f"{name}: image {iid}"
        if iid in images:
            raise CocoError(f"{where}: duplicate image id")
        for key in ("file_name", "width", "height"):
            if key not in img:
                raise CocoError(f"{where}: missing {key!r}")
        w, h = img["width"], img["height"]
        if not (isinstance(w, int) and isinstance(h, int) and w > 0 and h > 0):
            raise CocoError(f"{where}: width/height must be positive integers, got {w}, {h}")
        p = root / str(img["file_name"])
        if check_images and not p.is_file():
            raise CocoError(f"{where}: image file {p} not found")
        images[iid] = {"entry": img, "path": p, "anns": []}
        order.append(iid)
    ann_ids: set[int] = set()
    for ann in data["annotations"]:
        if not isinstance(ann, dict):
            raise CocoError(f"{name}: annotation entry is not an object: {ann!r}")
        aid = _int_id(ann.get("id"), "annotation id", f"{name}: annotation {ann.get('id')!r}")
        where = f"{name}: annotation {aid}"
        if aid in ann_ids:
            raise CocoError(f"{where}: duplicate annotation id")
        ann_ids.add(aid)
        if ann.get("category_id") != cat_id:
            continue   # another category: not a UGV
        iid = ann.get("image_id")
        if iid not in images:
            raise CocoError(f"{where}: unknown image_id {iid!r}")
        images[iid]["anns"].append(ann)
    out_images = []
    for iid in order:
        rec = images[iid]
        img = rec["entry"]
        w, h = img["width"], img["height"]
        extra = img.get("ugv_gt") if isinstance(img.get("ugv_gt"), dict) else None
        ugvs = []
        for ann in rec["anns"]:
            aid = ann["id"]
            where = f"{name}: annotation {aid} (image {iid})"
            kps = ann.get("keypoints")
            if not isinstance(kps, list) or len(kps) != 12:
                n = len(kps) if isinstance(kps, list) else "no"
                raise CocoError(f"{where}: expected 12 keypoint values (4 corners x, y, v), "
                                f"got {n}")
            try:
                arr = np.array(kps, dtype=np.float64).reshape(4, 3)
            except (TypeError, ValueError):
                raise CocoError(f"{where}: keypoints must be numbers") from None
            vis_f = arr[:, 2]
            if not np.all(np.isin(vis_f, (0, 1, 2))):
                raise CocoError(f"{where}: visibility values must be 0, 1 or 2, got "
                                f"{vis_f.tolist()}")
            vis = vis_f.astype(np.int64)
            xy = arr[:, :2].copy()
            lab = vis > 0
            if not np.all(np.isfinite(xy[lab])):
                raise CocoError(f"{where}: non-finite coordinates for a labelled keypoint")
            tol = OUTSIDE_TOLERANCE_PX
            bad = lab & ((xy[:, 0] < -tol) | (xy[:, 0] > w - 1 + tol) | (xy[:, 1] < -tol)
                         | (xy[:, 1] > h - 1 + tol))
            if bad.any():
                k = int(np.nonzero(bad)[0][0])
                raise CocoError(f"{where}: keypoint k{k + 1} at ({xy[k, 0]:.1f}, {xy[k, 1]:.1f}) "
                                f"is outside the {w}x{h} image but has v={vis[k]}")
            xy[~lab] = 0.0
            bbox = ann.get("bbox", [0.0, 0.0, 0.0, 0.0])
            if not isinstance(bbox, list) or len(bbox) != 4 or not all(
                    isinstance(b, int | float) and math.isfinite(b) for b in bbox):
                raise CocoError(f"{where}: bbox must be 4 finite numbers")
            ugvs.append(UgvAnnotation(annotation_id=int(aid), keypoints=xy, visibility=vis,
                                      true_corners=_true_corners(extra, aid, where),
                                      bbox=tuple(float(b) for b in bbox)))
        out_images.append(CocoImage(image_id=iid, path=rec["path"], width=w, height=h,
                                    ugvs=tuple(ugvs), extra=extra))
    return CocoKeypointDataset(path=path, images=tuple(out_images))
