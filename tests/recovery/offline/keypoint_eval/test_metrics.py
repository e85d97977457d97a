"""The paper's metrics on hand-computed cases, and OKS AP via pycocotools."""

from __future__ import annotations

import numpy as np
import pytest

from recovery.offline.keypoint_eval.metrics import (
    MetricsAccumulator,
    coco_keypoint_ap,
    detection_to_coco,
    match_image,
    polygon_mask,
    quad_iou,
)

SIZE = (640, 360)


def square(x0, y0, side):
    return np.array([[x0, y0], [x0, y0 + side], [x0 + side, y0 + side], [x0 + side, y0]], float)


def test_polygon_mask_counts_pixel_centres():
    mask, x0, y0 = polygon_mask(square(10, 10, 20), *SIZE)
    assert mask.sum() == 400 and (x0, y0) == (10, 10)
    # Half-integer square [9.5, 29.5]: again exactly the 20 x 20 centres 10..29.
    assert polygon_mask(square(9.5, 9.5, 20), *SIZE)[0].sum() == 400
    assert polygon_mask(np.array([[0, 0], [5, 5]]), *SIZE)[0].size == 0


def test_quad_iou_hand_computed():
    a = square(10, 10, 20)
    assert quad_iou(a, a, SIZE) == 1.0
    assert quad_iou(a, square(20, 10, 20), SIZE) == pytest.approx(200 / 600)  # 1/3
    assert quad_iou(a, square(15, 15, 10), SIZE) == pytest.approx(100 / 400)  # contained
    assert quad_iou(a, square(100, 100, 20), SIZE) == 0.0
    # A diamond inscribed in a 40 x 40 square: IoU = area ratio 1/2 (pixel level, within 2 %).
    d = np.array([[120, 100], [100, 120], [120, 140], [140, 120]], float)
    assert quad_iou(d, square(100, 100, 40), SIZE) == pytest.approx(0.5, rel=0.02)
    # Vertex order and direction do not matter.
    assert quad_iou(a[::-1], np.roll(a, 1, axis=0), SIZE) == 1.0


def test_quad_iou_clipped_to_image_and_partial():
    a = square(-20, -20, 40)  # only [0, 20) x [0, 20) is inside the image
    assert quad_iou(a, square(0, 0, 20), SIZE) == 1.0
    two = np.array([[10, 10], [10, 30], [np.nan, np.nan], [np.nan, np.nan]])
    assert quad_iou(two, square(10, 10, 20), SIZE) == 0.0  # no region from 2 corners


def test_match_best_is_tp_rest_fp():
    gt = [square(10, 10, 100)]
    good = square(11, 10, 100)   # IoU ~0.98
    ok = square(15, 10, 100)     # IoU ~0.9
    m = match_image([ok, good], gt, SIZE)
    assert [t[:2] for t in m.tp] == [(1, 0)] and m.fp == (0,) and m.fn == ()


def test_match_threshold_fp_and_fn():
    gt = [square(10, 10, 100), square(300, 100, 50)]
    poor = square(30, 10, 100)  # IoU 80 / 120 = 0.667 < 0.8
    m = match_image([poor], gt, SIZE)
    assert m.tp == () and m.fp == (0,) and m.fn == (0, 1)
    exact80 = square(10, 10, 100) + np.array([[0, 0], [0, 0], [20, 0], [20, 0]])  # 10000/12000
    assert quad_iou(exact80, gt[0], SIZE) == pytest.approx(10000 / 12000)
    m = match_image([square(10, 10, 100), square(300, 100, 50)][::-1], gt, SIZE)
    assert sorted(t[:2] for t in m.tp) == [(0, 1), (1, 0)]


def test_accumulator_precision_recall_iou_dist():
    acc = MetricsAccumulator()
    g1 = square(100, 100, 100)
    valid = np.ones(4, bool)
    # Image 1: one UGV detected with every corner 5 px off (3, 4), plus a false detection.
    p1 = g1 + np.array([3.0, 4.0])
    acc.add([p1, square(400, 200, 50)], [g1], [g1], [valid], SIZE)
    # Image 2: one UGV, detected with per-corner errors 0, 2, 4, 6 px along x; k3 not annotated.
    g2 = square(300, 50, 120)
    p2 = g2 + np.array([[0, 0], [2, 0], [4, 0], [6, 0]], float)
    acc.add([p2], [g2], [g2], [np.array([True, True, False, True])], SIZE)
    # Image 3: a UGV that is missed; image 4: a negative image with nothing.
    acc.add([], [square(20, 20, 60)], [square(20, 20, 60)], [valid], SIZE)
    acc.add([], [], [], [], SIZE)
    r = acc.result()
    assert (r.n_images, r.n_gt, r.tp, r.fp, r.fn) == (4, 3, 2, 1, 1)
    assert r.precision == pytest.approx(2 / 3) and r.recall == pytest.approx(2 / 3)
    assert r.iou == pytest.approx(np.mean([quad_iou(p1, g1, SIZE), quad_iou(p2, g2, SIZE)]))
    # Per type: k1 (5, 0) -> 2.5; k2 (5, 2) -> 3.5; k3 (5) -> 5; k4 (5, 6) -> 5.5; mean 4.125.
    assert r.dist_per_corner == pytest.approx((2.5, 3.5, 5.0, 5.5))
    assert r.dist_px == pytest.approx(4.125)
    d = r.as_dict()
    assert d["tp"] == 2 and d["dist_px"] == pytest.approx(4.125)


def test_accumulator_empty_is_nan():
    r = MetricsAccumulator().result()
    assert np.isnan(r.precision) and np.isnan(r.recall) and np.isnan(r.dist_px)
    assert r.as_dict()["precision"] is None


def _coco_gt(quads):
    images, anns = [], []
    for i, q in enumerate(quads):
        images.append({"id": i + 1, "file_name": f"{i:06d}.png", "width": 640, "height": 360})
        kps = [v for x, y in q for v in (float(x), float(y), 2)]
        x0, y0 = q.min(0)
        x1, y1 = q.max(0)
        anns.append({"id": i + 1, "image_id": i + 1, "category_id": 1, "keypoints": kps,
                     "num_keypoints": 4, "bbox": [x0, y0, x1 - x0, y1 - y0],
                     "area": float((x1 - x0) * (y1 - y0)), "iscrowd": 0})
    return {"images": images, "annotations": anns,
            "categories": [{"id": 1, "name": "ugv", "keypoints": ["k1", "k2", "k3", "k4"],
                            "skeleton": [[1, 2], [2, 3], [3, 4], [4, 1]]}]}


def test_oks_ap_perfect_and_bad():
    pytest.importorskip("pycocotools")
    quads = [square(100, 100, 80), square(300, 150, 60)]
    gt = _coco_gt(quads)
    perfect = [detection_to_coco(i + 1, q, np.ones(4, bool), 0.9) for i, q in enumerate(quads)]
    assert coco_keypoint_ap(gt, perfect)["AP"] == pytest.approx(1.0)
    far = [detection_to_coco(i + 1, q + 40, np.ones(4, bool), 0.9) for i, q in enumerate(quads)]
    assert coco_keypoint_ap(gt, far)["AP"] == pytest.approx(0.0)
    assert coco_keypoint_ap(gt, [])["AP"] == 0.0
