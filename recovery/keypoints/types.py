"""Detection types shared by the detector, the trackers and the tools (docs/data.md contract).

Pixels are in the ORIGINAL image the caller passed in (x right, y down, pixel centres at integer
coordinates), corners in the paper's order k1..k4.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class UgvDetection:
    """One UGV: its 4 top-surface corners, which were found, and how confident each is.

    corners: (4, 2) float64 pixels in the original image, k1..k4; NaN rows where missing.
    present: (4,) bool, corner found (detected or inferred).
    inferred: (4,) bool, filled in from the other three by the assembly
        (``QuadAssembler.infer_corner``), not seen by the network's peaks.
    scores: (4,) float heatmap confidences in [0, 1] (0 where missing).
    score: overall quad score (higher is better; ~1 for a clean 4-corner UGV).
    """

    corners: np.ndarray
    present: np.ndarray
    inferred: np.ndarray
    scores: np.ndarray
    score: float

    def __post_init__(self) -> None:
        corners = np.asarray(self.corners, dtype=np.float64)
        present = np.asarray(self.present, dtype=bool)
        inferred = np.asarray(self.inferred, dtype=bool)
        scores = np.asarray(self.scores, dtype=np.float64)
        if corners.shape != (4, 2):
            raise ValueError(f"UgvDetection.corners must be (4, 2), got {corners.shape}")
        for name, arr in (("present", present), ("inferred", inferred), ("scores", scores)):
            if arr.shape != (4,):
                raise ValueError(f"UgvDetection.{name} must be (4,), got {arr.shape}")
        if np.any(inferred & ~present):
            raise ValueError("UgvDetection: an inferred corner must also be present")
        if np.any(~np.isfinite(corners[present])):
            raise ValueError("UgvDetection: a present corner has non-finite pixels")
        corners = corners.copy()
        corners[~present] = np.nan
        scores = np.where(present, scores, 0.0)
        object.__setattr__(self, "corners", corners)
        object.__setattr__(self, "present", present)
        object.__setattr__(self, "inferred", inferred)
        object.__setattr__(self, "scores", scores)
        object.__setattr__(self, "score", float(self.score))

    def visible_mask(self) -> np.ndarray:
        """(4,) bool: corners the network actually found (present and not inferred)."""
        return self.present & ~self.inferred

    @property
    def n_present(self) -> int:
        """Number of present corners (detected or inferred)."""
        return int(self.present.sum())

    def transformed(self, scale_x: float, scale_y: float, offset_x: float = 0.0,
                    offset_y: float = 0.0) -> UgvDetection:
        """The same detection with corners mapped by x' = x * scale_x + offset_x (same for y)."""
        c = self.corners * np.array([scale_x, scale_y]) + np.array([offset_x, offset_y])
        return UgvDetection(corners=c, present=self.present, inferred=self.inferred,
                            scores=self.scores, score=self.score)

    def to_dict(self) -> dict:
        """JSON-friendly form (NaN corners become None)."""
        return {
            "corners": [None if not p else [float(x), float(y)]
                        for (x, y), p in zip(self.corners, self.present, strict=True)],
            "present": [bool(v) for v in self.present],
            "inferred": [bool(v) for v in self.inferred],
            "scores": [float(v) for v in self.scores],
            "score": float(self.score),
        }


@dataclass(frozen=True)
class DetectionResult:
    """Everything one call of the detector found in one image.

    ugvs: detections, best first.
    image_size: (width, height) of the original image, pixels.
    heatmaps: (5, h, w) network output (k1..k4, background) if requested, else None.
    pafs: (8, h, w) network output if requested, else None.
    roi: (x0, y0, x1, y1) crop of the original image used (exclusive x1, y1), None for full frame.
    timings_ms: "preprocess", "network", "assembly" (ms); ROI calls that fell back to the full
        frame also carry "roi_rejected" (time spent on the rejected ROI attempt); full-frame
        calls with the second looks on carry "zoom_preprocess", "zoom_network",
        "zoom_assembly" (two-pass zoom) and "zoom_out_preprocess", "zoom_out_network",
        "zoom_out_assembly" (zoom out).
    """

    ugvs: tuple[UgvDetection, ...]
    image_size: tuple[int, int]
    heatmaps: np.ndarray | None = None
    pafs: np.ndarray | None = None
    roi: tuple[int, int, int, int] | None = None
    timings_ms: dict[str, float] = field(default_factory=dict)

    @property
    def best(self) -> UgvDetection | None:
        """The best-scoring UGV, or None when nothing was found."""
        return self.ugvs[0] if self.ugvs else None
