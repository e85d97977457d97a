"""The paper's detection metrics (UGV-KPNet, Li et al.) and COCO OKS keypoint AP.

Paper definitions, as implemented here:
- A UGV's region is the quadrilateral of its 4 corners. IoU is pixel-level: the pixels of the
  image whose centres lie inside each polygon (even-odd rule, half-open edges), counted.
- Per image, predicted and ground-truth UGVs are matched greedily by IoU (highest first, one to
  one); a match with IoU > 0.8 is a TP. Of several detections of one UGV the best is thus the TP
  and the others are FP; detections without a match are FP; unmatched UGVs are FN.
  Precision = TP / (TP + FP), Recall = TP / (TP + FN).
- IoU (the table's column) is the mean IoU over TP matches.
- Dist: over TP matches, the mean pixel distance of each corner type k1..k4 (corners present in the
  detection and inside the image in the ground truth, COCO v > 0), then the mean over the 4 types.
A detection with fewer than 3 present corners has no region (IoU 0); inferred corners count.
Undefined ratios (no detections, no ground truth, no TP) are NaN.
"""

from __future__ import annotations

import contextlib
import io
from dataclasses import dataclass, field

import numpy as np

IOU_THRESHOLD = 0.8


def polygon_mask(poly: np.ndarray, width: int, height: int) -> tuple[np.ndarray, int, int]:
    """Pixels of a width x height image whose centres are inside ``poly`` (N, 2), even-odd rule.

    Returns (mask, x0, y0): the mask covers only the polygon's bounding box, offset (x0, y0).
    Rows of ``poly`` with NaN are skipped; fewer than 3 vertices give an empty mask.
    """
    p = np.asarray(poly, dtype=np.float64).reshape(-1, 2)
    p = p[np.all(np.isfinite(p), axis=1)]
    if len(p) < 3:
        return np.zeros((0, 0), dtype=bool), 0, 0
    x0 = max(int(np.floor(p[:, 0].min())), 0)
    x1 = min(int(np.ceil(p[:, 0].max())), width - 1)
    y0 = max(int(np.floor(p[:, 1].min())), 0)
    y1 = min(int(np.ceil(p[:, 1].max())), height - 1)
    if x1 < x0 or y1 < y0:
        return np.zeros((0, 0), dtype=bool), 0, 0
    ys, xs = np.mgrid[y0:y1 + 1, x0:x1 + 1].astype(np.float64)
    inside = np.zeros(xs.shape, dtype=bool)
    for (ax, ay), (bx, by) in zip(p, np.roll(p, -1, axis=0), strict=True):
        crosses = (ay > ys) != (by > ys)
        with np.errstate(divide="ignore", invalid="ignore"):
            x_at = ax + (ys - ay) * (bx - ax) / (by - ay)
        inside ^= crosses & (xs < x_at)
    return inside, x0, y0


def quad_iou(pred: np.ndarray, gt: np.ndarray, image_size: tuple[int, int]) -> float:
    """Pixel-level IoU of two polygons (N, 2) within an image of (width, height)."""
    w, h = image_size
    ma, ax, ay = polygon_mask(pred, w, h)
    mb, bx, by = polygon_mask(gt, w, h)
    na, nb = int(ma.sum()), int(mb.sum())
    if na == 0 or nb == 0:
        return 0.0
    # Intersection on the overlap of the two bounding boxes.
    ox0, oy0 = max(ax, bx), max(ay, by)
    ox1, oy1 = min(ax + ma.shape[1], bx + mb.shape[1]), min(ay + ma.shape[0], by + mb.shape[0])
    inter = 0
    if ox1 > ox0 and oy1 > oy0:
        sa = ma[oy0 - ay:oy1 - ay, ox0 - ax:ox1 - ax]
        sb = mb[oy0 - by:oy1 - by, ox0 - bx:ox1 - bx]
        inter = int((sa & sb).sum())
    return inter / (na + nb - inter)


@dataclass(frozen=True)
class ImageMatch:
    """Matches of one image: TP (det index, gt index, IoU), FP det indices, FN gt indices."""

    tp: tuple[tuple[int, int, float], ...]
    fp: tuple[int, ...]
    fn: tuple[int, ...]


