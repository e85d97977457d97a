"""Probe: a continuous realism score of a set by a model (the authors' ``star-authors`` as judge):
for every UGV with all four corners labelled and at least MIN_PX big (sqrt of its quad's area),
the largest value of each corner's own heatmap channel within one output cell of the label
(full-frame pass, no second looks), averaged; not part of the library::

    python tools/probes/judge_heat.py MODEL COCO_JSON [MIN_PX]

Recall moves in whole UGVs and needs all four corners grouped; this score moves with every
corner's response, so small changes of the renderer can be compared on a few dozen frames
(MODELS.md, "Session 13": real frames 0.59, renderer 16's paper family 0.30).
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

WINDOW = 1  # output cells either side of a corner


def corner_peaks(det: KeypointDetector, image: np.ndarray, corners: np.ndarray) -> np.ndarray:
    """(4,) the largest value of each labelled corner's own heatmap channel within WINDOW
    output cells of it (full-frame pass, no second looks); ``corners`` (4, 2) image px."""
    h, w = image.shape[:2]
    maps = det.detect(image, return_maps=True).heatmaps
    lb = letterbox_geometry(w, h, *det.input_size)
    cells = np.rint((lb.to_input(corners) + 0.5) / det.info.stride - 0.5).astype(int)
    out = []
    for c, (cx, cy) in enumerate(cells):
        win = maps[c, max(cy - WINDOW, 0):cy + WINDOW + 1, max(cx - WINDOW, 0):cx + WINDOW + 1]
        out.append(float(win.max()) if win.size else 0.0)
    return np.asarray(out)


def main(model: str, data: str, min_px: float = 30.0) -> None:
    det = KeypointDetector(resolve_model(model), threads=1)
    values = []
    for im in load_coco_keypoints(data).images:
        ugvs = [u for u in im.ugvs if np.all(np.asarray(u.visibility) > 0)
                and quad_size_px(np.asarray(u.keypoints, float)) >= min_px]
        if not ugvs:
            continue
        image = cv2.imread(str(im.path), cv2.IMREAD_COLOR)
        values.extend(corner_peaks(det, image, np.asarray(u.keypoints, float)) for u in ugvs)
    if not values:
        raise SystemExit(f"{data}: no fully labelled UGV of at least {min_px:g} px")
    v = np.asarray(values)
    print(f"{data}: {len(v)} UGVs >= {min_px:g} px; own-channel peak at the corners: mean "
          f"{v.mean():.3f}, median {np.median(v):.3f}, share above 0.3 {np.mean(v > 0.3):.2f}")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], *(float(a) for a in sys.argv[3:4]))
