"""Reader and writer of COCO keypoint files for the UGV (ours, with the ``ugv_gt`` record, or
third-party).

Pure json + numpy (OpenCV only to decode images in :func:`check_coco_keypoints`). The contract is
in docs/data.md: one category whose 4 keypoints are the top corners k1..k4, matched by *name*
(``k1``..``k4`` or an alias of :data:`KEYPOINT_ALIASES`, in any order); per annotation 12 values
(x, y, v) with v in {0, 1, 2}. Image files are looked up under ``images_root`` (when given), the
JSON file's folder and ``images/`` below it, and for a JSON in an ``annotations/`` folder (CVAT's
COCO export) the export folder and its ``images/`` (and ``images/<subset>/``).

:func:`load_coco_keypoints` is strict: any violation raises :class:`CocoError` naming the file
and the image or annotation id (crowd annotations, ``iscrowd`` = 1, are skipped as COCO means
them). :func:`check_coco_keypoints` reads the same file leniently and reports every item that
the strict reader refuses or skips (:class:`CocoIssue`, reasons in :data:`REASONS`), with the
usable rest as a dataset (``ugv-recovery data check``). The writer side
(:func:`corner_annotation`, :func:`coco_document`, :func:`write_coco`) makes the files that the
renderer (``hil.dataset``) and the tools write, in the same contract.
"""

from __future__ import annotations

import json
import logging
import math
import os
import re
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path, PurePosixPath

import numpy as np

log = logging.getLogger(__name__)

#: How far outside the image (px) a labelled keypoint (v > 0) may lie before it is an error.
OUTSIDE_TOLERANCE_PX = 2.0

#: The corner names of our contract, in our order (F^R: X starboard, Y forward, Z up):
#: k1 (-W/2, +L/2) port-front, k2 (-W/2, -L/2) port-rear, k3 (+W/2, -L/2) starboard-rear,
#: k4 (+W/2, +L/2) starboard-front. Port = left, starboard = right, seen from behind the UGV
#: looking forward.
KEYPOINT_NAMES = ("k1", "k2", "k3", "k4")

#: Accepted keypoint names per corner (compared after :func:`normalise_keypoint_name`).
#: Numbers count in our order (CVAT names skeleton points "1".."4" by default); left/right are
#: the UGV's own port/starboard, front/rear its driving direction, never the image's.
KEYPOINT_ALIASES: dict[str, tuple[str, ...]] = {
    "k1": ("k1", "1", "kp1", "p1", "c1", "corner1", "point1",
           "front_left", "left_front", "fl", "lf", "port_front", "front_port"),
    "k2": ("k2", "2", "kp2", "p2", "c2", "corner2", "point2",
           "rear_left", "left_rear", "back_left", "left_back", "rl", "lr", "bl", "lb",
           "port_rear", "rear_port", "port_back", "back_port"),
    "k3": ("k3", "3", "kp3", "p3", "c3", "corner3", "point3",
           "rear_right", "right_rear", "back_right", "right_back", "rr", "br", "rb",
           "starboard_rear", "rear_starboard", "starboard_back", "back_starboard"),
    "k4": ("k4", "4", "kp4", "p4", "c4", "corner4", "point4",
           "front_right", "right_front", "fr", "rf", "starboard_front", "front_starboard"),
}

_ALIAS_INDEX: dict[str, int] = {a: i for i, k in enumerate(KEYPOINT_NAMES)
                                for a in KEYPOINT_ALIASES[k]}

#: Why an item is dropped (the keys of :attr:`CocoIssue.reason`).
REASONS: dict[str, str] = {
    "bad_image_entry": "image entry malformed (id, file_name, width, height)",
    "duplicate_image_id": "image id used before (the first entry is kept)",
    "missing_image": "image file not found",
    "unreadable_image": "image file cannot be decoded",
    "size_mismatch": "decoded image size differs from the entry's width x height",
    "bad_annotation_entry": "annotation entry malformed (not an object, id not an integer)",
    "duplicate_annotation_id": "annotation id used before (the first one is kept)",
    "unmapped_names": "the UGV category's keypoint names do not map to k1..k4",
    "unknown_image": "annotation of an image id that is not in images",
    "crowd": "crowd annotation (iscrowd = 1): not one UGV",
    "keypoint_count": "not 12 keypoint values (4 corners x, y, v)",
    "bad_keypoints": "keypoint values not numbers, or a labelled corner not finite",
    "visibility": "a v flag not 0, 1 or 2",
    "outside_image": f"a labelled corner more than {OUTSIDE_TOLERANCE_PX:g} px outside the image",
    "bad_bbox": "bbox not 4 finite numbers",
    "bad_ugv_gt": "ugv_gt corners_px malformed",
}

