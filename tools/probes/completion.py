"""Probe: how far the assembly's inferred fourth corner lies from the labelled one, for the
parallelogram rule and for the PAF search (``QuadAssembler.infer_corner``); not part of the
library::

    python tools/probes/completion.py MODEL COCO_JSON [--limit N]

Leave one corner out: for every UGV of at least 20 px (sqrt of the quad's area) with all 4
corners labelled, each corner in turn is inferred from the other three labelled corners on the
model's full-frame maps (one pass, no zoom), as the assembler completes a 3-corner quad. Prints
the error in original-image pixels (median, mean, p90, share within 8 px) per rule. The
missing corner's own heatmap still holds its peak here, which a corner the network misses does
not: the search's figures are a bound, the parallelogram's are not.
"""

from __future__ import annotations

import argparse

import cv2
import numpy as np

from recovery.coco import load_coco_keypoints
from recovery.keypoints.detector import KeypointDetector
from recovery.keypoints.model import resolve_model
from recovery.keypoints.preprocess import letterbox_geometry
from recovery.offline.keypoint_eval.breakdown import quad_size_px


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("model")
    ap.add_argument("data")
    ap.add_argument("--limit", type=int, default=None, help="first N images only")
    args = ap.parse_args()
    det = KeypointDetector(resolve_model(args.model), threads=1)
    stride = det.info.stride
    errors: dict[str, list[float]] = {"parallelogram": [], "PAF search": []}
    for image in load_coco_keypoints(args.data).images[:args.limit]:
        frame = cv2.imread(str(image.path))
        res = det.detect(frame, return_maps=True)
        heat, pafs = res.heatmaps.astype(np.float64), res.pafs.astype(np.float64)
        lb = letterbox_geometry(frame.shape[1], frame.shape[0], *det.input_size)
        px_per_cell = stride / lb.sx
        for ugv in image.ugvs:
            if not np.all(ugv.visibility > 0) or quad_size_px(ugv.keypoints) < 20:
                continue
            cells = (lb.to_input(ugv.keypoints) + 0.5) / stride - 0.5
            for m in range(4):
                guess = cells[(m - 1) % 4] + cells[(m + 1) % 4] - cells[(m + 2) % 4]
                found = det.assembler.infer_corner(heat, pafs, cells, m)
                errors["parallelogram"].append(np.hypot(*(guess - cells[m])) * px_per_cell)
                errors["PAF search"].append(np.hypot(*(found - cells[m])) * px_per_cell)
    n = len(errors["parallelogram"])
    print(f"{args.model} on {args.data}: {n} corners left out "
          f"(UGVs >= 20 px, all 4 corners labelled)")
    for rule, e in errors.items():
        e = np.asarray(e)
        if n:
            print(f"  {rule}: median {np.median(e):.2f} px, mean {e.mean():.2f}, "
                  f"p90 {np.percentile(e, 90):.2f}, within 8 px {100 * np.mean(e <= 8):.1f} %")


if __name__ == "__main__":
    main()
