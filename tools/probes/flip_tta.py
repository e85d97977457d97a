"""Probe: horizontal-flip test-time augmentation for UGV-KPNet (not part of the library).

Runs the network on the frame and on its mirror image; the mirror's maps are flipped back with
the port and starboard corners swapped (k1 <-> k4, k2 <-> k3; PAF edges k1->k2 <-> k3->k4,
x kept, y negated) and averaged with the direct ones (``avg``), max-pooled (``max``), or used
alone (``flip``, a check of the mapping). Prints the paper's P / R and the real-frame checks::

    python tools/probes/flip_tta.py MODEL COCO_JSON base avg max flip
"""

from __future__ import annotations

import sys

import numpy as np

from recovery.coco import load_coco_keypoints
from recovery.keypoints.detector import DetectionResult, KeypointDetector
from recovery.keypoints.model import resolve_model
from recovery.keypoints.preprocess import letterbox
from recovery.offline.keypoint_eval.breakdown import breakdown
from recovery.offline.keypoint_eval.evaluation import evaluate

#: heatmap channel of the mirror image that holds each corner of the direct one
MIRROR_CORNERS = [3, 2, 1, 0, 4]
#: PAF edge of the mirror image that holds each edge of the direct one (reversed)
MIRROR_EDGES = [2, 1, 0, 3]


def unmirror(hm: np.ndarray, paf: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Maps (5, h, w), (8, h, w) of the mirrored input, in the direct input's frame."""
    h = hm[MIRROR_CORNERS, :, ::-1]
    p = paf.reshape(4, 2, *paf.shape[1:])[MIRROR_EDGES][:, :, :, ::-1].copy()
    p[:, 1] *= -1
    return h, p.reshape(paf.shape)


class FlipDetector(KeypointDetector):
    """A KeypointDetector whose every pass also runs the mirror image (``mode``: avg/max/flip)."""

    mode = "avg"

    def _run(self, image, box, size, return_maps):
        blob, lb = letterbox(image, size[0], size[1], crop=box)
        hm, paf = self.run_network(blob)
        hf, pf = unmirror(*(m[0] for m in self.run_network(np.ascontiguousarray(
            blob[..., ::-1]))))
        if self.mode == "avg":
            H, P = (hm[0] + hf) / 2, (paf[0] + pf) / 2
        elif self.mode == "max":
            H, P = np.maximum(hm[0], hf), (paf[0] + pf) / 2
        else:
            H, P = hf, pf
        quads = self.assembler(H, P)
        return DetectionResult(
            ugvs=tuple(self._to_original(q, lb) for q in quads),
            image_size=(image.shape[1], image.shape[0]), heatmaps=H if return_maps else None,
            pafs=P if return_maps else None, roi=box,
            timings_ms={"preprocess": 0.0, "network": 0.0, "assembly": 0.0})


def main(model: str, data: str, modes: list[str]) -> None:
    ds = load_coco_keypoints(data)
    for mode in modes:
        if mode == "base":
            det = KeypointDetector(resolve_model(model), threads=1)
        else:
            det = FlipDetector(resolve_model(model), threads=1)
            det.mode = mode
        r = evaluate(det, ds, progress=False)
        b = breakdown(r.records)
        print(f"{mode}: P {100 * (r.metrics.precision or 0):.1f} R "
              f"{100 * (r.metrics.recall or 0):.1f}, 4 corners <= 8 px "
              f"{b['corner_check']['found']}/{b['corner_check']['n_gt']}, false "
              f"{b['corner_check']['false_ugvs']}, peaks {b['peak_check']['within_tol']}/"
              f"{b['peak_check']['corners']}", flush=True)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], sys.argv[3:] or ["base", "avg"])
