"""Probe: a COCO set's frames shrunk by SCALE and tiled to fill the frame again, with the labels
moved along (every tile's whole UGVs kept), so that a detector or the realism judge can be asked
how it fares on the same UGVs made smaller without padding a border in; not part of the
library::

    python tools/probes/tile_scale.py COCO_JSON SCALE OUT_DIR

Writes OUT_DIR/<scale>_<name>.png (the frames resized to 640 x 360 first) and
OUT_DIR/labels.json; then e.g. ``ugv-recovery eval --data OUT_DIR/labels.json --model
star-authors --threads 1`` or ``python tools/probes/judge_heat.py star-authors
OUT_DIR/labels.json 20`` (MODELS.md, "Session 20").
"""

from __future__ import annotations

import copy
import json
import math
import sys
from pathlib import Path

import cv2
import numpy as np

WIDTH, HEIGHT = 640, 360


def tile(image: np.ndarray, scale: float) -> tuple[np.ndarray, list[tuple[int, int]]]:
    """``image`` (HEIGHT, WIDTH, 3) shrunk by ``scale`` (0, 1] and repeated to HEIGHT x WIDTH;
    returns the frame and each tile's top-left corner (px)."""
    if scale == 1.0:
        return image, [(0, 0)]
    small = cv2.resize(image, (int(WIDTH * scale), int(HEIGHT * scale)),
                       interpolation=cv2.INTER_AREA)
    reps = math.ceil(1.0 / scale)
    frame = np.tile(small, (reps, reps, 1))[:HEIGHT, :WIDTH]
    h, w = small.shape[:2]
    return frame, [(i * w, j * h) for i in range(reps) for j in range(reps)]


def main(coco_json: str, scale: float, out_dir: str) -> None:
    if not 0.0 < scale <= 1.0:
        raise SystemExit(f"SCALE must lie in (0, 1], got {scale}")
    src = Path(coco_json)
    data = json.loads(src.read_text(encoding="utf-8"))
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    result = {**copy.deepcopy(data), "images": [], "annotations": []}
    for im in data["images"]:
        image = cv2.imread(str(src.parent / im["file_name"]))
        if image is None:
            raise SystemExit(f"{src.parent / im['file_name']}: cannot read the image")
        image = cv2.resize(image, (WIDTH, HEIGHT), interpolation=cv2.INTER_AREA)
        frame, offsets = tile(image, scale)
        name = f"{scale:g}_{Path(im['file_name']).stem}.png"
        cv2.imwrite(str(out / name), frame)
        image_id = len(result["images"]) + 1
        result["images"].append({**im, "id": image_id, "file_name": name,
                                 "width": WIDTH, "height": HEIGHT})
        fx, fy = WIDTH / im["width"] * scale, HEIGHT / im["height"] * scale
        for ann in (a for a in data["annotations"] if a["image_id"] == im["id"]):
            k = np.asarray(ann["keypoints"], dtype=float).reshape(-1, 3)
            for ox, oy in offsets:
                moved = k.copy()
                moved[:, 0], moved[:, 1] = k[:, 0] * fx + ox, k[:, 1] * fy + oy
                if moved[:, 0].max() >= WIDTH or moved[:, 1].max() >= HEIGHT:
                    continue                       # cut by the frame's edge: left out
                (x0, y0), (x1, y1) = moved[:, :2].min(axis=0), moved[:, :2].max(axis=0)
                result["annotations"].append({
                    **ann, "id": len(result["annotations"]) + 1, "image_id": image_id,
                    "keypoints": moved.ravel().tolist(), "bbox": [x0, y0, x1 - x0, y1 - y0],
                    "area": float((x1 - x0) * (y1 - y0))})
    (out / "labels.json").write_text(json.dumps(result), encoding="utf-8")
    print(f"{out / 'labels.json'}: {len(result['images'])} frames, "
          f"{len(result['annotations'])} UGVs at x{scale:g}")


if __name__ == "__main__":
    if len(sys.argv) != 4:
        raise SystemExit(__doc__)
    main(sys.argv[1], float(sys.argv[2]), sys.argv[3])
