"""Second looks in full-frame mode: a zoom in on small, far UGVs and a zoom out for big, near
ones. Which candidates get a second look, which second-look detection replaces them, and how
duplicates merge. Pure numpy on :class:`~recovery.keypoints.types.UgvDetection` in
ORIGINAL-image pixels; the detector runs the crops (its ROI crop machinery,
``preprocess.roi_box`` + ``letterbox(crop=...)``) and the coarse pass.

At stride 8 a UGV under ~20 px (sqrt of its quad's area) spans 2-3 output cells: its corner
peaks merge or drop below the threshold, and IoU > 0.8 needs sub-pixel corners. Re-running the
network on a crop around such a candidate, upsampled by ``factor``, gives it more cells and a
second sampling of the grid; the two looks are averaged (see :func:`pick_replacement`).

    select_candidates -> (per candidate, at most ``max_passes``: crop, network, assembly)
    -> pick_replacement (fuse two complete looks, or replace) -> merge_duplicates

Zoom out: the network's view is narrow for a near UGV. A stride-8 UGV-KPNet* sees a corner
through a few cells around it, so a UGV above ~70 px (sqrt of its quad's area) leaves its
corners without the context that says which corner they are, and the heatmaps stay near 0 even
on clear, whole UGVs (MODELS.md, "Zoom out"). A second pass on the whole frame at
``out_scale`` of the full-frame input scale shows such a UGV at a size the network reads; its
detections of at least ``out_min_px`` (original px) that are no full-frame detection's UGV are
added, and a complete one replaces a partial full-frame look of its UGV (:func:`add_coarse`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from recovery.keypoints.types import UgvDetection

#: The detector's (and ``[detector]``'s) keywords of the second looks -> the ZoomSettings
#: field each one sets.
SETTING_OF = {"zoom_small_px": "small_px", "zoom_factor": "factor",
              "zoom_max_passes": "max_passes", "zoom_out_scale": "out_scale",
              "zoom_out_min_px": "out_min_px"}
#: The keywords, in that order.
ZOOM_KEYS = tuple(SETTING_OF)
#: The smallest zoom out scale (0 aside): at 0.1 a 360 x 640 input becomes 40 x 64 (5 x 8 cells).
MIN_OUT_SCALE = 0.1


@dataclass(frozen=True)
class ZoomSettings:
    """small_px: candidates whose quad is smaller than this (sqrt of the area, original px), or
    partial candidates (2-3 corners) whose corners span less than this (larger side of their
    box), get a second pass; 0 = off. factor: upsampling of the second pass relative to the
    full-frame input scale (> 1). max_passes: at most this many second passes per frame.
    out_scale: the zoom out's input scale relative to the full-frame one, in [0.1, 1); 0 = off.
    out_min_px: the zoom out keeps detections at least this big (sqrt of the quad's area for a
    complete one, the larger side of its corners' box for a partial one; original px)."""

    small_px: float = 0.0
    factor: float = 1.25
    max_passes: int = 3
    out_scale: float = 0.0
    out_min_px: float = 60.0

    def __post_init__(self) -> None:
        if not (np.isfinite(self.small_px) and self.small_px >= 0):
            raise ValueError(f"zoom_small_px must be >= 0 (0 = off), got {self.small_px}")
        if not (np.isfinite(self.factor) and 1.0 < self.factor <= 8.0):
            raise ValueError(f"zoom_factor must lie in (1, 8], got {self.factor}")
        if int(self.max_passes) != self.max_passes or self.max_passes < 1:
            raise ValueError(f"zoom_max_passes must be an integer >= 1, got {self.max_passes}")
        if not (np.isfinite(self.out_scale)
                and (self.out_scale == 0 or MIN_OUT_SCALE <= self.out_scale < 1)):
            raise ValueError(f"zoom_out_scale must lie in [{MIN_OUT_SCALE:g}, 1) or be 0 (off), "
                             f"got {self.out_scale}")
        if not (np.isfinite(self.out_min_px) and self.out_min_px >= 0):
            raise ValueError(f"zoom_out_min_px must be >= 0, got {self.out_min_px}")

    @property
    def enabled(self) -> bool:
        """The zoom in on small UGVs is on."""
        return self.small_px > 0

    @property
    def out_enabled(self) -> bool:
        """The zoom out for big UGVs is on."""
        return self.out_scale > 0

    def out_input_size(self, input_size: tuple[int, int], stride: int) -> tuple[int, int]:
        """(h, w) input of the zoom out: ``input_size`` times ``out_scale``, rounded up to
        multiples of ``stride`` (the letterbox then keeps the aspect ratio; at least one cell; a
        product a hair above a multiple, from float rounding, does not round up)."""
        h, w = (max(stride, math.ceil(n * self.out_scale / stride - 1e-9) * stride)
                for n in input_size)
        return h, w


def zoom_keywords(detector_config, override: dict | None = None) -> dict:
    """The zoom keywords (:data:`ZOOM_KEYS`) of ``detector_config`` (``load_config().detector``)
    with ``override``'s on top (e.g. ``{"zoom_small_px": 0}``: off). ValueError naming an
    unknown key or a bad value."""
    keywords = {k: getattr(detector_config, k) for k in ZOOM_KEYS}
    if override is not None:
        if not isinstance(override, dict) or set(override) - set(ZOOM_KEYS):
            raise ValueError(f"expected a JSON object with keys among {sorted(ZOOM_KEYS)}, "
                             f"got {override!r}")
        keywords.update(override)
    try:
        ZoomSettings(**{field: keywords[k] for k, field in SETTING_OF.items()})
    except (TypeError, ValueError) as exc:
        raise ValueError(str(exc)) from None
    return keywords


def present_points(det: UgvDetection) -> np.ndarray:
    """(n, 2) the present corners (seen or inferred), original px."""
    return det.corners[det.present]


def quad_size_px(det: UgvDetection) -> float:
    """sqrt of the area of a 4-corner detection (px); NaN with fewer corners."""
    if det.n_present < 4:
        return float("nan")
    x, y = det.corners[:, 0], det.corners[:, 1]
    return float(np.sqrt(abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))) / 2))


