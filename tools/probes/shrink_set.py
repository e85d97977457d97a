"""Probe: a COCO set whose frames are shrunk by FACTOR and pasted at the centre of a grey canvas
of the original size, labels (and ``ugv_gt`` corners) mapped, so the network sees every UGV
FACTOR times smaller at the same input size; MIN_PX keeps only the frames whose every UGV is
larger than that (sqrt of the quad's area, px; FACTOR 1 gives that subset as it is). Not part of
the library::

    python tools/probes/shrink_set.py SRC_JSON OUT_DIR FACTOR [MIN_PX]   # OUT_DIR/test.json
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import cv2
import numpy as np

from recovery.offline.keypoint_eval.breakdown import quad_size_px

GREY = 114


def quad_size(keypoints: list[float]) -> float:
    """sqrt of the area (px^2) of the 4 labelled corners [x1, y1, v1, ...]."""
    return quad_size_px(np.asarray(keypoints, float).reshape(-1, 3)[:, :2])


def shrink(src: Path, out: Path, factor: float, min_px: float = 0.0) -> int:
    doc = json.loads(src.read_text())
    if min_px > 0:
        small = {a["image_id"] for a in doc["annotations"] if quad_size(a["keypoints"]) <= min_px}
        with_ugv = {a["image_id"] for a in doc["annotations"]}
        doc["images"] = [im for im in doc["images"]
                         if im["id"] in with_ugv and im["id"] not in small]
        keep = {im["id"] for im in doc["images"]}
        doc["annotations"] = [a for a in doc["annotations"] if a["image_id"] in keep]
    (out / "images").mkdir(parents=True, exist_ok=True)
    maps = {}
    for im in doc["images"]:
        img = cv2.imread(str(src.parent / im["file_name"]), cv2.IMREAD_COLOR)
        if img is None:
            raise FileNotFoundError(src.parent / im["file_name"])
        h, w = img.shape[:2]
        sw, sh = round(w * factor), round(h * factor)
        ox, oy = (w - sw) // 2, (h - sh) // 2
        canvas = np.full_like(img, GREY)
        canvas[oy:oy + sh, ox:ox + sw] = cv2.resize(img, (sw, sh), interpolation=cv2.INTER_AREA)
        name = "images/" + Path(im["file_name"]).name
        cv2.imwrite(str(out / name), canvas)
        im["file_name"] = name
        fx, fy = sw / w, sh / h
        maps[im["id"]] = (ox, oy, fx, fy)
        for u in im.get("ugv_gt", {}).get("ugvs", []):
            u["corners_px"] = [[x * fx + ox, y * fy + oy] for x, y in u["corners_px"]]
    for a in doc["annotations"]:
        ox, oy, fx, fy = maps[a["image_id"]]
        k = np.array(a["keypoints"], float).reshape(-1, 3)
        k[:, 0], k[:, 1] = k[:, 0] * fx + ox, k[:, 1] * fy + oy
        k[k[:, 2] == 0, :2] = 0
        a["keypoints"] = k.ravel().tolist()
        if "bbox" in a:
            x, y, bw, bh = a["bbox"]
            a["bbox"] = [x * fx + ox, y * fy + oy, bw * fx, bh * fy]
        if "area" in a:
            a["area"] = a["area"] * fx * fy
    (out / "test.json").write_text(json.dumps(doc))
    return len(doc["images"])


if __name__ == "__main__":
    n = shrink(Path(sys.argv[1]), Path(sys.argv[2]), float(sys.argv[3]),
               float(sys.argv[4]) if len(sys.argv) > 4 else 0.0)
    print(f"{n} images -> {Path(sys.argv[2]) / 'test.json'}")