def corner_errors(pred: np.ndarray, gt: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """(4,) pixel distance of each predicted corner to its labelled one; NaN where the corner is
    not labelled (``valid`` false) or not predicted (NaN row). Original px."""
    p = np.asarray(pred, dtype=np.float64).reshape(-1, 2)
    g = np.asarray(gt, dtype=np.float64).reshape(-1, 2)
    ok = np.asarray(valid, dtype=bool) & np.all(np.isfinite(p), axis=1)
    return np.where(ok, np.hypot(*(p - g).T), np.nan)


def match_image(pred_quads: list[np.ndarray], gt_quads: list[np.ndarray],
                image_size: tuple[int, int], iou_threshold: float = IOU_THRESHOLD) -> ImageMatch:
    """Greedy one-to-one matching by IoU, highest first; TP when IoU > ``iou_threshold``."""
    ious = np.array([[quad_iou(p, g, image_size) for g in gt_quads] for p in pred_quads]
                    ).reshape(len(pred_quads), len(gt_quads))
    used_p: set[int] = set()
    used_g: set[int] = set()
    tp = []
    order = np.argsort(-ious, axis=None, kind="stable")
    for flat in order:
        i, j = np.unravel_index(flat, ious.shape)
        if ious[i, j] <= iou_threshold:
            break
        if i in used_p or j in used_g:
            continue
        used_p.add(int(i))
        used_g.add(int(j))
        tp.append((int(i), int(j), float(ious[i, j])))
    fp = tuple(i for i in range(len(pred_quads)) if i not in used_p)
    fn = tuple(j for j in range(len(gt_quads)) if j not in used_g)
    return ImageMatch(tp=tuple(tp), fp=fp, fn=fn)


@dataclass(frozen=True)
class PaperMetrics:
    """The paper's table columns (ratios in [0, 1], Dist in pixels) and their counts."""

    n_images: int
    n_gt: int
    tp: int
    fp: int
    fn: int
    precision: float
    recall: float
    iou: float
    dist_px: float
    dist_per_corner: tuple[float, float, float, float]

    def as_dict(self) -> dict:
        return {k: (None if isinstance(v, float) and np.isnan(v) else v)
                for k, v in vars(self).items()} | {
            "dist_per_corner": [None if np.isnan(v) else v for v in self.dist_per_corner]}


@dataclass
class MetricsAccumulator:
    """Adds images one at a time; ``result()`` gives the paper's metrics over all of them."""

    iou_threshold: float = IOU_THRESHOLD
    n_images: int = 0
    n_gt: int = 0
    tp: int = 0
    fp: int = 0
    fn: int = 0
    ious: list[float] = field(default_factory=list)
    dists: list[list[float]] = field(default_factory=lambda: [[], [], [], []])

    def add(self, pred_corners: list[np.ndarray], gt_quads: list[np.ndarray],
            gt_keypoints: list[np.ndarray], gt_valid: list[np.ndarray],
            image_size: tuple[int, int]) -> ImageMatch:
        """One image.

        pred_corners: per detection (4, 2) corners (NaN rows where missing), original pixels.
        gt_quads: per UGV (4, 2) polygon of the true quad (may reach outside the image).
        gt_keypoints, gt_valid: per UGV (4, 2) annotated corner pixels and (4,) bool (v > 0).
        """
        if not (len(gt_quads) == len(gt_keypoints) == len(gt_valid)):
            raise ValueError("gt_quads, gt_keypoints and gt_valid differ in length")
        m = match_image(pred_corners, gt_quads, image_size, self.iou_threshold)
        self.n_images += 1
        self.n_gt += len(gt_quads)
        self.tp += len(m.tp)
        self.fp += len(m.fp)
        self.fn += len(m.fn)
        for i, j, iou in m.tp:
            self.ious.append(iou)
            err = corner_errors(pred_corners[i], gt_keypoints[j], gt_valid[j])
            for k in np.nonzero(np.isfinite(err))[0]:
                self.dists[k].append(float(err[k]))
        return m

    def result(self) -> PaperMetrics:
        def ratio(a: int, b: int) -> float:
            return a / b if b else float("nan")

        per = tuple(float(np.mean(d)) if d else float("nan") for d in self.dists)
        finite = [v for v in per if not np.isnan(v)]
        return PaperMetrics(
            n_images=self.n_images, n_gt=self.n_gt, tp=self.tp, fp=self.fp, fn=self.fn,
            precision=ratio(self.tp, self.tp + self.fp), recall=ratio(self.tp, self.tp + self.fn),
            iou=float(np.mean(self.ious)) if self.ious else float("nan"),
            dist_px=float(np.mean(finite)) if finite else float("nan"), dist_per_corner=per)


def coco_keypoint_ap(gt: dict, results: list[dict], sigmas: float | list[float] = 0.05
                     ) -> dict[str, float]:
    """COCO keypoint AP (OKS) with pycocotools, as a second opinion.

    gt: the COCO keypoint JSON (dict). results: [{"image_id", "category_id": 1,
    "keypoints": [x, y, v] * 4, "score"}]. sigmas: per-keypoint OKS sigma (COCO's are 0.025 to
    0.107 for body joints; sharp corners suit 0.05). Returns AP, AP50, AP75, AR (0 when there
    are no results).
    """
    from pycocotools.coco import COCO
    from pycocotools.cocoeval import COCOeval

    keys = ("AP", "AP50", "AP75", "APm", "APl", "AR", "AR50", "AR75", "ARm", "ARl")
    if not results or not gt.get("annotations"):
        return {k: 0.0 for k in ("AP", "AP50", "AP75", "AR")}
    with contextlib.redirect_stdout(io.StringIO()):
        coco_gt = COCO()
        coco_gt.dataset = gt
        coco_gt.createIndex()
        coco_dt = coco_gt.loadRes(results)
        ev = COCOeval(coco_gt, coco_dt, "keypoints")
        ev.params.kpt_oks_sigmas = np.broadcast_to(np.asarray(sigmas, dtype=float), (4,)).copy()
        ev.params.imgIds = sorted(coco_gt.getImgIds())
        ev.evaluate()
        ev.accumulate()
        ev.summarize()
    stats = dict(zip(keys, (float(s) for s in ev.stats), strict=True))
    return {k: max(stats[k], 0.0) for k in ("AP", "AP50", "AP75", "AR")}


def detection_to_coco(image_id: int, corners: np.ndarray, present: np.ndarray, score: float
                      ) -> dict:
    """A COCO keypoint result record; missing corners are (0, 0, 0)."""
    kps: list[float] = []
    for (x, y), p in zip(np.asarray(corners, float), np.asarray(present, bool), strict=True):
        kps += [float(x), float(y), 1.0] if p else [0.0, 0.0, 0.0]
    return {"image_id": int(image_id), "category_id": 1, "keypoints": kps, "score": float(score)}
