"""Evaluation of a detector on a COCO keypoint set: the paper's metrics, OKS AP, speed; and the
tuning of the assembly thresholds on cached network outputs.

Ground truth per UGV (recovery.coco.UgvAnnotation): the IoU polygon is the true projected quad
(``true_corners``, may reach outside the image; the IoU is taken inside the image) when all 4 are
known, else the annotated keypoints with v > 0; Dist uses the annotated keypoints with v > 0.
"""

from __future__ import annotations

import itertools
import logging
import time
from dataclasses import dataclass, field

import numpy as np

from recovery.keypoints.assembly import QuadAssembler
from recovery.keypoints.preprocess import Letterbox, grid_to_input, letterbox_geometry
from recovery.offline.keypoint_eval.breakdown import ImageRecord
from recovery.offline.keypoint_eval.metrics import (
    MetricsAccumulator,
    PaperMetrics,
    detection_to_coco,
)

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class GroundTruth:
    """One image's ground truth for the metrics (original pixels)."""

    image_id: int
    image_size: tuple[int, int]
    quads: list[np.ndarray]
    keypoints: list[np.ndarray]
    valid: list[np.ndarray]


def heatmap_argmax(res, detector, image_shape) -> np.ndarray | None:
    """Per corner channel, the original-image pixel (4, 2) of the heatmap's maximum over the
    letterboxed image (no threshold, no grouping): where the network puts each corner type.
    None in ROI mode (the maps then cover a crop only)."""
    if res.roi is not None or res.heatmaps is None:
        return None
    hm = np.asarray(res.heatmaps)
    hm = hm[0] if hm.ndim == 4 else hm
    h, w = image_shape[:2]
    lb = letterbox_geometry(w, h, *detector.input_size)
    s = detector.info.stride
    out = np.full((4, 2), np.nan)
    for c in range(4):
        iy, ix = np.unravel_index(int(np.argmax(hm[c])), hm[c].shape)
        out[c] = lb.to_original(grid_to_input(np.array([[ix, iy]], float), s))[0]
    return out


def _camera_poses(image) -> dict:
    """``T_cam_ugv`` (4x4) per annotation id, from the ``ugv_gt`` record of our renders."""
    out = {}
    for u in (image.extra or {}).get("ugvs", []):
        T = u.get("T_cam_ugv")
        if u.get("annotation_id") is not None and T is not None:
            out[u["annotation_id"]] = np.asarray(T, float)
    return out


def camera_azimuths(image) -> list[float]:
    """Per annotated UGV, where the camera stands seen from the UGV: the azimuth (deg) of the
    camera's centre in F^R, 0 straight ahead of the UGV (a front view), +-180 behind it (a rear
    view), +90 to starboard; NaN where the file does not say (e.g. real frames)."""
    poses = _camera_poses(image)
    out = []
    for u in image.ugvs:
        T = poses.get(u.annotation_id)
        if T is None:
            out.append(float("nan"))
            continue
        c = -T[:3, :3].T @ T[:3, 3]  # the camera centre in F^R (X starboard, Y forward)
        out.append(float(np.degrees(np.arctan2(c[0], c[1]))))
    return out


def camera_distances(image) -> list[float]:
    """Per annotated UGV of a ``CocoImage``, its distance from the camera (m) from the
    ``ugv_gt`` record (``T_cam_ugv``), NaN where the file does not say (e.g. real frames)."""
    by_ann = {}
    for u in (image.extra or {}).get("ugvs", []):
        T = u.get("T_cam_ugv")
        if u.get("annotation_id") is not None and T is not None:
            by_ann[u["annotation_id"]] = float(np.linalg.norm(np.asarray(T, float)[:3, 3]))
    return [by_ann.get(u.annotation_id, float("nan")) for u in image.ugvs]


