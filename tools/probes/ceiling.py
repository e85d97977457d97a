"""Probe: what corner precision the paper's IoU > 0.8 match asks of a labelled set, with no
model: the recall ceiling (``recovery.offline.keypoint_eval.breakdown.iou_ceiling``, the one
``eval`` prints at the set's own Dist) at several mean corner errors, overall and per size
band; not part of the library::

    python tools/probes/ceiling.py COCO_JSON [--dist 0.5 1 1.5 2 3]

A detector that found every UGV with isotropic corner errors of that mean length (px) would
reach at most these recalls; a recall bar above a row's value needs corners at least that
precise.
"""

from __future__ import annotations

import argparse
from types import SimpleNamespace

from recovery.coco import load_coco_keypoints
from recovery.offline.keypoint_eval.breakdown import iou_ceiling
from recovery.offline.keypoint_eval.evaluation import ground_truth


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("data")
    p.add_argument("--dist", type=float, nargs="+", default=[0.5, 1.0, 1.5, 2.0, 3.0])
    a = p.parse_args(argv)
    records = []
    for image in load_coco_keypoints(a.data, check_images=False).images:
        gt = ground_truth(image)
        records.append(SimpleNamespace(gt_quads=gt.quads, image_size=gt.image_size))
    for dist in a.dist:
        recall = iou_ceiling(records, dist)["recall"]
        print(f"{dist:4.2f} px: " + ", ".join(f"{k} {100 * v:5.1f} %" for k, v in recall.items()))


if __name__ == "__main__":
    main()
