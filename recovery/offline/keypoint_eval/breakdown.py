"""The transfer protocol's breakdown of an evaluation: rows per domain, size band and distance.

:func:`recovery.offline.keypoint_eval.evaluation.evaluate` keeps one :class:`ImageRecord` per
image; this module groups them:

- per domain axis value (``ugv_gt.domain`` of a domain-randomised render: appearance, ground,
  mount), the paper's P / R / IoU / Dist of those images;
- per quad size band (sqrt of the true quad's area in pixels: <20, 20-45, 45-70, >70), per
  camera distance band (m, from ``ugv_gt``'s ``T_cam_ugv``) and per framing (all four true
  corners inside the image, or the top face cut by the image border), the recall of the UGVs
  in it (a false detection belongs to no UGV, so these rows have no precision) and the corner
  error of the found ones, in pixels and as a share of the quad's size;
- the real-frame check: the share of UGVs whose best-overlapping detection has all four
  corners within ``corner_tol_px`` of the label, and the count of detections that match no UGV
  (and of those, how many lie on no labelled UGV at all: the background taken for a UGV, not a
  UGV mislocalised or found with a corner missing);
- the peak check: on single-UGV frames, the share of labelled corners whose heatmap channel
  peaks within ``corner_tol_px`` of the label (the network's raw guess, before grouping);
- the identity check: which labelled corner each channel's maximum lands on, overall and per
  view (front, side, rear), so a front/rear swap shows as such;
- the IoU ceiling: the recall that a detector finding every UGV with a given mean corner error
  would reach under the paper's IoU > 0.8 (thin, grazing quads need sub-pixel corners).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from recovery.coco import polygon_area
from recovery.offline.keypoint_eval.metrics import (
    IOU_THRESHOLD,
    ImageMatch,
    MetricsAccumulator,
    corner_errors,
    quad_iou,
)

#: Quad size bands (sqrt of area, px): (name, low, high).
SIZE_BANDS = (("<20", 0.0, 20.0), ("20-45", 20.0, 45.0), ("45-70", 45.0, 70.0),
              (">70", 70.0, float("inf")))
#: Camera-to-UGV distance bands (m).
DISTANCE_BANDS = (("<2 m", 0.0, 2.0), ("2-4 m", 2.0, 4.0), ("4-6 m", 4.0, 6.0),
                  (">6 m", 6.0, float("inf")))
#: Framing rows: the UGV's four true corners all inside the image, or some outside it.
FRAMINGS = ("in frame", "cut by border")
#: The real-frame bar: every corner within this many pixels of the hand label.
CORNER_TOL_PX = 8.0


@dataclass(frozen=True)
class ImageRecord:
    """What the breakdown needs of one evaluated image (original pixels)."""

    domain: dict | None
    pred_corners: list[np.ndarray]
    gt_quads: list[np.ndarray]
    gt_keypoints: list[np.ndarray]
    gt_valid: list[np.ndarray]
    image_size: tuple[int, int]
    distances_m: list[float]
    match: ImageMatch = field(repr=False)
    #: per corner channel, the heatmap maximum (4, 2) in original pixels (None: not taken)
    peak_px: np.ndarray | None = None
    #: per UGV, the camera's azimuth seen from the UGV (deg, 0 = front view; NaN: unknown)
    azimuths_deg: list[float] = field(default_factory=list)
    #: the image's COCO id and the name of its file (None where not known)
    image_id: int | None = None
    file_name: str | None = None


def quad_size_px(quad: np.ndarray) -> float:
    """sqrt of the area (px^2) of a (4, 2) quad; NaN when a corner is missing."""
    q = np.asarray(quad, dtype=float)
    if not np.all(np.isfinite(q)):
        return float("nan")
    return float(np.sqrt(polygon_area(q)))


def band_of(value: float, bands) -> str | None:
    """The name of the (name, low, high) band of ``bands`` that holds ``value`` (low <= value <
    high); None outside all of them (or NaN)."""
    for name, lo, hi in bands:
        if lo <= value < hi:
            return name
    return None


def _recall_rows(records: list[ImageRecord], key) -> dict[str, dict]:
    """Per row: UGVs, found ones (TP), recall, and the found ones' corner error: ``dist_px``
    (the mean over all their labelled, found corners, px; None when none was found; pooled,
    whereas the paper's Dist averages the four corner types' means) and ``dist_rel`` (the same
    over the found UGVs of known quad size, each corner's error over its UGV's size, a share:
    scale-free, so bands compare)."""
    rows: dict[str, dict] = {}
    errors: dict[str, list[np.ndarray]] = {}
    relative: dict[str, list[np.ndarray]] = {}
    for rec in records:
        matched = {j: i for i, j, _ in rec.match.tp}
        for j, quad in enumerate(rec.gt_quads):
            name = key(rec, j, quad)
            if name is None:
                continue
            r = rows.setdefault(name, {"n_gt": 0, "tp": 0})
            r["n_gt"] += 1
            if j in matched:
                r["tp"] += 1
                err = corner_errors(rec.pred_corners[matched[j]], rec.gt_keypoints[j],
                                    rec.gt_valid[j])
                err = err[np.isfinite(err)]
                errors.setdefault(name, []).append(err)
                relative.setdefault(name, []).append(err / quad_size_px(quad))
    for name, r in rows.items():
        r["recall"] = r["tp"] / r["n_gt"] if r["n_gt"] else float("nan")
        err = np.concatenate(errors.get(name, [np.zeros(0)]))
        rel = np.concatenate(relative.get(name, [np.zeros(0)]))
        rel = rel[np.isfinite(rel)]
        r["dist_px"] = float(err.mean()) if len(err) else None
        r["dist_rel"] = float(rel.mean()) if len(rel) else None
    return rows


def by_size(records: list[ImageRecord]) -> dict[str, dict]:
    """Recall per quad size band, in :data:`SIZE_BANDS` order."""
    rows = _recall_rows(records, lambda rec, j, q: band_of(quad_size_px(q), SIZE_BANDS))
    return {name: rows[name] for name, _, _ in SIZE_BANDS if name in rows}


def by_distance(records: list[ImageRecord]) -> dict[str, dict]:
    """Recall per camera distance band (UGVs with a known distance only)."""
    rows = _recall_rows(records, lambda rec, j, q: band_of(rec.distances_m[j], DISTANCE_BANDS)
                        if j < len(rec.distances_m) and np.isfinite(rec.distances_m[j])
                        else None)
    return {name: rows[name] for name, _, _ in DISTANCE_BANDS if name in rows}


def framing(quad: np.ndarray, image_size: tuple[int, int]) -> str | None:
    """``"in frame"`` when all four corners of ``quad`` (original px) lie inside the image of
    ``image_size`` (w, h), ``"cut by border"`` when one lies outside; None when one is unknown."""
    q = np.asarray(quad, dtype=float)
    if not np.all(np.isfinite(q)):
        return None
    w, h = image_size
    inside = (q[:, 0] >= 0) & (q[:, 0] <= w) & (q[:, 1] >= 0) & (q[:, 1] <= h)
    return FRAMINGS[0] if inside.all() else FRAMINGS[1]


def by_framing(records: list[ImageRecord]) -> dict[str, dict]:
    """Recall of the UGVs wholly in the image and of those cut by its border (the latter need
    the assembler to complete a corner it cannot see)."""
    rows = _recall_rows(records, lambda rec, j, q: framing(q, rec.image_size))
    return {name: rows[name] for name in FRAMINGS if name in rows}


def by_domain(records: list[ImageRecord]) -> dict[str, dict[str, dict]]:
    """{axis: {value: the paper's metrics of the images of that value}} (rendered domains)."""
    accs: dict[str, dict[str, MetricsAccumulator]] = {}
    for rec in records:
        for axis, value in (rec.domain or {}).items():
            acc = accs.setdefault(axis, {}).setdefault(str(value), MetricsAccumulator())
            acc.add(rec.pred_corners, rec.gt_quads, rec.gt_keypoints, rec.gt_valid,
                    rec.image_size)
    return {axis: {v: a.result().as_dict() for v, a in sorted(vals.items())}
            for axis, vals in sorted(accs.items())}


def on_a_labelled_ugv(pred: np.ndarray, gt_quads: list[np.ndarray], tol_px: float) -> bool:
    """Whether a detection lies on one of the labelled UGVs: the centroid of its found corners
    (pixels; a missing corner is NaN) inside a labelled quad or within ``tol_px`` of it."""
    pts = np.asarray(pred, float).reshape(-1, 2)
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    if not len(pts):
        return False
    centre = tuple(float(v) for v in pts.mean(axis=0))
    for quad in gt_quads:
        q = np.asarray(quad, np.float32).reshape(-1, 1, 2)
        if np.all(np.isfinite(q)) and cv2.pointPolygonTest(q, centre, True) >= -tol_px:
            return True
    return False


def corner_check(records: list[ImageRecord], tol_px: float = CORNER_TOL_PX) -> dict:
    """Per UGV, the detection that overlaps it most: are all its labelled corners within
    ``tol_px``? Returns the share found, the worst corner error per UGV (px, inf when nothing
    overlaps), the number of detections that match no UGV (false UGVs: IoU <= 0.8 with every
    label) and of those the ones on no labelled UGV at all (``false_on_background``; the rest
    are a UGV mislocalised or with a corner missing, see :func:`on_a_labelled_ugv`)."""
    worst: list[float] = []
    false_ugvs = false_on_background = 0
    for rec in records:
        false_ugvs += len(rec.match.fp)
        false_on_background += sum(not on_a_labelled_ugv(rec.pred_corners[i], rec.gt_quads,
                                                         tol_px) for i in rec.match.fp)
        for quad, kp, valid in zip(rec.gt_quads, rec.gt_keypoints, rec.gt_valid, strict=True):
            best, best_iou = None, 0.0
            for p in rec.pred_corners:
                iou = quad_iou(p, quad, rec.image_size) if np.all(np.isfinite(p)) else 0.0
                if iou > best_iou:
                    best, best_iou = p, iou
            if best is None:
                worst.append(float("inf"))
                continue
            err = np.hypot(*(np.asarray(best, float) - np.asarray(kp, float)).T)
            worst.append(float(np.max(err[np.asarray(valid, bool)])))
    found = sum(w <= tol_px for w in worst)
    return {"n_gt": len(worst), "found": found,
            "share": found / len(worst) if worst else float("nan"),
            "worst_corner_px": worst, "false_ugvs": false_ugvs,
            "false_on_background": false_on_background, "tol_px": tol_px}


def peak_check(records: list[ImageRecord], tol_px: float = CORNER_TOL_PX) -> dict:
    """On images with exactly one labelled UGV: how many of its labelled corners have their
    heatmap channel's maximum within ``tol_px`` (the network's raw guess, before any threshold
    or PAF grouping; a lower bar than :func:`corner_check`)."""
    n = hit = frames = 0
    for rec in records:
        if rec.peak_px is None or len(rec.gt_keypoints) != 1:
            continue
        frames += 1
        kp, valid = np.asarray(rec.gt_keypoints[0], float), np.asarray(rec.gt_valid[0], bool)
        err = np.hypot(*(rec.peak_px - kp).T)
        n += int(valid.sum())
        hit += int(np.count_nonzero(valid & (err <= tol_px)))
    return {"frames": frames, "corners": n, "within_tol": hit,
            "share": hit / n if n else float("nan"), "tol_px": tol_px}


#: View bands of :func:`identity_check` by the camera's azimuth seen from the UGV (deg).
VIEW_BANDS = (("front", 0.0, 45.0), ("side", 45.0, 135.0), ("rear", 135.0, 180.01))
#: The diagonally opposite corner of each corner (k1 <-> k3, k2 <-> k4): a front/rear swap.
OPPOSITE = (2, 3, 0, 1)


def identity_check(records: list[ImageRecord], tol_px: float = CORNER_TOL_PX) -> dict:
    """Which corner each heatmap channel's maximum lands on, on single-UGV frames with all four
    corners labelled: a 4 x 5 count matrix (rows: channels k1..k4; columns: the nearest
    labelled corner k1..k4 within ``max(tol_px, 15 % of the quad's width)``, else "none"), and
    the shares on the right corner and on the diagonally opposite one (a front/rear swap:
    the corners are found but not which is which). Also per view band (:data:`VIEW_BANDS`) where
    the camera's azimuth is known."""
    mats: dict[str, np.ndarray] = {}
    for rec in records:
        if rec.peak_px is None or len(rec.gt_keypoints) != 1 or not np.all(rec.gt_valid[0]):
            continue
        kp = np.asarray(rec.gt_keypoints[0], float)
        tol = max(tol_px, 0.15 * float(np.ptp(kp[:, 0])))
        az = rec.azimuths_deg[0] if rec.azimuths_deg else float("nan")
        keys = ["all"] + ([band_of(abs(az), VIEW_BANDS)] if np.isfinite(az) else [])
        for c in range(4):
            d = np.hypot(*(kp - rec.peak_px[c]).T)
            j = int(np.argmin(d))
            col = j if d[j] <= tol else 4
            for key in keys:
                mats.setdefault(key, np.zeros((4, 5), int))[c, col] += 1

    def summary(m: np.ndarray) -> dict:
        n = int(m.sum())
        right = int(np.trace(m[:, :4]))
        opposite = int(sum(m[c, OPPOSITE[c]] for c in range(4)))
        return {"matrix": m.tolist(), "channels": n,
                "right": right / n if n else float("nan"),
                "opposite": opposite / n if n else float("nan")}

    order = ["all"] + [name for name, _, _ in VIEW_BANDS]
    return {key: summary(mats[key]) for key in order if key in mats} | {"tol_px": tol_px}


#: Noisy copies of each UGV the IoU ceiling draws.
CEILING_DRAWS = 8


def iou_ceiling(records: list[ImageRecord], dist_px: float, draws: int = CEILING_DRAWS,
                seed: int = 0) -> dict:
    """The share of the labelled UGVs whose true quad, with every corner moved by isotropic
    Gaussian noise of mean length ``dist_px`` (px), still overlaps it with IoU above the
    paper's threshold: the recall ceiling of a detector that finds every UGV with that corner
    error. Overall and per size band; NaN shares for a NaN ``dist_px``."""
    rng = np.random.default_rng(seed)
    sigma = dist_px / np.sqrt(np.pi / 2)   # per axis: E|e| = sigma sqrt(pi / 2) in 2-D
    hits: dict[str, list[bool]] = {"all": []}
    for rec in records:
        for quad in rec.gt_quads:
            q = np.asarray(quad, float)
            if not np.all(np.isfinite(q)) or not np.isfinite(sigma):
                continue
            band = band_of(quad_size_px(q), SIZE_BANDS)
            for _ in range(draws):
                ok = quad_iou(q + rng.normal(0.0, sigma, q.shape), q, rec.image_size) \
                    > IOU_THRESHOLD
                hits["all"].append(ok)
                if band is not None:
                    hits.setdefault(band, []).append(ok)
    order = ["all"] + [name for name, _, _ in SIZE_BANDS]
    return {"dist_px": dist_px, "iou_threshold": IOU_THRESHOLD,
            "recall": {k: float(np.mean(hits[k])) if hits.get(k) else float("nan")
                       for k in order if k in hits}}


def breakdown(records: list[ImageRecord]) -> dict:
    """All rows of the protocol for one evaluated set."""
    return {"by_domain": by_domain(records), "by_size": by_size(records),
            "by_distance": by_distance(records), "by_framing": by_framing(records),
            "corner_check": corner_check(records),
            "peak_check": peak_check(records), "identity_check": identity_check(records)}
