"""Probe: does a global image change make renders look real to the authors' model?

Scores ``star-authors`` on a rendered COCO set after one image-level change per variant
(gamma, unsharp mask, saturation, contrast, JPEG); not part of the library::

    python tools/probes/judge_post.py COCO_JSON none gamma0.7 gamma1.3 sharpen sat1.5 \
        contrast1.3 contrast0.8 jpeg40
"""

from __future__ import annotations

import sys

import cv2
import numpy as np

from recovery.coco import load_coco_keypoints
from recovery.keypoints.detector import KeypointDetector
from recovery.keypoints.model import resolve_model
from recovery.offline.keypoint_eval.breakdown import breakdown
from recovery.offline.keypoint_eval.evaluation import evaluate


def gamma(g: float):
    return lambda im: np.clip(255 * (im / 255.0) ** g, 0, 255).astype(np.uint8)


def sharpen(amount: float):
    return lambda im: cv2.addWeighted(im, 1 + amount, cv2.GaussianBlur(im, (0, 0), 1.5),
                                      -amount, 0)


def saturation(s: float):
    def change(im):
        hsv = cv2.cvtColor(im, cv2.COLOR_BGR2HSV).astype(np.float32)
        hsv[..., 1] = np.clip(hsv[..., 1] * s, 0, 255)
        return cv2.cvtColor(hsv.astype(np.uint8), cv2.COLOR_HSV2BGR)
    return change


def contrast(c: float):
    return lambda im: np.clip((im.astype(np.float32) - 128) * c + 128, 0, 255).astype(np.uint8)


def jpeg(q: int):
    return lambda im: cv2.imdecode(cv2.imencode(".jpg", im, [cv2.IMWRITE_JPEG_QUALITY, q])[1],
                                   cv2.IMREAD_COLOR)


VARIANTS = {"none": lambda im: im, "gamma0.7": gamma(0.7), "gamma1.3": gamma(1.3),
            "sharpen": sharpen(1.0), "sat1.5": saturation(1.5), "contrast1.3": contrast(1.3),
            "contrast0.8": contrast(0.8), "jpeg40": jpeg(40)}


class Changed:
    """A detector that changes each image before ``detector`` sees it."""

    def __init__(self, detector: KeypointDetector, change) -> None:
        self.detector, self.change = detector, change

    def detect(self, image, **kw):
        return self.detector.detect(self.change(image), **kw)

    def __getattr__(self, name):
        return getattr(self.detector, name)


def main(data: str, names: list[str]) -> None:
    det = KeypointDetector(resolve_model("star-authors"), threads=1)
    ds = load_coco_keypoints(data)
    for name in names:
        r = evaluate(Changed(det, VARIANTS[name]), ds, progress=False)
        b = breakdown(r.records)
        print(f"{name}: R {100 * (r.metrics.recall or 0):.1f} P "
              f"{100 * (r.metrics.precision or 0):.1f}, peaks {b['peak_check']['within_tol']}/"
              f"{b['peak_check']['corners']}", flush=True)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2:] or list(VARIANTS))