#: Reasons the strict reader skips instead of raising.
_SKIPPED_IN_STRICT = frozenset({"crowd"})


class CocoError(ValueError):
    """A COCO keypoint file is missing, malformed or violates the contract."""


@dataclass(frozen=True)
class UgvAnnotation:
    """One annotated UGV: keypoints (4, 2) px in k1..k4 order (0, 0 where v == 0), visibility
    (4,) 0/1/2, the true projected corners (4, 2) from ``ugv_gt`` when present (NaN rows for
    corners behind the camera), the COCO bbox (x, y, w, h) px and area (px², None if absent)."""

    annotation_id: int
    keypoints: np.ndarray
    visibility: np.ndarray
    true_corners: np.ndarray | None
    bbox: tuple[float, float, float, float]
    area: float | None = None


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


@dataclass(frozen=True)
class CocoIssue:
    """Something the strict reader refuses (or skips): ``reason`` (a key of :data:`REASONS`),
    the message (names the file and the id), the ids, and how many images and UGV annotations
    it drops (an image's annotations go with it)."""

    reason: str
    message: str
    image_id: int | None = None
    annotation_id: int | None = None
    images: int = 0
    annotations: int = 0

    def to_dict(self) -> dict:
        return {"reason": self.reason, "message": self.message, "image_id": self.image_id,
                "annotation_id": self.annotation_id, "images": self.images,
                "annotations": self.annotations}


@dataclass(frozen=True)
class CocoReport:
    """What :func:`check_coco_keypoints` found: the usable dataset, the issues, the totals in
    the file, the UGV category and the folders searched for images."""

    path: Path
    dataset: CocoKeypointDataset
    issues: tuple[CocoIssue, ...]
    n_images: int
    n_annotations: int
    n_other_annotations: int
    category: dict
    search_roots: tuple[Path, ...]

    @property
    def ok(self) -> bool:
        return not self.issues

    @property
    def usable_annotations(self) -> int:
        return sum(len(im.ugvs) for im in self.dataset.images)

    def counts(self) -> dict[str, int]:
        """Issues per reason, in the order of :data:`REASONS`."""
        c = Counter(i.reason for i in self.issues)
        return {r: c[r] for r in REASONS if c[r]}

    def to_dict(self, examples: int = 3) -> dict:
        by: dict[str, list[str]] = {}
        for i in self.issues:
            by.setdefault(i.reason, [])
            if len(by[i.reason]) < examples:
                by[i.reason].append(i.message)
        return {
            "file": str(self.path), "ok": self.ok, "images": self.n_images,
            "usable_images": len(self.dataset.images), "annotations": self.n_annotations,
            "usable_annotations": self.usable_annotations,
            "dropped_images": sum(i.images for i in self.issues),
            "dropped_annotations": sum(i.annotations for i in self.issues),
            "other_category_annotations": self.n_other_annotations,
            "category": self.category, "search_roots": [str(r) for r in self.search_roots],
            "counts": self.counts(), "examples": by,
            "issues": [i.to_dict() for i in self.issues],
        }


def normalise_keypoint_name(name: object) -> str:
    """Lower case, separators (space, '-', '.', '/') as '_', a leading 'top_' dropped."""
    s = re.sub(r"[\s\-./]+", "_", str(name).strip().lower()).strip("_")
    s = re.sub(r"_+", "_", s)
    if s.startswith("top_"):
        s = s[4:]
    return s


