"""Probe: do a model's corners lie systematically inside or outside the labels? Not part of the
library::

    python tools/probes/corner_bias.py MODEL COCO_JSON [ZOOM_FACTOR]

The detector as the default configuration runs it (its second looks; ``ZOOM_FACTOR`` replaces
the two-pass zoom's factor, as a candidate's ``--zoom`` does). For every labelled UGV of at least
``MIN_PX`` (sqrt of the quad's area, px) with all 4 corners labelled and a 4-corner detection
whose mean corner error is under ``MATCH_SHARE`` of its size, per corner k1..k4: the mean
error's length (px) and its component along the direction from the quad's centre to the
labelled corner (outward positive), as a share of the quad's size. A network that reads a
UGV's outline where its labels put it has outward components near 0 (MODELS.md, "Session 21").
"""

from __future__ import annotations

import sys

import cv2
import numpy as np

from recovery.coco import load_coco_keypoints
from recovery.config import load_config
from recovery.keypoints.detector import KeypointDetector
from recovery.keypoints.model import resolve_model
from recovery.offline.keypoint_eval.breakdown import quad_size_px

MIN_PX = 45.0        # smallest UGV looked at (sqrt of the quad's area, px)
MATCH_SHARE = 0.25   # a detection matches when its mean corner error is under this share of size


def outward_share(found: np.ndarray, label: np.ndarray) -> np.ndarray:
    """(4,) each corner's error along the outward direction from the labelled quad's centre,
    as a share of the quad's size; ``found`` and ``label`` (4, 2) in px."""
    centre = label.mean(axis=0)
    out = (label - centre) / np.linalg.norm(label - centre, axis=1, keepdims=True)
    return ((found - label) * out).sum(axis=1) / quad_size_px(label)


def main(model: str, data: str, zoom_factor: float | None = None) -> None:
    overrides = {"model_path": str(resolve_model(model)), "threads": 1}
    if zoom_factor is not None:
        overrides["zoom_factor"] = zoom_factor
    det = KeypointDetector.from_config(load_config().detector, **overrides)
    lengths, outward = [], []
    for image in load_coco_keypoints(data).images:
        ugvs = [u for u in image.ugvs if (u.visibility > 0).all()
                and quad_size_px(u.keypoints) >= MIN_PX]
        if not ugvs:
            continue
        found = [d.corners for d in det.detect(cv2.imread(str(image.path))).ugvs
                 if d.n_present == 4]
        for ugv in ugvs:
            label = np.asarray(ugv.keypoints, dtype=float)
            errors = [np.linalg.norm(f - label, axis=1) for f in found]
            if not errors:
                continue
            best = int(np.argmin([e.mean() for e in errors]))
            if errors[best].mean() >= MATCH_SHARE * quad_size_px(label):
                continue
            lengths.append(errors[best])
            outward.append(outward_share(found[best], label))
    if not lengths:
        sys.exit(f"{model}: no UGV of at least {MIN_PX:g} px found in {data}")
    mean_len, mean_out = np.mean(lengths, axis=0), np.mean(outward, axis=0)
    print(f"{model} on {data}: {len(lengths)} UGVs of at least {MIN_PX:g} px found")
    for c in range(4):
        print(f"  k{c + 1}: mean error {mean_len[c]:.2f} px, outward {100 * mean_out[c]:+.1f} % "
              "of the quad's size")


if __name__ == "__main__":
    if len(sys.argv) not in (3, 4):
        sys.exit(__doc__)
    main(sys.argv[1], sys.argv[2], float(sys.argv[3]) if len(sys.argv) == 4 else None)
