"""Fixtures for the kpnet tests: a tiny COCO keypoint set of drawn quadrilaterals."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest


def write_tiny_coco(folder: Path, n: int = 6, seed: int = 0, size=(360, 640)) -> Path:
    """Images with one filled, colour-coded quad each (k1 corner marked), COCO JSON beside them."""
    rng = np.random.default_rng(seed)
    h, w = size
    (folder / "images" / "train").mkdir(parents=True, exist_ok=True)
    images, anns = [], []
    for i in range(n):
        img = np.full((h, w, 3), 60, np.uint8)
        cx, cy = rng.uniform(150, w - 150), rng.uniform(100, h - 100)
        a, b, th = rng.uniform(40, 70), rng.uniform(25, 45), rng.uniform(-0.5, 0.5)
        base = np.array([[-a, -b], [-a, b], [a, b], [a, -b]])
        rot = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
        pts = base @ rot.T + [cx, cy]
        cv2.fillPoly(img, [np.round(pts).astype(np.int32)], (200, 180, 160))
        cv2.circle(img, tuple(int(v) for v in pts[0]), 6, (0, 0, 255), -1)
        name = f"images/train/{i:06d}.png"
        cv2.imwrite(str(folder / name), img)
        images.append({"id": i + 1, "file_name": name, "width": w, "height": h})
        kp = []
        for x, y in pts:
            kp += [float(x), float(y), 2]
        x0, y0 = pts.min(0)
        x1, y1 = pts.max(0)
        anns.append({"id": i + 1, "image_id": i + 1, "category_id": 1, "keypoints": kp,
                     "num_keypoints": 4, "bbox": [float(x0), float(y0), float(x1 - x0),
                                                  float(y1 - y0)],
                     "area": float((x1 - x0) * (y1 - y0)), "iscrowd": 0})
    coco = {"images": images, "annotations": anns,
            "categories": [{"id": 1, "name": "ugv", "supercategory": "vehicle",
                            "keypoints": ["k1", "k2", "k3", "k4"],
                            "skeleton": [[1, 2], [2, 3], [3, 4], [4, 1]]}]}
    path = folder / "train.json"
    path.write_text(json.dumps(coco))
    return path


@pytest.fixture(scope="session")
def tiny_coco(tmp_path_factory) -> Path:
    return write_tiny_coco(tmp_path_factory.mktemp("coco"))
