"""Probe: recall per (size band, framing) and what each missed UGV got (no detection, or the
best detection's IoU and corner count), with the shipped configuration's detector (its second
looks: the zoom and the zoom out) running MODEL; not part of the library::

    python tools/probes/misses.py MODEL COCO_JSON
"""

from __future__ import annotations

import sys
from collections import Counter

import numpy as np

from recovery.coco import load_coco_keypoints
from recovery.config import load_config
from recovery.keypoints.detector import KeypointDetector
from recovery.offline.keypoint_eval.breakdown import SIZE_BANDS, band_of, framing, quad_size_px
from recovery.offline.keypoint_eval.evaluation import evaluate
from recovery.offline.keypoint_eval.metrics import quad_iou


def iou_band(iou: float) -> str:
    return "<0.3" if iou < 0.3 else "0.3-0.6" if iou < 0.6 else "0.6-0.8"


def main(model: str, data: str) -> None:
    det = KeypointDetector.from_config(load_config().detector, model_path=model, threads=1)
    res = evaluate(det, load_coco_keypoints(data), progress=False)
    cells: Counter = Counter()
    hits: Counter = Counter()
    misses: Counter = Counter()
    for rec in res.records:
        found = {j for _, j, _ in rec.match.tp}
        for j, quad in enumerate(rec.gt_quads):
            where = framing(quad, rec.image_size)
            cell = (band_of(quad_size_px(quad), SIZE_BANDS) or "?", where)
            cells[cell] += 1
            hits[cell] += j in found
            if j in found:
                continue
            ious = [quad_iou(p, quad, rec.image_size) for p in rec.pred_corners]
            if not ious:
                misses[(where, "no detection")] += 1
                continue
            best = rec.pred_corners[int(np.argmax(ious))]
            corners = int(np.isfinite(best).all(axis=1).sum())
            misses[(where, f"best IoU {iou_band(max(ious))}, {corners} corners")] += 1
    for cell in sorted(cells):
        print(f"{cell[0]:>6} {cell[1]:<14} R {100 * hits[cell] / cells[cell]:5.1f} % "
              f"({hits[cell]}/{cells[cell]})")
    for (where, what), n in misses.most_common():
        print(f"missed, {where}: {what}: {n}")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