def ground_truth(image) -> GroundTruth:
    """From a ``recovery.coco.CocoImage``."""
    quads, kps, valid = [], [], []
    for u in image.ugvs:
        vis = np.asarray(u.visibility) > 0
        tc = None if u.true_corners is None else np.asarray(u.true_corners, dtype=float)
        if tc is not None and np.all(np.isfinite(tc)):
            quads.append(tc)
        else:
            q = np.asarray(u.keypoints, dtype=float).copy()
            q[~vis] = np.nan
            quads.append(q)
        kps.append(np.asarray(u.keypoints, dtype=float))
        valid.append(vis)
    return GroundTruth(image.image_id, (image.width, image.height), quads, kps, valid)


def jittered_roi(gt: GroundTruth, jitter_px: float, rng: np.random.Generator) -> np.ndarray | None:
    """A predicted region as a tracker would give it: the first UGV's true quad shifted by a
    random offset of up to ``jitter_px`` per axis; None for a negative image."""
    for q in gt.quads:
        pts = q[np.all(np.isfinite(q), axis=1)]
        if len(pts):
            return pts + rng.uniform(-jitter_px, jitter_px, size=2)
    return None


@dataclass
class EvalResult:
    """Metrics, OKS AP, timing and (optionally) the cached network outputs for tuning."""

    metrics: PaperMetrics
    oks: dict[str, float]
    latency_ms: list[float]
    timings_ms: dict[str, float]
    roi_used: int
    cache: list[tuple[np.ndarray, np.ndarray, Letterbox, GroundTruth]] | None
    #: one per image, for :func:`recovery.offline.keypoint_eval.breakdown.breakdown`
    records: list[ImageRecord] = field(default_factory=list)

    @property
    def fps(self) -> float:
        return 1000.0 / float(np.mean(self.latency_ms)) if self.latency_ms else float("nan")


def evaluate(detector, dataset, roi_jitter_px: float | None = None, seed: int = 0,
             keep_maps: bool = False, limit: int | None = None, skip: int = 0,
             gt_json: dict | None = None,
             oks_sigma: float = 0.05, progress: bool = True) -> EvalResult:
    """Run ``detector`` on every image of a ``CocoKeypointDataset``.

    roi_jitter_px: when set, ROI mode with the region from the ground truth shifted by up to this
    many pixels (a tracker's prediction), with full-frame fallback. keep_maps: keep the
    full-frame network outputs for :func:`tune_assembler` (full-frame mode only).
    skip / limit: evaluate images[skip:skip + limit] only.
    Latency is the detector call (preprocess + network + assembly), image decoding excluded.
    """
    import cv2

    from recovery.offline.keypoint_eval.metrics import coco_keypoint_ap

    rng = np.random.default_rng(seed)
    acc = MetricsAccumulator()
    results: list[dict] = []
    latency: list[float] = []
    sums: dict[str, float] = {}
    cache = [] if keep_maps else None
    records: list[ImageRecord] = []
    roi_used = 0
    images = dataset.images[skip:skip + limit] if limit else dataset.images[skip:]
    it = images
    if progress:
        try:
            from tqdm import tqdm

            it = tqdm(images, desc="eval", unit="img", leave=False)
        except ImportError:
            pass
    for im in it:
        image = cv2.imread(str(im.path), cv2.IMREAD_COLOR)
        if image is None:
            raise FileNotFoundError(f"cannot read image {im.path} (image id {im.image_id})")
        gt = ground_truth(im)
        roi = jittered_roi(gt, roi_jitter_px, rng) if roi_jitter_px is not None else None
        t0 = time.perf_counter()
        res = detector.detect(image, roi=roi, return_maps=True)
        latency.append(1e3 * (time.perf_counter() - t0))
        roi_used += res.roi is not None
        for k, v in res.timings_ms.items():
            sums[k] = sums.get(k, 0.0) + v
        if keep_maps and res.roi is None:
            h, w = image.shape[:2]
            lb = letterbox_geometry(w, h, *detector.input_size)
            cache.append((res.heatmaps, res.pafs, lb, gt))
        preds = [u.corners for u in res.ugvs]
        match = acc.add(preds, gt.quads, gt.keypoints, gt.valid, gt.image_size)
        records.append(ImageRecord(domain=(im.extra or {}).get("domain"), pred_corners=preds,
                                   gt_quads=gt.quads, gt_keypoints=gt.keypoints,
                                   gt_valid=gt.valid, image_size=gt.image_size,
                                   distances_m=camera_distances(im), match=match,
                                   azimuths_deg=camera_azimuths(im),
                                   peak_px=heatmap_argmax(res, detector, image.shape),
                                   image_id=im.image_id, file_name=im.path.name))
        results += [detection_to_coco(im.image_id, u.corners, u.present, u.score)
                    for u in res.ugvs]
    oks = {}
    if gt_json is not None:
        oks = coco_keypoint_ap(gt_json, results, oks_sigma)
    n = max(len(images), 1)
    return EvalResult(metrics=acc.result(), oks=oks, latency_ms=latency,
                      timings_ms={k: v / n for k, v in sums.items()}, roi_used=roi_used,
                      cache=cache, records=records)


