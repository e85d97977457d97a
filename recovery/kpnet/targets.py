"""Training targets at the network's output resolution (numpy only).

Coordinates are pixels of the network input (x right, y down, pixel centres at integers). An
output cell (i, j) at stride ``s`` covers input pixels ``[j*s - 0.5, (j+1)*s - 0.5)`` x
``[i*s - 0.5, (i+1)*s - 0.5)``; its centre is ``((j + 0.5) * s - 0.5, (i + 0.5) * s - 0.5)``.

- ``kind="circle"`` (the paper): a binary disc of ``radius`` input pixels around each corner,
  drawn at input resolution and averaged over each output cell (``supersample`` x
  ``supersample`` samples per cell), so a cell's value is the share of it the disc covers; this
  keeps the sub-cell position of the corner in the target.
- ``kind="gaussian"`` (the authors' code): ``exp(-d^2 / (2 sigma^2))`` at the cell centre,
  truncated to 0 beyond ``3 sigma``.
- background channel = ``clip(1 - sum(corner channels), 0, 1)``.
- PAF of edge ``k_i -> k_j``: the unit vector (x, y) from k_i to k_j times the share of the cell
  within ``paf_width / 2`` input pixels of the segment (paper: width 6 px). Where two UGVs' PAFs
  overlap, the vectors are averaged.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: PAF edges (k_i -> k_j), 0-based corner indices, in the ONNX contract's order.
EDGES: tuple[tuple[int, int], ...] = ((0, 1), (1, 2), (2, 3), (3, 0))
TARGET_KINDS = ("circle", "gaussian")


@dataclass(frozen=True)
class TargetSpec:
    """How targets are drawn; lengths in input pixels."""

    kind: str = "circle"
    radius: float = 8.0
    sigma: float = 6.0
    paf_width: float = 6.0
    stride: int = 8
    supersample: int = 4

    def __post_init__(self) -> None:
        if self.kind not in TARGET_KINDS:
            raise ValueError(f"target kind must be one of {TARGET_KINDS}, got {self.kind!r}")
        for name in ("radius", "sigma", "paf_width"):
            v = getattr(self, name)
            if not np.isfinite(v) or v <= 0:
                raise ValueError(f"target {name} must be a positive number, got {v}")
        if self.stride < 1 or self.supersample < 1:
            raise ValueError("target stride and supersample must be >= 1")


def output_size(height: int, width: int, stride: int = 8) -> tuple[int, int]:
    """Output (h, w) of the network for an input of ``height`` x ``width`` (ceil division)."""
    return -(-height // stride), -(-width // stride)


def _subsamples(out_h: int, out_w: int, stride: int, ss: int) -> tuple[np.ndarray, np.ndarray]:
    """Input-pixel coordinates of the ss x ss samples of every cell: (out_h, ss, out_w, ss)."""
    step = stride / ss
    offs = (np.arange(ss) + 0.5) * step - 0.5
    ys = (np.arange(out_h)[:, None] * stride + offs[None, :])  # (h, ss)
    xs = (np.arange(out_w)[:, None] * stride + offs[None, :])  # (w, ss)
    return ys[:, :, None, None], xs[None, None, :, :]


def make_targets(corners: list[np.ndarray], heat: list[np.ndarray], known: list[np.ndarray],
                 out_hw: tuple[int, int], spec: TargetSpec = TargetSpec(),
                 valid: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Heatmaps (5, h, w) and PAFs (8, h, w) float32 for the UGVs of one network input.

    corners: per UGV, (4, 2) input-pixel positions k1..k4 (any value where not ``known``).
    heat: per UGV, (4,) bool: draw this corner's heatmap (labelled inside the image).
    known: per UGV, (4,) bool: the position is known (for PAF end points; may be off-image).
    valid: optional (h, w) share of each cell that shows image content; PAFs are multiplied by
    it (a segment running into padding is not drawn there).
    """
    if not (len(corners) == len(heat) == len(known)):
        raise ValueError("corners, heat and known must have one entry per UGV")
    h, w = out_hw
    if h < 1 or w < 1:
        raise ValueError(f"output size must be positive, got {out_hw}")
    s, ss = spec.stride, spec.supersample
    hm = np.zeros((5, h, w), np.float32)
    paf_sum = np.zeros((8, h, w), np.float32)
    paf_cnt = np.zeros((4, h, w), np.float32)
    ys, xs = _subsamples(h, w, s, ss)
    cy = (np.arange(h) + 0.5) * s - 0.5
    cx = (np.arange(w) + 0.5) * s - 0.5
    for pts, hv, kn in zip(corners, heat, known, strict=True):
        pts = np.asarray(pts, np.float64).reshape(4, 2)
        hv = np.asarray(hv, bool).reshape(4)
        kn = np.asarray(kn, bool).reshape(4) | hv
        if np.any(~np.isfinite(pts[kn])):
            raise ValueError("a known corner has a non-finite position")
        for k in range(4):
            if not hv[k]:
                continue
            x, y = pts[k]
            if spec.kind == "circle":
                d2 = (xs - x) ** 2 + (ys - y) ** 2
                m = (d2 <= spec.radius ** 2).mean(axis=(1, 3))
            else:
                d2 = (cx[None, :] - x) ** 2 + (cy[:, None] - y) ** 2
                m = np.exp(-d2 / (2 * spec.sigma ** 2))
                m[d2 > (3 * spec.sigma) ** 2] = 0.0
            hm[k] = np.maximum(hm[k], m.astype(np.float32))
        half = spec.paf_width / 2
        for e, (i, j) in enumerate(EDGES):
            if not (kn[i] and kn[j]):
                continue
            a, b = pts[i], pts[j]
            v = b - a
            length = float(np.hypot(*v))
            if length < 1e-6:
                continue
            u = v / length
            px, py = xs - a[0], ys - a[1]
            along = px * u[0] + py * u[1]
            across = np.abs(px * u[1] - py * u[0])
            cov = ((along >= 0) & (along <= length) & (across <= half)).mean(axis=(1, 3))
            if valid is not None:
                cov = cov * valid
            cov = cov.astype(np.float32)
            paf_sum[2 * e] += cov * np.float32(u[0])
            paf_sum[2 * e + 1] += cov * np.float32(u[1])
            paf_cnt[e] += cov > 0
    hm[4] = np.clip(1.0 - hm[:4].sum(axis=0), 0.0, 1.0)
    cnt = np.maximum(paf_cnt, 1.0)
    pafs = paf_sum / np.repeat(cnt, 2, axis=0)
    return hm, pafs.astype(np.float32)
