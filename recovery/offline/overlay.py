"""Overlays in the style of the paper's figures: the 4 edges in 4 colours, the corners, the
reprojected 3-D box of the UGV and its robot axes (X starboard red, Y forward green, Z up blue).

All drawing is on a copy of a BGR uint8 image, pixels of that image. The pose is drawn through a
:class:`recovery.geometry.Scene` whose camera may have another resolution than the image; points
are then scaled by image size / camera size.
"""

from __future__ import annotations

import cv2
import numpy as np

from recovery.geometry import CORNER_NAMES, EDGES, Scene, transform_points
from recovery.keypoints.types import UgvDetection

#: BGR colours of the edges k1->k2, k2->k3, k3->k4, k4->k1.
EDGE_COLOURS = ((0, 0, 255), (0, 255, 0), (255, 0, 0), (0, 255, 255))
BOX_COLOUR = (255, 0, 255)
AXIS_COLOURS = ((0, 0, 255), (0, 255, 0), (255, 0, 0))  # X, Y, Z


def _pt(p: np.ndarray) -> tuple[int, int]:
    return int(round(float(p[0]) * 16)), int(round(float(p[1]) * 16))


def _line(img: np.ndarray, a: np.ndarray, b: np.ndarray, colour, thickness: int) -> None:
    if np.all(np.isfinite(a)) and np.all(np.isfinite(b)):
        cv2.line(img, _pt(a), _pt(b), colour, thickness, cv2.LINE_AA, shift=4)


def draw_detection(image: np.ndarray, det: UgvDetection, thickness: int = 2,
                   label: bool = True) -> np.ndarray:
    """Edges in 4 colours (dashed-thin where a corner is inferred), corners as dots (circles when
    inferred), corner names and scores. Returns a new image."""
    out = image.copy()
    c = det.corners
    for e, (i, j) in enumerate(EDGES):
        if det.present[i] and det.present[j]:
            t = 1 if (det.inferred[i] or det.inferred[j]) else thickness
            _line(out, c[i], c[j], EDGE_COLOURS[e], t)
    for k in range(4):
        if not det.present[k]:
            continue
        if det.inferred[k]:
            cv2.circle(out, _pt(c[k]), 5 * 16, (255, 255, 255), 1, cv2.LINE_AA, shift=4)
        else:
            cv2.circle(out, _pt(c[k]), 3 * 16, (255, 255, 255), -1, cv2.LINE_AA, shift=4)
        if label:
            cv2.putText(out, f"{CORNER_NAMES[k]} {det.scores[k]:.2f}",
                        (int(c[k][0]) + 6, int(c[k][1]) - 6), cv2.FONT_HERSHEY_SIMPLEX, 0.4,
                        (255, 255, 255), 1, cv2.LINE_AA)
    return out


def box_points(scene: Scene) -> np.ndarray:
    """The 8 corners of the UGV's body in F^R (m): top k1..k4 then bottom in the same order."""
    top = scene.corners_ugv
    bottom = top * np.array([1.0, 1.0, -1.0])
    return np.vstack([top, bottom])


def draw_pose(image: np.ndarray, T_world_ugv: np.ndarray, scene: Scene, axis_length: float = 0.3,
              thickness: int = 1) -> np.ndarray:
    """The reprojected box (12 edges) and the robot axes at the UGV's centre; a new image."""
    out = image.copy()
    h, w = image.shape[:2]
    scale = np.array([w / scene.camera.width, h / scene.camera.height])
    T_cam_ugv = scene.T_cam_world @ np.asarray(T_world_ugv, dtype=float)
    pts = np.vstack([box_points(scene), np.zeros(3), np.eye(3) * axis_length])
    px, _ = scene.camera.project(transform_points(T_cam_ugv, pts))
    px = px * scale
    box = px[:8]
    for i in range(4):
        _line(out, box[i], box[(i + 1) % 4], BOX_COLOUR, thickness)
        _line(out, box[4 + i], box[4 + (i + 1) % 4], BOX_COLOUR, thickness)
        _line(out, box[i], box[4 + i], BOX_COLOUR, thickness)
    for a in range(3):
        _line(out, px[8], px[9 + a], AXIS_COLOURS[a], thickness + 1)
    return out


def draw_text(image: np.ndarray, lines: list[str]) -> np.ndarray:
    """Text lines in the top-left corner, white on a dark band each (readable on any
    background). Returns a new image."""
    out = image.copy()
    font, scale, pitch = cv2.FONT_HERSHEY_SIMPLEX, 0.45, 16
    for n, text in enumerate(lines):      # every band first: no band covers a line's descenders
        (w, _), _ = cv2.getTextSize(text, font, scale, 1)
        top, x = 4 + pitch * n, 8
        band = out[top:top + pitch, max(x - 3, 0):x + w + 3]
        band[:] = (0.35 * band).astype(out.dtype)
    for n, text in enumerate(lines):
        cv2.putText(out, text, (8, 18 + pitch * n), font, scale, (255, 255, 255), 1, cv2.LINE_AA)
    return out