def span_px(det: UgvDetection) -> float:
    """Larger side of the box of the present corners (px)."""
    p = present_points(det)
    return float(np.max(p.max(axis=0) - p.min(axis=0))) if len(p) else float("nan")


def is_small(det: UgvDetection, small_px: float) -> bool:
    """A zoom candidate: a complete quad under ``small_px`` (sqrt area), or a partial one (2-3
    corners) whose corners span less than ``small_px``."""
    if det.n_present >= 4:
        return quad_size_px(det) < small_px
    return det.n_present >= 2 and span_px(det) < small_px


def is_big(det: UgvDetection, min_px: float) -> bool:
    """Kept by the zoom out: a complete quad of at least ``min_px`` (sqrt area), or a partial one
    (2-3 corners) whose corners span at least ``min_px``."""
    if det.n_present >= 4:
        return quad_size_px(det) >= min_px
    return det.n_present >= 2 and span_px(det) >= min_px


def select_candidates(ugvs: tuple[UgvDetection, ...] | list[UgvDetection],
                      small_px: float) -> list[int]:
    """Indices of the zoom candidates, best score first (the pass cap keeps the likeliest)."""
    idx = [i for i, u in enumerate(ugvs) if is_small(u, small_px)]
    return sorted(idx, key=lambda i: -ugvs[i].score)


def _box(det: UgvDetection, pad_frac: float, pad_min_px: float) -> np.ndarray:
    p = present_points(det)
    lo, hi = p.min(axis=0), p.max(axis=0)
    pad = max(pad_frac * float(np.max(hi - lo)), pad_min_px)
    return np.concatenate([lo - pad, hi + pad])


def covers(outer: UgvDetection, inner: UgvDetection, pad_frac: float = 0.25,
           pad_min_px: float = 3.0, min_span_ratio: float = 1 / 3) -> bool:
    """All present corners of ``inner`` lie in the box of ``outer``'s corners grown by
    ``pad_frac`` of its larger side (at least ``pad_min_px``), and ``inner`` spans at least
    ``min_span_ratio`` of ``outer``: the same UGV, or a piece of it (not a far UGV that happens
    to lie inside a near one's box)."""
    p = present_points(inner)
    if not len(p) or span_px(inner) < min_span_ratio * span_px(outer):
        return False
    b = _box(outer, pad_frac, pad_min_px)
    return bool(np.all((p >= b[:2]) & (p <= b[2:])))


