"""Probe: is a missed UGV lost by the network's heatmaps or by the assembly? Not library code::

    python tools/probes/assembly_losses.py MODEL COCO_JSON

For every labelled UGV (full-frame network outputs, no zoom) it counts the corners that have a
heatmap peak of their own type above the peak threshold within 8 px of the label, and sorts the
misses (no detection with quad IoU > 0.8) by what the assembly made of them: with >= 3 such
peaks, a 4-corner detection that overlaps (IoU > 0.3, localisation: the corners are there but
not precise enough for IoU 0.8), a 3-corner one (the fourth corner completed too far), or none
(the peaks were never grouped). Rows per size band.
"""

from __future__ import annotations

import sys
from collections import Counter

import numpy as np

from recovery.coco import load_coco_keypoints
from recovery.keypoints.detector import KeypointDetector
from recovery.keypoints.model import resolve_model
from recovery.keypoints.preprocess import grid_to_input
from recovery.offline.keypoint_eval.breakdown import SIZE_BANDS, band_of, quad_size_px
from recovery.offline.keypoint_eval.evaluation import evaluate
from recovery.offline.keypoint_eval.metrics import quad_iou

TOL_PX = 8.0


def peaks_in_image(assembler, heatmaps, letterbox, stride: int) -> list[np.ndarray]:
    """Per corner type, the assembler's refined peaks (n, 2) in original-image pixels."""
    hm = np.asarray(heatmaps, dtype=np.float64)
    peaks = assembler.refine_peaks(hm, assembler.find_peaks(hm))
    return [letterbox.to_original(grid_to_input(p[:, :2], stride)) if len(p)
            else np.zeros((0, 2)) for p in peaks]


def miss_kind(quad: np.ndarray, detections: list, image_size) -> str:
    """What the assembly made of a UGV whose corners have peaks."""
    best, best_iou = None, 0.3
    for corners, n_corners in detections:
        iou = quad_iou(corners, quad, image_size)
        if iou > best_iou:
            best, best_iou = n_corners, iou
    if best is None:
        return "not grouped (no detection with IoU > 0.3)"
    return "4 corners, IoU 0.3-0.8 (localisation)" if best == 4 else \
        f"{best} corners, IoU 0.3-0.8 (completion)"


def main(model: str, data: str) -> None:
    det = KeypointDetector(resolve_model(model), threads=1)
    res = evaluate(det, load_coco_keypoints(data), keep_maps=True, progress=False)
    stride = det.info.stride
    rows: Counter = Counter()
    for hm, pafs, lb, gt in res.cache:
        peaks = peaks_in_image(det.assembler, hm, lb, stride)
        quads = det.assembler(hm, pafs)
        detections = [(lb.to_original(grid_to_input(q.corners, stride)), q.n_present)
                      for q in quads]
        for quad in gt.quads:
            band = band_of(quad_size_px(quad), SIZE_BANDS) or "?"
            found = any(quad_iou(c, quad, gt.image_size) > 0.8 for c, _ in detections)
            n_peaks = sum(bool(len(p)) and float(np.min(np.hypot(*(p - quad[k]).T))) < TOL_PX
                          for k, p in enumerate(peaks))
            if found:
                kind = "found"
            elif n_peaks >= 3:
                kind = f">=3 peaks, {miss_kind(quad, detections, gt.image_size)}"
            else:
                kind = f"{n_peaks} corner peaks within {TOL_PX:g} px"
            rows[(band, kind)] += 1
    total = sum(rows.values())
    print(f"{total} UGVs")
    for (band, kind), n in sorted(rows.items()):
        print(f"{band:>6}  {kind:<62} {n:4d}  ({100 * n / total:4.1f} %)")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
