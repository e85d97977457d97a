"""Constructed heatmaps / PAFs (and images that encode them) for the keypoint tests."""

from __future__ import annotations

import numpy as np

from recovery.geometry import EDGES


def blank_maps(h: int = 45, w: int = 80) -> tuple[np.ndarray, np.ndarray]:
    """(5, h, w) heatmaps (background 1) and (8, h, w) zero PAFs."""
    hm = np.zeros((5, h, w), dtype=np.float32)
    hm[4] = 1.0
    return hm, np.zeros((8, h, w), dtype=np.float32)


def add_corner(hm: np.ndarray, channel: int, x: float, y: float, sigma: float = 0.8,
               peak: float = 1.0) -> None:
    """A Gaussian blob of height ``peak`` at grid (x, y) in one corner channel."""
    _, h, w = hm.shape
    gy, gx = np.mgrid[0:h, 0:w]
    blob = peak * np.exp(-((gx - x) ** 2 + (gy - y) ** 2) / (2 * sigma ** 2))
    hm[channel] = np.maximum(hm[channel], blob)
    hm[4] = np.clip(1.0 - hm[:4].sum(axis=0), 0.0, 1.0)


def add_edge(pafs: np.ndarray, edge: int, a: np.ndarray, b: np.ndarray,
             half_width: float = 1.0) -> None:
    """The unit vector a->b on grid pixels within ``half_width`` of the segment (PAF target)."""
    _, h, w = pafs.shape
    a, b = np.asarray(a, float), np.asarray(b, float)
    d = b - a
    length = float(np.hypot(*d))
    u = d / length
    gy, gx = np.mgrid[0:h, 0:w]
    rx, ry = gx - a[0], gy - a[1]
    along = rx * u[0] + ry * u[1]
    across = np.abs(-rx * u[1] + ry * u[0])
    mask = (along >= -0.5) & (along <= length + 0.5) & (across <= half_width)
    pafs[2 * edge][mask] = u[0]
    pafs[2 * edge + 1][mask] = u[1]


def add_ugv(hm: np.ndarray, pafs: np.ndarray, corners: np.ndarray, visible=(1, 1, 1, 1),
            peak: float = 1.0) -> None:
    """A UGV with corners (4, 2) grid px: blobs for visible corners, PAFs for edges between them."""
    corners = np.asarray(corners, float)
    for c in range(4):
        if visible[c]:
            add_corner(hm, c, *corners[c], peak=peak)
    for e, (i, j) in enumerate(EDGES):
        if visible[i] and visible[j]:
            add_edge(pafs, e, corners[i], corners[j])


#: A clean UGV, in grid pixels of a 45 x 80 map.
QUAD_A = np.array([[30.0, 12.0], [28.0, 30.0], [50.0, 31.0], [49.0, 13.0]])
QUAD_B = np.array([[62.0, 8.0], [60.0, 20.0], [74.0, 21.0], [73.0, 9.0]])


def encode_maps_image(hm: np.ndarray, pafs: np.ndarray, stride: int = 8) -> np.ndarray:
    """A BGR uint8 image whose red channel encodes the maps for ``encoder_model``.

    Output channel c of grid pixel (i, j) is stored at image pixel (stride*i + c // stride,
    stride*j + c % stride); heatmaps as round(255 h), PAFs as round(255 (p + 1) / 2).
    """
    _, h, w = hm.shape
    img = np.zeros((h * stride, w * stride, 3), dtype=np.uint8)
    maps = np.concatenate([np.clip(hm, 0, 1), (np.clip(pafs, -1, 1) + 1) / 2])
    for c in range(maps.shape[0]):
        img[c // stride::stride, c % stride::stride, 2] = np.round(255 * maps[c])
    return img