def same_ugv(a: UgvDetection, b: UgvDetection) -> bool:
    """One covers the other (a partial piece inside a complete quad, or two looks of one UGV)."""
    return covers(a, b) or covers(b, a)


def priority(det: UgvDetection) -> tuple[bool, float]:
    """Complete first, then score."""
    return det.n_present >= 4, det.score


def fuse(a: UgvDetection, b: UgvDetection) -> UgvDetection:
    """Two complete looks of one UGV: the mean of their corners (and of their scores); a corner
    is inferred only when both looks inferred it."""
    return UgvDetection(corners=(a.corners + b.corners) / 2, present=a.present & b.present,
                        inferred=a.inferred & b.inferred, scores=(a.scores + b.scores) / 2,
                        score=(a.score + b.score) / 2)


def pick_replacement(candidate: UgvDetection, zoomed: list[UgvDetection]) -> UgvDetection | None:
    """What the second look makes of ``candidate``, or None (the candidate stays).

    Of the second-pass detections that are the same UGV (:func:`same_ugv`), the best by
    :func:`priority`:
    - complete, and the candidate complete too: the two are fused (:func:`fuse`);
    - complete, and the candidate partial: it replaces the candidate;
    - partial: it replaces the candidate when it scores higher.

    Why fuse rather than replace (measured, MODELS.md "Two-pass zoom"): the second pass alone
    is often worse than the first (an upsampled far UGV is blurrier than anything of that size
    in training, and its score is no reliable judge), but its corners come from another phase
    of the stride-8 grid, so the mean of the two looks is more precise than either.
    """
    same = [z for z in zoomed if same_ugv(z, candidate)]
    if not same:
        return None
    best = max(same, key=priority)
    if best.n_present >= 4:
        return fuse(candidate, best) if candidate.n_present >= 4 else best
    return best if best.score > candidate.score else None


def merge_duplicates(ugvs: list[UgvDetection], zoomed: list[bool]) -> list[UgvDetection]:
    """Drop detections that are the same UGV (:func:`same_ugv`) as a better one (complete first,
    then the second-pass one, then score), where one of the two came from a second pass
    (full-frame detections among themselves are left as the assembler made them).
    Returns the kept detections, best score first."""
    order = sorted(range(len(ugvs)),
                   key=lambda i: (ugvs[i].n_present >= 4, zoomed[i], ugvs[i].score), reverse=True)
    kept: list[int] = []
    for i in order:
        if any((zoomed[i] or zoomed[k]) and same_ugv(ugvs[k], ugvs[i]) for k in kept):
            continue
        kept.append(i)
    return sorted((ugvs[i] for i in kept), key=lambda d: -d.score)


def add_coarse(ugvs: tuple[UgvDetection, ...] | list[UgvDetection],
               coarse: tuple[UgvDetection, ...] | list[UgvDetection], min_px: float
               ) -> tuple[list[UgvDetection], int, int]:
    """Merge the zoom out's detections ``coarse`` into the full-frame ones ``ugvs``.

    Only big coarse detections count (:func:`is_big`), complete ones first (:func:`priority`),
    so that a partial coarse piece never stands in for its UGV's complete coarse look. One that
    is no detection's UGV so far (:func:`same_ugv`) is added; a complete one whose UGV the full
    frame saw only in part replaces those partial detections; a complete full-frame detection
    stays, being the finer look. Returns (the detections best score first, how many were
    added, how many full-frame detections were replaced).
    """
    out = list(ugvs)
    added = replaced = 0
    for z in sorted(coarse, key=priority, reverse=True):
        if not is_big(z, min_px):
            continue
        same = [i for i, u in enumerate(out) if same_ugv(u, z)]
        if not same:
            out.append(z)
            added += 1
        elif z.n_present >= 4 and all(out[i].n_present < 4 for i in same):
            out = [u for i, u in enumerate(out) if i not in same] + [z]
            replaced += len(same)
    return sorted(out, key=lambda d: -d.score), added, replaced
