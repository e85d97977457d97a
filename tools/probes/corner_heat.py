"""Probe: what the network's heatmaps hold at each labelled corner of the named frames of a set
(full-frame pass, no zoom); not part of the library::

    python tools/probes/corner_heat.py MODEL COCO_JSON NAME [NAME ...]

NAME is a part of an image's file name (``000037``). Per UGV: its corners on the output grid
(cells), and per corner the largest value of each of the 5 channels (k1..k4, background) within
2 cells of it; then the peaks the assembler finds per channel. A near UGV whose every corner
reads ~0 in every channel is one the network does not see at that scale (MODELS.md, "Zoom out").
"""

from __future__ import annotations

import sys

import cv2
import numpy as np

from recovery.coco import load_coco_keypoints
from recovery.keypoints.detector import KeypointDetector
from recovery.keypoints.model import resolve_model
from recovery.keypoints.preprocess import letterbox_geometry
from recovery.offline.keypoint_eval.breakdown import quad_size_px

WINDOW = 2  # cells either side of a corner


def main(model: str, data: str, names: list[str]) -> None:
    det = KeypointDetector(resolve_model(model), threads=1)
    stride = det.info.stride
    for image in load_coco_keypoints(data).images:
        if not any(n in image.path.name for n in names):
            continue
        frame = cv2.imread(str(image.path))
        res = det.detect(frame, return_maps=True)
        hm = res.heatmaps
        lb = letterbox_geometry(frame.shape[1], frame.shape[0], *det.input_size)
        print(f"{image.path.name}: {len(res.ugvs)} detections")
        for ugv in image.ugvs:
            # a render's true corners (also those outside the image); else the labelled ones
            quad = ugv.true_corners if ugv.true_corners is not None else np.where(
                (ugv.visibility > 0)[:, None], ugv.keypoints, np.nan)
            cells = (lb.to_input(quad) + 0.5) / stride - 0.5
            print(f"  UGV of {quad_size_px(quad):.0f} px, corners (cells) "
                  f"{np.round(cells, 1).tolist()}")
            for c, (x, y) in enumerate(cells):
                if not (np.isfinite(x) and np.isfinite(y)):
                    print(f"    k{c + 1}: not labelled")
                    continue
                x, y = int(round(x)), int(round(y))
                if not (0 <= x < hm.shape[2] and 0 <= y < hm.shape[1]):
                    print(f"    k{c + 1}: outside the grid")
                    continue
                win = hm[:, max(y - WINDOW, 0):y + WINDOW + 1, max(x - WINDOW, 0):x + WINDOW + 1]
                best = win.reshape(len(hm), -1).max(axis=1)
                print(f"    k{c + 1}: " + "  ".join(f"k{i + 1} {v:.2f}" for i, v in
                                                    enumerate(best[:4]))
                      + f"  bg {best[4]:.2f}")
        peaks = det.assembler.find_peaks(hm.astype(np.float64))
        for c, p in enumerate(peaks):
            print(f"  peaks k{c + 1}: {np.round(p[:5], 1).tolist()}")


if __name__ == "__main__":
    if len(sys.argv) < 4:
        sys.exit(__doc__)
    main(sys.argv[1], sys.argv[2], sys.argv[3:])
