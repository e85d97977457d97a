"""The plate swap: which part of an image a detector fails on, the UGV's top plate or the rest.

Each UGV's top plate (the quad k1..k4) of a *donor* image is pasted over the top plate of each
UGV of the evaluated set through the homography of the four corners (k1 onto k1, ...), so the
result shows the donor's plate in the evaluated image's context (hull, tracks, shadow, ground,
light). The detector runs on every pair; the same two checks as the real-frame bar
(:mod:`recovery.offline.keypoint_eval.breakdown`) say how it fares:

- found: the best-overlapping detection has all four corners within 8 px of the label;
- peaks: the share of corners whose heatmap channel peaks within 8 px (before grouping).

Run both ways between real frames and renders: a detector that finds the real context with a
rendered plate but not with the real one has learned the renderer's plate, not the UGV's
geometry. Only images with exactly one UGV and all four corners visible take part.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from recovery.kpnet.augment import paste_plate as paste_plate_pixels
from recovery.offline.keypoint_eval.breakdown import ImageRecord, corner_check, peak_check
from recovery.offline.keypoint_eval.evaluation import heatmap_argmax
from recovery.offline.keypoint_eval.metrics import MetricsAccumulator


class PlateSwapError(ValueError):
    """A set with no image that can take part (one UGV, all four corners visible)."""


@dataclass(frozen=True)
class PlateImage:
    """A BGR image and its one UGV's corners k1..k4 (4, 2), original pixels."""

    image: np.ndarray
    corners: np.ndarray


def single_ugv_images(dataset, limit: int | None = None) -> list[PlateImage]:
    """The images of a ``CocoKeypointDataset`` with exactly one UGV whose four corners are all
    visible (v = 2: in the image and not covered, so no paste hides an occluder), read from
    disk (at most ``limit``)."""
    out: list[PlateImage] = []
    for im in dataset.images:
        if limit is not None and len(out) >= limit:
            break
        if len(im.ugvs) != 1 or not np.all(np.asarray(im.ugvs[0].visibility) == 2):
            continue
        image = cv2.imread(str(im.path), cv2.IMREAD_COLOR)
        if image is None:
            raise FileNotFoundError(f"cannot read image {im.path} (image id {im.image_id})")
        out.append(PlateImage(image, np.asarray(im.ugvs[0].keypoints, float)))
    return out


def paste_plate(target: PlateImage, donor: PlateImage) -> np.ndarray:
    """``target``'s image with ``donor``'s top plate warped onto its quad (k1 onto k1, ...)."""
    return paste_plate_pixels(target.image, target.corners, donor.image, donor.corners)


def _record(detector, image: np.ndarray, corners: np.ndarray) -> ImageRecord:
    res = detector.detect(image, return_maps=True)
    h, w = image.shape[:2]
    preds = [u.corners for u in res.ugvs]
    valid = np.ones(4, bool)
    match = MetricsAccumulator().add(preds, [corners], [corners], [valid], (w, h))
    return ImageRecord(domain=None, pred_corners=preds, gt_quads=[corners],
                       gt_keypoints=[corners], gt_valid=[valid], image_size=(w, h),
                       distances_m=[float("nan")], match=match, azimuths_deg=[float("nan")],
                       peak_px=heatmap_argmax(res, detector, image.shape))


def _summary(records: list[ImageRecord]) -> dict:
    cc, pc = corner_check(records), peak_check(records)
    return {"pairs": len(records), "found": cc["found"], "found_share": cc["share"],
            "peaks": pc["within_tol"], "corners": pc["corners"], "peak_share": pc["share"]}


def plate_swap(detector, targets: list[PlateImage], donors: list[PlateImage]) -> dict:
    """The detector on ``targets`` as they are and with each donor's plate pasted on each
    target: {"as_is": summary, "swapped": summary}, a summary being pairs, found (count and
    share) and peaks (count, corners and share)."""
    if not targets:
        raise PlateSwapError("the evaluated set has no image with one UGV and all four "
                             "corners visible")
    if not donors:
        raise PlateSwapError("the donor set has no image with one UGV and all four corners "
                             "visible")
    as_is = [_record(detector, t.image, t.corners) for t in targets]
    swapped = [_record(detector, paste_plate(t, d), t.corners) for t in targets for d in donors]
    return {"as_is": _summary(as_is), "swapped": _summary(swapped)}


__all__ = ["PlateImage", "PlateSwapError", "paste_plate", "plate_swap", "single_ugv_images"]