def keypoint_order(names: list) -> tuple[int, int, int, int] | None:
    """For a category's 4 keypoint names, the index in ``names`` of k1, k2, k3, k4; None unless
    every name maps (by :data:`KEYPOINT_ALIASES`) to a different corner."""
    if not isinstance(names, list) or len(names) != 4:
        return None
    idx = [_ALIAS_INDEX.get(normalise_keypoint_name(n)) for n in names]
    if None in idx or len(set(idx)) != 4:
        return None
    order = [0, 0, 0, 0]
    for pos, corner in enumerate(idx):
        order[corner] = pos
    return tuple(order)  # type: ignore[return-value]


def _int_id(value, what: str, where: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise CocoError(f"{where}: {what} must be an integer, got {value!r}")
    return value


def _ugv_category(cats: list, name: str) -> dict:
    """The UGV category: the one with 4 keypoints (named 'ugv' when several). Fatal errors
    (no usable category at all) raise; unmappable names are the caller's issue."""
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
            mapped = [c for c in good if keypoint_order(c["keypoints"]) is not None]
            if len(mapped) != 1:
                raise CocoError(f"{name}: several 4-keypoint categories "
                                f"{[c['id'] for c in good]} and not exactly one named 'ugv'")
            named = mapped
        good = named
    _int_id(good[0]["id"], "category id", name)
    return good[0]


def _subset_of(json_path: Path) -> str | None:
    """CVAT / COCO subset from the file name: person_keypoints_default.json -> 'default'."""
    m = re.match(r"^(?:person_keypoints|keypoints|instances)_(.+)$", json_path.stem)
    return m.group(1) if m else None


def image_search_roots(json_path: str | Path, images_root: str | Path | None = None
                       ) -> tuple[Path, ...]:
    """Folders where an image's ``file_name`` is looked up, in order: ``images_root`` (and its
    ``images/``, ``images/<subset>/``), the JSON's folder and its ``images/``, and for a JSON in
    an ``annotations/`` folder the folder above (the CVAT export) and its ``images/`` and
    ``images/<subset>/`` (subset from ``person_keypoints_<subset>.json``)."""
    json_path = Path(json_path)
    subset = _subset_of(json_path)
    roots: list[Path] = []

    def add(base: Path) -> None:
        roots.append(base)
        roots.append(base / "images")
        if subset:
            roots.append(base / "images" / subset)

    if images_root is not None:
        add(Path(images_root))
    folder = json_path.parent
    roots += [folder, folder / "images"]
    if folder.name == "annotations":
        add(folder.parent)
    out: list[Path] = []
    for r in roots:
        if r not in out:
            out.append(r)
    return tuple(out)


def resolve_image(file_name: str, roots: tuple[Path, ...], images_root: str | Path | None = None
                  ) -> Path | None:
    """The first existing file for ``file_name`` (an absolute path as is, then relative to each
    root; '\\' read as '/'); last, its base name under ``images_root`` (exports that keep a
    path of the labelling server). None when nothing exists."""
    fn = str(file_name).replace("\\", "/")
    rel = PurePosixPath(fn)
    if rel.is_absolute():
        if Path(fn).is_file():
            return Path(fn)
        rel = PurePosixPath(*rel.parts[1:]) if len(rel.parts) > 1 else PurePosixPath(rel.name)
    for r in roots:
        p = r / rel
        if p.is_file():
            return p
    if images_root is not None and len(rel.parts) > 1:
        p = Path(images_root) / rel.name
        if p.is_file():
            return p
    return None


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


class _Drop(Exception):
    """Internal: the current item is dropped (lenient mode)."""


def _read_json(path: Path) -> dict:
    name = str(path)
    if not path.is_file():
        raise CocoError(f"{name}: no such file (renders: `ugv-recovery render --n N --out DIR "
                        f"--split test:1.0` writes DIR/test.json; real frames: a COCO keypoint "
                        f"file, docs/data.md)")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise CocoError(f"{name}: not valid JSON ({exc})") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise CocoError(f"{name}: cannot read ({exc})") from None
    if not isinstance(data, dict):
        raise CocoError(f"{name}: top level must be a JSON object")
    for key in ("images", "annotations", "categories"):
        if not isinstance(data.get(key), list):
            raise CocoError(f"{name}: missing list {key!r}")
    return data


def _parse_ugv(ann: dict, order: tuple[int, int, int, int], w: int, h: int, extra: dict | None,
               where: str, fail: Callable[[str, str], None]) -> UgvAnnotation:
    """One UGV annotation, keypoints reordered to k1..k4; ``fail(reason, message)`` raises."""
    aid = ann["id"]
    kps = ann.get("keypoints")
    if not isinstance(kps, list) or len(kps) != 12:
        n = len(kps) if isinstance(kps, list) else "no"
        fail("keypoint_count", f"{where}: expected 12 keypoint values (4 corners x, y, v), "
                               f"got {n}")
    try:
        arr = np.array(kps, dtype=np.float64).reshape(4, 3)[list(order)]
    except (TypeError, ValueError):
        fail("bad_keypoints", f"{where}: keypoints must be numbers")
    vis_f = arr[:, 2]
    if not np.all(np.isin(vis_f, (0, 1, 2))):
        fail("visibility", f"{where}: visibility values must be 0, 1 or 2, got "
                           f"{vis_f.tolist()} (k1..k4)")
    vis = vis_f.astype(np.int64)
    xy = arr[:, :2].copy()
    lab = vis > 0
    if not np.all(np.isfinite(xy[lab])):
        fail("bad_keypoints", f"{where}: non-finite coordinates for a labelled keypoint")
    tol = OUTSIDE_TOLERANCE_PX
    bad = lab & ((xy[:, 0] < -tol) | (xy[:, 0] > w - 1 + tol) | (xy[:, 1] < -tol)
                 | (xy[:, 1] > h - 1 + tol))
    if bad.any():
        k = int(np.nonzero(bad)[0][0])
        fail("outside_image", f"{where}: keypoint k{k + 1} at ({xy[k, 0]:.1f}, {xy[k, 1]:.1f}) "
                              f"is outside the {w}x{h} image but has v={vis[k]}")
    xy[~lab] = 0.0
    bbox = ann.get("bbox", [0.0, 0.0, 0.0, 0.0])
    if not isinstance(bbox, list) or len(bbox) != 4 or not all(
            isinstance(b, int | float) and not isinstance(b, bool) and math.isfinite(b)
            for b in bbox):
        fail("bad_bbox", f"{where}: bbox must be 4 finite numbers")
    area = ann.get("area")
    area = float(area) if isinstance(area, int | float) and not isinstance(area, bool) \
        and math.isfinite(area) else None
    try:
        tc = _true_corners(extra, aid, where)
    except CocoError as exc:
        fail("bad_ugv_gt", str(exc))
    return UgvAnnotation(annotation_id=int(aid), keypoints=xy, visibility=vis, true_corners=tc,
                         bbox=tuple(float(b) for b in bbox), area=area)


def _read(path: Path, images_root, check_images: bool, read_images: bool,
          sink: Callable[[CocoIssue], None]) -> CocoReport:
    """The one reader; ``sink`` gets every issue (it raises in strict mode)."""
    name = str(path)
    data = _read_json(path)
    cat = _ugv_category(data["categories"], name)
    cat_id = cat["id"]
    order = keypoint_order(cat["keypoints"])
    roots = image_search_roots(path, images_root)
    issues: list[CocoIssue] = []

    def report(issue: CocoIssue) -> None:
        issues.append(issue)
        sink(issue)

    def fail(reason: str, message: str, **ids) -> None:
        report(CocoIssue(reason, message, **ids))
        raise _Drop

    # annotations of the UGV category per image id (for the counts of what an image drop takes)
    anns_per_image = Counter(a.get("image_id") for a in data["annotations"]
                             if isinstance(a, dict) and a.get("category_id") == cat_id
                             and not a.get("iscrowd"))
    names = [str(n) for n in cat["keypoints"]]
    category = {"id": cat_id, "name": cat.get("name"), "keypoints": names,
                "order": None if order is None else [names[i] for i in order]}
    if order is None:
        n_ugv = sum(anns_per_image.values())
        report(CocoIssue(
            "unmapped_names",
            f"{name}: category {cat_id} ({cat.get('name')!r}): keypoint names {names} do not map "
            f"to k1..k4 (accepted: k1..k4, 1..4, corner1..corner4, front_left/rear_left/"
            f"rear_right/front_right and the aliases in docs/data.md)", annotations=n_ugv))

    images: dict[int, dict] = {}
    dropped_images: set[int] = set()
    img_order: list[int] = []
    for img in data["images"]:
        try:
            if not isinstance(img, dict):
                fail("bad_image_entry", f"{name}: image entry is not an object: {img!r}")
            raw_id = img.get("id")
            try:
                iid = _int_id(raw_id, "image id", f"{name}: image {raw_id!r}")
            except CocoError as exc:
                fail("bad_image_entry", str(exc))
            where = f"{name}: image {iid}"
            n_anns = anns_per_image.get(iid, 0) if order is not None else 0
            if iid in images or iid in dropped_images:
                fail("duplicate_image_id", f"{where}: duplicate image id", image_id=iid, images=1)
            ids = {"image_id": iid, "images": 1, "annotations": n_anns}
            for key in ("file_name", "width", "height"):
                if key not in img:
                    dropped_images.add(iid)
                    fail("bad_image_entry", f"{where}: missing {key!r}", **ids)
            w, h = img["width"], img["height"]
            if not (isinstance(w, int) and isinstance(h, int) and not isinstance(w, bool)
                    and not isinstance(h, bool) and w > 0 and h > 0):
                dropped_images.add(iid)
                fail("bad_image_entry",
                     f"{where}: width/height must be positive integers, got {w}, {h}", **ids)
            fn = str(img["file_name"])
            p = resolve_image(fn, roots, images_root)
            if p is None:
                if check_images or read_images:
                    dropped_images.add(iid)
                    looked = ", ".join(str(r) for r in roots)
                    fail("missing_image", f"{where}: image file {fn!r} not found; looked in: "
                                          f"{looked}", **ids)
                p = roots[0] / fn
            if read_images:
                import cv2

                im = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
                if im is None:
                    dropped_images.add(iid)
                    fail("unreadable_image", f"{where}: image file {p} cannot be decoded", **ids)
                if im.shape[:2] != (h, w):
                    dropped_images.add(iid)
                    fail("size_mismatch", f"{where}: image file {p} is {im.shape[1]}x"
                                          f"{im.shape[0]}, the entry says {w}x{h}", **ids)
        except _Drop:
            continue
        images[iid] = {"entry": img, "path": p, "anns": []}
        img_order.append(iid)

    ann_ids: set[int] = set()
    n_ugv = n_other = 0
    for ann in data["annotations"]:
        try:
            if not isinstance(ann, dict):
                fail("bad_annotation_entry", f"{name}: annotation entry is not an object: "
                                             f"{ann!r}")
            is_ugv = ann.get("category_id") == cat_id
            n_ugv += is_ugv
            n_other += not is_ugv
            iid = ann.get("image_id")
            ids = {"image_id": iid if isinstance(iid, int) else None,
                   "annotations": int(is_ugv and order is not None)}
            raw_id = ann.get("id")
            try:
                aid = _int_id(raw_id, "annotation id", f"{name}: annotation {raw_id!r}")
            except CocoError as exc:
                fail("bad_annotation_entry", str(exc), **ids)
            where = f"{name}: annotation {aid}"
            ids["annotation_id"] = aid
            if aid in ann_ids:
                fail("duplicate_annotation_id", f"{where}: duplicate annotation id", **ids)
            ann_ids.add(aid)
            if not is_ugv or order is None:
                continue   # another category: not a UGV (or names unmapped: reported once)
            if ann.get("iscrowd"):
                fail("crowd", f"{where}: crowd annotation (iscrowd={ann.get('iscrowd')!r})",
                     **ids)
            if iid in dropped_images:
                continue   # dropped with its image
            if iid not in images:
                fail("unknown_image", f"{where}: unknown image_id {iid!r}", **ids)
            images[iid]["anns"].append(ann)
        except _Drop:
            continue

    out_images = []
    for iid in img_order:
        rec = images[iid]
        img = rec["entry"]
        w, h = img["width"], img["height"]
        extra = img.get("ugv_gt") if isinstance(img.get("ugv_gt"), dict) else None
        ugvs = []
        for ann in rec["anns"]:
            aid = ann["id"]
            where = f"{name}: annotation {aid} (image {iid})"

            def fail_ann(reason: str, message: str, aid=aid, iid=iid) -> None:
                fail(reason, message, annotation_id=aid, image_id=iid, annotations=1)

            try:
                ugvs.append(_parse_ugv(ann, order, w, h, extra, where, fail_ann))
            except _Drop:
                continue
        out_images.append(CocoImage(image_id=iid, path=rec["path"], width=w, height=h,
                                    ugvs=tuple(ugvs), extra=extra))
    return CocoReport(path=path, dataset=CocoKeypointDataset(path=path, images=tuple(out_images)),
                      issues=tuple(issues), n_images=len(data["images"]), n_annotations=n_ugv,
                      n_other_annotations=n_other, category=category, search_roots=roots)


def load_coco_keypoints(path: str | Path, check_images: bool = True,
                        images_root: str | Path | None = None, strict: bool = True
                        ) -> CocoKeypointDataset:
    """Load and validate a COCO keypoint JSON file.

    ``images_root``: a folder searched first for the images' ``file_name`` (see
    :func:`image_search_roots` for the rest). ``check_images`` also requires every image file
    to exist. Keypoints are returned in k1..k4 order whatever the file's order of names.
    Images without annotations are negatives (no UGV); crowd annotations are skipped.
    ``strict=False`` drops what violates the contract (logged as one warning with the counts)
    instead of raising; fatal problems (unreadable JSON, no 4-keypoint category) always raise.
    """
    path = Path(path)

    def sink(issue: CocoIssue) -> None:
        if issue.reason in _SKIPPED_IN_STRICT:
            log.debug("%s", issue.message)
            return
        if strict:
            raise CocoError(issue.message)

    rep = _read(path, images_root, check_images, False, sink)
    dropped = [i for i in rep.issues if i.reason not in _SKIPPED_IN_STRICT]
    if dropped:
        log.warning("%s: dropped %d images and %d UGV annotations (%s); "
                    "`ugv-recovery data check` lists them", path,
                    sum(i.images for i in dropped), sum(i.annotations for i in dropped),
                    ", ".join(f"{k} {v}" for k, v in rep.counts().items()))
    return rep.dataset


def check_coco_keypoints(path: str | Path, images_root: str | Path | None = None,
                         read_images: bool = True) -> CocoReport:
    """Read a COCO keypoint file leniently and report every item that the strict reader would
    refuse or skip. ``read_images`` also decodes each image (OpenCV) and compares its size with
    the entry. Raises :class:`CocoError` only when the file cannot be used at all."""
    return _read(Path(path), images_root, True, read_images, lambda issue: None)


# ---------------------------------------------------------------------- writer
#: The one UGV category of the files we write: k1..k4 and the quad's edges as the skeleton.
UGV_CATEGORY = {"id": 1, "name": "ugv", "supercategory": "vehicle",
                "keypoints": list(KEYPOINT_NAMES), "skeleton": [[1, 2], [2, 3], [3, 4], [4, 1]]}


def clip_polygon(poly: np.ndarray, w: float, h: float) -> np.ndarray:
    """Sutherland-Hodgman clip of a polygon (n, 2) px to the image [0, w] x [0, h]."""
    pts = [tuple(p) for p in poly]
    for axis, bound, keep_less in ((0, 0.0, False), (0, w, True), (1, 0.0, False),
                                   (1, h, True)):
        if not pts:
            break
        out = []
        for i in range(len(pts)):
            a, b = pts[i], pts[(i + 1) % len(pts)]
            ina = a[axis] <= bound if keep_less else a[axis] >= bound
            inb = b[axis] <= bound if keep_less else b[axis] >= bound
            if ina:
                out.append(a)
            if ina != inb:
                t = (bound - a[axis]) / (b[axis] - a[axis])
                out.append((a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])))
        pts = out
    return np.array(pts, dtype=float).reshape(-1, 2)


