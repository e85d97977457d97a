"""Input checks, letterbox resize + normalisation, pixel mappings and ROI crops (numpy + OpenCV).

Pixel convention: integer coordinates are pixel centres (OpenCV). A resize by factor s maps a
source pixel u to s (u + 0.5) - 0.5 in the destination (what cv2.resize does).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

MEAN_RGB = (0.485, 0.456, 0.406)
STD_RGB = (0.229, 0.224, 0.225)

# Per BGR channel: uint8 value -> normalised float32, and the order of network channels (RGB).
_LUT = np.stack([(np.arange(256) / 255.0 - m) / s for m, s in zip(MEAN_RGB, STD_RGB, strict=True)]
                ).astype(np.float32)  # rows R, G, B
#: Padding colour (BGR uint8) that normalises to ~0: the ImageNet mean.
PAD_BGR = tuple(int(round(255 * m)) for m in MEAN_RGB[::-1])


class ImageError(ValueError):
    """An input image the detector cannot use (the message says what is wrong)."""


def check_image(image: object) -> np.ndarray:
    """Return ``image`` if it is a usable BGR uint8 (H, W, 3) array, else raise ImageError."""
    if image is None:
        raise ImageError("image is None (cv2.imread returns None for a missing or unreadable file)")
    if not isinstance(image, np.ndarray):
        raise ImageError(f"image must be a numpy array, got {type(image).__name__}")
    if image.size == 0:
        raise ImageError(f"image is empty (shape {image.shape})")
    if np.issubdtype(image.dtype, np.floating):
        nan = np.isnan(image)
        if nan.all():
            raise ImageError("image is all NaN")
        if nan.any():
            raise ImageError(f"image contains {int(nan.sum())} NaN values")
    if image.dtype != np.uint8:
        raise ImageError(f"image must be uint8 BGR, got dtype {image.dtype}")
    if image.ndim == 2 or (image.ndim == 3 and image.shape[2] == 1):
        raise ImageError(f"image has 1 channel (shape {image.shape}); expected 3-channel BGR "
                         "(convert with cv2.cvtColor(img, cv2.COLOR_GRAY2BGR))")
    if image.ndim != 3 or image.shape[2] != 3:
        raise ImageError(f"image must be (H, W, 3) BGR, got shape {image.shape}")
    if image.shape[0] < 8 or image.shape[1] < 8:
        raise ImageError(f"image too small: {image.shape[1]}x{image.shape[0]} px")
    return image


@dataclass(frozen=True)
class Letterbox:
    """How a crop of the original image was placed in the network input.

    input px = s (original px - crop origin + 0.5) - 0.5 + pad, per axis (sx, sy).
    """

    sx: float
    sy: float
    pad_x: int
    pad_y: int
    crop_x: int
    crop_y: int

    def to_original(self, points_input: np.ndarray) -> np.ndarray:
        """(N, 2) network-input pixels -> original-image pixels (NaN stays NaN)."""
        p = np.asarray(points_input, dtype=np.float64).reshape(-1, 2)
        x = (p[:, 0] - self.pad_x + 0.5) / self.sx - 0.5 + self.crop_x
        y = (p[:, 1] - self.pad_y + 0.5) / self.sy - 0.5 + self.crop_y
        return np.column_stack([x, y])

    def to_input(self, points_original: np.ndarray) -> np.ndarray:
        """(N, 2) original-image pixels -> network-input pixels."""
        p = np.asarray(points_original, dtype=np.float64).reshape(-1, 2)
        x = (p[:, 0] - self.crop_x + 0.5) * self.sx - 0.5 + self.pad_x
        y = (p[:, 1] - self.crop_y + 0.5) * self.sy - 0.5 + self.pad_y
        return np.column_stack([x, y])


def grid_to_input(points_grid: np.ndarray, stride: int) -> np.ndarray:
    """Output-grid pixels -> network-input pixels, (g + 0.5) * stride - 0.5 (the contract)."""
    return (np.asarray(points_grid, dtype=np.float64) + 0.5) * stride - 0.5


def letterbox_geometry(w: int, h: int, out_h: int, out_w: int, crop_x: int = 0, crop_y: int = 0
                       ) -> Letterbox:
    """The mapping :func:`letterbox` uses for a w x h crop at (crop_x, crop_y), out_h x out_w."""
    scale = min(out_w / w, out_h / h)
    nw, nh = min(out_w, max(1, round(w * scale))), min(out_h, max(1, round(h * scale)))
    return Letterbox(sx=nw / w, sy=nh / h, pad_x=(out_w - nw) // 2, pad_y=(out_h - nh) // 2,
                     crop_x=crop_x, crop_y=crop_y)


def letterbox(image: np.ndarray, out_h: int, out_w: int,
              crop: tuple[int, int, int, int] | None = None) -> tuple[np.ndarray, Letterbox]:
    """Crop (x0, y0, x1, y1), resize keeping the aspect ratio, pad centred to out_h x out_w.

    Returns the network blob (1, 3, out_h, out_w) float32 (RGB, /255, ImageNet normalised) and
    the mapping back. Downscaling uses INTER_AREA, upscaling INTER_LINEAR.
    """
    x0, y0 = 0, 0
    if crop is not None:
        x0, y0, x1, y1 = crop
        image = image[y0:y1, x0:x1]
    h, w = image.shape[:2]
    lb = letterbox_geometry(w, h, out_h, out_w, x0, y0)
    nw, nh = round(lb.sx * w), round(lb.sy * h)
    if (nw, nh) != (w, h):
        interp = cv2.INTER_AREA if nw < w else cv2.INTER_LINEAR
        image = cv2.resize(image, (nw, nh), interpolation=interp)
    pad_x, pad_y = lb.pad_x, lb.pad_y
    if (nw, nh) != (out_w, out_h):
        canvas = np.empty((out_h, out_w, 3), dtype=np.uint8)
        canvas[:] = PAD_BGR
        canvas[pad_y:pad_y + nh, pad_x:pad_x + nw] = image
        image = canvas
    blob = np.empty((1, 3, out_h, out_w), dtype=np.float32)
    for c in range(3):  # network channel c (R, G, B) comes from BGR channel 2 - c
        blob[0, c] = _LUT[c][image[:, :, 2 - c]]
    return blob, lb


def roi_box(region: np.ndarray, image_w: int, image_h: int, roi_w: int, roi_h: int,
            full_scale: float, stride: int, margin: float = 0.25, min_margin_px: float = 16.0,
            full_input: tuple[int, int] | None = None, multiple: int = 32
            ) -> tuple[tuple[int, int, int, int], tuple[int, int]] | None:
    """The crop (x0, y0, x1, y1) for a predicted region and its network input (h, w), or None
    when the region misses the image.

    region: (4,) box [x0, y0, x1, y1] or (N, 2) points (e.g. a predicted quad; NaN rows skipped),
    original-image pixels. The region's box grows by ``margin`` of its larger side (at least
    ``min_margin_px``) and to at least roi_w / full_scale x roi_h / full_scale.

    - Dynamic model (``full_input`` = the full-frame input (h, w)): the crop keeps the full-frame
      scale, so the network sees the UGV exactly as large as in full-frame mode; its input is the
      crop at that scale rounded up to ``multiple`` px (at least roi_h x roi_w, at most the full
      input). The origin snaps to the full-frame stride grid, so the ROI output grid coincides
      with the full-frame one.
    - Static model (``full_input`` None): the crop takes the aspect ratio of roi_w x roi_h and is
      scaled to exactly that input (smaller or equal to full-frame scale).
    The crop is shifted (not shrunk) to fit in the image where possible.
    """
    r = np.asarray(region, dtype=np.float64)
    if r.shape == (4,):
        pts = r.reshape(2, 2)
    elif r.ndim == 2 and r.shape[1] == 2 and len(r) >= 1:
        pts = r[np.all(np.isfinite(r), axis=1)]
    else:
        raise ValueError("roi must be a box [x0, y0, x1, y1] or (N, 2) points, "
                         f"got shape {r.shape}")
    if len(pts) == 0 or not np.all(np.isfinite(pts)):
        raise ValueError("roi has no finite points")
    bx0, by0 = pts.min(axis=0)
    bx1, by1 = pts.max(axis=0)
    if bx1 < 0 or by1 < 0 or bx0 > image_w - 1 or by0 > image_h - 1:
        return None
    m = max(margin * max(bx1 - bx0, by1 - by0), min_margin_px)
    bx0, by0, bx1, by1 = bx0 - m, by0 - m, bx1 + m, by1 + m
    cw = max(bx1 - bx0, roi_w / full_scale)
    ch = max(by1 - by0, roi_h / full_scale)
    if full_input is None:
        aspect = roi_w / roi_h
        cw, ch = max(cw, ch * aspect), max(ch, cw / aspect)
        in_h, in_w = roi_h, roi_w
    else:
        def up(v: float, cap: int) -> int:
            return min(int(math.ceil(v * full_scale / multiple - 1e-9)) * multiple, cap)

        in_h, in_w = up(ch, full_input[0]), up(cw, full_input[1])
        cw, ch = in_w / full_scale, in_h / full_scale
    cw, ch = min(int(round(cw)), image_w), min(int(round(ch)), image_h)
    if full_input is not None:  # a crop clipped by the image: its input shrinks with it
        in_w = min(in_w, int(math.ceil(cw * full_scale / stride)) * stride)
        in_h = min(in_h, int(math.ceil(ch * full_scale / stride)) * stride)
    cx, cy = (bx0 + bx1) / 2, (by0 + by1) / 2
    step = max(1, round(stride / full_scale))
    x0 = int(math.floor((cx - cw / 2) / step) * step)
    y0 = int(math.floor((cy - ch / 2) / step) * step)
    x0 = min(max(x0, 0), image_w - cw)
    y0 = min(max(y0, 0), image_h - ch)
    return (x0, y0, x0 + cw, y0 + ch), (in_h, in_w)
