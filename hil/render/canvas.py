"""The undistorted render canvas and the lens-distortion remap onto the output image.

Scenes are rasterised on an *ideal* pinhole canvas with the camera's focal lengths and a margin
around the output size (a barrel-distorted image sees slightly more than its pinhole rectangle),
then one precomputed :func:`cv2.remap` applies the lens distortion. A point that projects to ideal
canvas pixel ``K_ideal @ (x/z, y/z, 1)`` therefore lands, in the output, exactly at
``CameraModel.project`` of the same point (up to the remap's 1/32 px fixed-point maps).

Pixel convention (OpenCV): the centre of pixel (col, row) has coordinates (col, row).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from estimators.camera import CameraModel

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class IdealCanvas:
    """Pinhole canvas ``size`` = (width, height) px with intrinsics ``K`` and the distortion maps.

    Build it with :meth:`for_camera`; ``map1``/``map2`` take an ideal canvas to the distorted
    output of ``camera.width`` x ``camera.height`` pixels.
    """

    camera: CameraModel
    K: FloatArray
    size: tuple[int, int]
    map1: np.ndarray = field(repr=False)
    map2: np.ndarray = field(repr=False)

    @classmethod
    def for_camera(cls, camera: CameraModel, pad_px: int = 3) -> IdealCanvas:
        """Compute the canvas that covers every output pixel's undistorted ray, plus ``pad_px``."""
        w, h = camera.width, camera.height
        cols, rows = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
        pix = np.stack([cols.ravel(), rows.ravel()], axis=1)
        rays = camera.unproject(pix)[:, :2]
        fx, fy = camera.K[0, 0], camera.K[1, 1]
        cx, cy = camera.K[0, 2], camera.K[1, 2]
        u = rays[:, 0] * fx + cx
        v = rays[:, 1] * fy + cy
        left = max(0, int(np.ceil(-u.min())) + pad_px)
        top = max(0, int(np.ceil(-v.min())) + pad_px)
        right = max(0, int(np.ceil(u.max() - (w - 1))) + pad_px)
        bottom = max(0, int(np.ceil(v.max() - (h - 1))) + pad_px)
        K = np.array([[fx, 0.0, cx + left], [0.0, fy, cy + top], [0.0, 0.0, 1.0]])
        mapx = (u + left).reshape(h, w).astype(np.float32)
        mapy = (v + top).reshape(h, w).astype(np.float32)
        map1, map2 = cv2.convertMaps(mapx, mapy, cv2.CV_16SC2)
        return cls(camera=camera, K=K, size=(w + left + right, h + top + bottom), map1=map1,
                   map2=map2)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_f", np.array([self.K[0, 0], self.K[1, 1]]))
        object.__setattr__(self, "_c", np.array([self.K[0, 2], self.K[1, 2]]))

    @property
    def offset(self) -> tuple[float, float]:
        """Canvas pixel of the output's principal point minus the camera's (left, top margins)."""
        return (float(self.K[0, 2] - self.camera.K[0, 2]),
                float(self.K[1, 2] - self.camera.K[1, 2]))

    def project(self, points_cam: ArrayLike) -> FloatArray:
        """Ideal canvas pixels (N, 2) of (N, 3) points in F^C with z > 0 (no check here)."""
        p = np.asarray(points_cam, dtype=np.float64).reshape(-1, 3)
        out = p[:, :2] / p[:, 2:3]
        out *= self._f
        out += self._c
        return out

    def distort(self, canvas: np.ndarray, interpolation: int = cv2.INTER_LINEAR) -> np.ndarray:
        """Remap an ideal canvas (height, width[, ch]) to the distorted output image."""
        if canvas.shape[1] != self.size[0] or canvas.shape[0] != self.size[1]:
            raise ValueError(f"canvas is {canvas.shape[1]}x{canvas.shape[0]}, expected "
                             f"{self.size[0]}x{self.size[1]}")
        return cv2.remap(canvas, self.map1, self.map2, interpolation,
                         borderMode=cv2.BORDER_REPLICATE)