def polygon_area(p: np.ndarray) -> float:
    """Area (px^2) of a simple polygon (n, 2); 0 for fewer than 3 points."""
    if len(p) < 3:
        return 0.0
    x, y = p[:, 0], p[:, 1]
    return float(abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))) / 2)


def corner_annotation(ann_id: int, image_id: int, corners_px: np.ndarray,
                      visibility: np.ndarray, width: int, height: int) -> dict | None:
    """The COCO annotation of one UGV from its 4 corner pixels k1..k4 ((4, 2), NaN for a corner
    behind the camera) and COCO visibilities (0, 1, 2); bbox and area are of the corner quad
    clipped to the image. None when no part of the quad is in the image or no corner is
    labelled."""
    px = np.asarray(corners_px, dtype=float).reshape(4, 2)
    vis = np.asarray(visibility).reshape(4)
    quad = px[np.all(np.isfinite(px), axis=1)]
    clipped = clip_polygon(quad, float(width), float(height)) if len(quad) >= 3 \
        else np.zeros((0, 2))
    area = polygon_area(clipped)
    if area <= 0 or not np.any(vis > 0):
        return None
    kps: list[float] = []
    for c in range(4):
        kps += ([round(float(px[c, 0]), 3), round(float(px[c, 1]), 3), int(vis[c])]
                if vis[c] > 0 else [0.0, 0.0, 0])
    x0, y0 = clipped.min(axis=0)
    x1, y1 = clipped.max(axis=0)
    return {"id": int(ann_id), "image_id": int(image_id), "category_id": UGV_CATEGORY["id"],
            "keypoints": kps, "num_keypoints": int(np.count_nonzero(vis > 0)),
            "bbox": [round(float(x0), 3), round(float(y0), 3), round(float(x1 - x0), 3),
                     round(float(y1 - y0), 3)],
            "area": round(area, 3), "iscrowd": 0}