def score_assembler(assembler: QuadAssembler, cache, stride: int) -> PaperMetrics:
    """The paper's metrics of ``assembler`` on cached full-frame network outputs."""
    acc = MetricsAccumulator()
    for hm, pafs, lb, gt in cache:
        quads = assembler(hm, pafs)
        corners = [lb.to_original(grid_to_input(q.corners, stride)) for q in quads]
        acc.add(corners, gt.quads, gt.keypoints, gt.valid, gt.image_size)
    return acc.result()


#: The search grid of :func:`tune_assembler` (coordinate descent, 2 rounds).
TUNE_GRID: dict[str, list] = {
    "peak_threshold": [0.1, 0.15, 0.2, 0.3, 0.4, 0.5],
    "paf_threshold": [0.05, 0.1, 0.2, 0.3],
    "min_sample_fraction": [0.5, 0.6, 0.7, 0.8, 0.9],
    "complete_threshold": [None, 0.2, 0.3, 0.5, 0.7],
    "complete_search": [0.0, 0.4, 0.6, 0.8],
    "min_quad_score": [0.0, 0.1, 0.2, 0.3, 0.4],
    "nms_radius": [1.5, 2.0, 3.0],
    "refine_floor": [0.0, 0.1, 0.25, 0.5],
    "min_corners": [2, 3],
    "samples_per_edge": [None, 6, 10, 16],
}


def objective(m: PaperMetrics) -> tuple[float, float]:
    """Higher is better: F1 of precision and recall, then lower Dist."""
    p, r = m.precision, m.recall
    f1 = 0.0 if not (p + r > 0) or np.isnan(p) or np.isnan(r) else 2 * p * r / (p + r)
    return f1, -(m.dist_px if not np.isnan(m.dist_px) else 1e9)


def tune_assembler(cache, stride: int, start: dict | None = None,
                   grid: dict[str, list] | None = None, rounds: int = 2
                   ) -> tuple[dict, PaperMetrics, list[tuple[dict, tuple[float, float]]]]:
    """Coordinate descent over ``grid`` maximising :func:`objective` on cached outputs.

    Returns (best parameters, their metrics, the trial log).
    """
    grid = grid or TUNE_GRID
    best = dict(start or {})
    best_m = score_assembler(QuadAssembler(stride=stride, **best), cache, stride)
    trials = [(dict(best), objective(best_m))]
    for _, (name, values) in itertools.product(range(rounds), grid.items()):
        for v in values:
            cand = dict(best, **{name: v})
            if cand == best:
                continue
            m = score_assembler(QuadAssembler(stride=stride, **cand), cache, stride)
            trials.append((cand, objective(m)))
            if objective(m) > objective(best_m):
                best, best_m = cand, m
                log.info("tune: %s -> %s", cand, objective(m))
    return best, best_m, trials
