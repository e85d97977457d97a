"""Probe: what of a real UGV the realism judge looks at. Occlusion sensitivity of the authors'
model (``star-authors``) on labelled frames: a grey square (PATCH px, the image's mean colour)
slides over each UGV's surroundings on a STEP px grid, and the judge's corner score (each
labelled corner's own heatmap channel, its largest value within one output cell, averaged over
the four: ``judge_heat.py``'s score) is read with the patch in place. Each patch position is
put in a region by where its centre lies: the top plate's inside, its edge band (within PATCH/2
of the quad's outline: the tape), below the plate (the hull and tracks: the band under the
quad, down to half the UGV's size), or around it (the rest, the ground and the shadow). Prints
the score drop per region (mean and largest), and writes an overlay per frame (red where a
patch costs most, drops of HEAT_FULL and more full red; the UGV's
surroundings cut out, 3x) to OUT_DIR; not part of the library::

    python tools/probes/judge_occlusion.py COCO_JSON OUT_DIR [MODEL] [PATCH] [STEP]

A region whose patches cost the judge most is what our renders must draw like the real UGV.
"""

from __future__ import annotations

import sys
from pathlib import Path

import cv2
import numpy as np
from judge_heat import corner_peaks  # tools/probes, beside this script

from recovery.coco import load_coco_keypoints
from recovery.keypoints.detector import KeypointDetector
from recovery.keypoints.model import resolve_model
from recovery.offline.keypoint_eval.breakdown import quad_size_px

REGIONS = ("plate", "edge", "below", "around")
#: a mean score drop drawn full red in the overlays (the same scale for every frame)
HEAT_FULL = 0.08


def corner_score(det: KeypointDetector, image: np.ndarray, corners: np.ndarray) -> float:
    """The judge's corner score: :func:`judge_heat.corner_peaks` averaged over the 4 corners."""
    return float(np.mean(corner_peaks(det, image, corners)))


def region_of(x: float, y: float, quad: np.ndarray, patch: int, size: float,
              outline: tuple[np.ndarray, np.ndarray]) -> str:
    """Which part of the UGV's surroundings a patch centred at (x, y) px covers (``outline``:
    :func:`lower_outline` of ``quad``)."""
    d = cv2.pointPolygonTest(quad.astype(np.float32).reshape(-1, 1, 2), (float(x), float(y)),
                             True)
    if abs(d) <= patch / 2:
        return "edge"
    if d > 0:
        return "plate"
    # below the plate: under its outline (image y grows down), at most half the UGV's size
    xs = quad[:, 0]
    if xs.min() <= x <= xs.max():
        low = np.interp(x, *outline)
        if low < y <= low + 0.5 * size:
            return "below"
    return "around"


def lower_outline(quad: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The quad's largest y at each x (its lower edge on the screen), as interpolation knots."""
    xs = np.linspace(quad[:, 0].min(), quad[:, 0].max(), 64)
    poly = quad.astype(np.float32).reshape(-1, 1, 2)
    lows = []
    for x in xs:
        ys = np.linspace(quad[:, 1].min(), quad[:, 1].max(), 256)
        inside = [y for y in ys if cv2.pointPolygonTest(poly, (float(x), float(y)), False) >= 0]
        lows.append(max(inside) if inside else quad[:, 1].max())
    return xs, np.asarray(lows)


def main(data: str, out_dir: str, model: str = "star-authors", patch: int = 24,
         step: int = 12) -> None:
    det = KeypointDetector(resolve_model(model), threads=1)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    drops: dict[str, list[float]] = {r: [] for r in REGIONS}
    for im in load_coco_keypoints(data).images:
        for k, u in enumerate(im.ugvs):
            quad = np.asarray(u.keypoints, float)
            if not np.all(np.asarray(u.visibility) > 0):
                continue
            image = cv2.imread(str(im.path), cv2.IMREAD_COLOR)
            if image is None:
                raise SystemExit(f"{im.path}: not a readable image")
            h, w = image.shape[:2]
            size = quad_size_px(quad)
            outline = lower_outline(quad)
            base = corner_score(det, image, quad)
            fill = image.reshape(-1, 3).mean(axis=0)
            lo = np.maximum(quad.min(axis=0) - 0.6 * size, 0).astype(int)
            hi = np.minimum(quad.max(axis=0) + 0.6 * size, [w - 1, h - 1]).astype(int)
            heat = np.zeros((h, w), np.float32)
            count = np.zeros((h, w), np.float32)
            for y in range(lo[1], hi[1] + 1, step):
                for x in range(lo[0], hi[0] + 1, step):
                    masked = image.copy()
                    y0, y1 = max(y - patch // 2, 0), min(y + patch // 2, h)
                    x0, x1 = max(x - patch // 2, 0), min(x + patch // 2, w)
                    masked[y0:y1, x0:x1] = fill
                    drop = base - corner_score(det, masked, quad)
                    drops[region_of(x, y, quad, patch, size, outline)].append(drop)
                    heat[y0:y1, x0:x1] += drop
                    count[y0:y1, x0:x1] += 1
            mean_heat = np.where(count > 0, heat / np.maximum(count, 1), 0.0)
            red = np.clip(mean_heat / HEAT_FULL, 0, 1)[..., None]
            overlay = (image * (1 - 0.7 * red) + np.array([0, 0, 255]) * 0.7 * red)
            overlay = overlay.astype(np.uint8)
            cv2.polylines(overlay, [np.rint(quad).astype(np.int32)], True, (0, 255, 0), 1)
            overlay = overlay[lo[1]:hi[1] + 1, lo[0]:hi[0] + 1]
            overlay = cv2.resize(overlay, None, fx=3, fy=3, interpolation=cv2.INTER_NEAREST)
            name = f"{Path(im.path).stem}_{k}.png"
            cv2.imwrite(str(out / name), overlay)
            print(f"{Path(im.path).name} UGV {k}: {size:.0f} px, judge score {base:.3f}, "
                  f"largest drop {mean_heat.max():.3f} -> {out / name}")
    print(f"score drop by region ({model}, patch {patch} px, step {step} px):")
    for r in REGIONS:
        v = np.asarray(drops[r])
        if len(v):
            print(f"  {r:7s} {len(v):4d} patches: mean {v.mean():+.3f}, "
                  f"largest {v.max():+.3f}, share costing > 0.05: {np.mean(v > 0.05):.2f}")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], *sys.argv[3:4], *(int(a) for a in sys.argv[4:6]))