def coco_document(images: list[dict], annotations: list[dict], info: dict) -> dict:
    """A whole COCO keypoint file of ours: ``info`` (what made it), the UGV category, the
    images and annotations as given."""
    return {"info": dict(info), "licenses": [], "categories": [dict(UGV_CATEGORY)],
            "images": list(images), "annotations": list(annotations)}


def write_coco(path: str | Path, document: dict) -> Path:
    """Write a COCO document atomically (a temporary file renamed over ``path``)."""
    path = Path(path)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(document), encoding="utf-8")
    os.replace(tmp, path)
    return path


def annotation_dict(ugv: UgvAnnotation, image_id: int, annotation_id: int,
                    category_id: int = 1) -> dict:
    """A loaded UGV annotation as a COCO annotation dict in our canonical form (keypoints k1..k4
    as (x, y, v) px; the area, or the bbox's when the file had none)."""
    kps: list[float] = []
    for (x, y), v in zip(np.asarray(ugv.keypoints, float), np.asarray(ugv.visibility),
                         strict=True):
        kps += [float(x), float(y), int(v)]
    area = ugv.area if ugv.area is not None else float(ugv.bbox[2] * ugv.bbox[3])
    return {"id": annotation_id, "image_id": image_id, "category_id": category_id,
            "keypoints": kps, "num_keypoints": int(np.sum(np.asarray(ugv.visibility) > 0)),
            "bbox": list(ugv.bbox), "area": area, "iscrowd": 0}


def to_coco_dict(dataset: CocoKeypointDataset, category_id: int = 1) -> dict:
    """The dataset as a COCO keypoint JSON dict in our canonical form (one category ``ugv`` with
    k1..k4, keypoints in that order): what pycocotools' OKS evaluation should compare with."""
    images, anns = [], []
    for im in dataset.images:
        images.append({"id": im.image_id, "file_name": str(im.path), "width": im.width,
                       "height": im.height})
        anns += [annotation_dict(u, im.image_id, u.annotation_id, category_id) for u in im.ugvs]
    return {"images": images, "annotations": anns,
            "categories": [{**UGV_CATEGORY, "id": category_id}]}
