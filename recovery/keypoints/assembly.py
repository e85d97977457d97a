"""Assembly of UGV quadrilaterals from corner heatmaps and part affinity fields (pure numpy).

Coordinates here are those of the network's OUTPUT grid: x = column, y = row, in grid pixels
(one grid pixel = ``stride`` input pixels); the detector maps them back to the original image.
The PAF vectors are unit vectors in image coordinates (x right, y down); letterbox and stride
scaling are isotropic, so they are also directions in the grid.

The pipeline (``QuadAssembler.__call__``) reads as its steps:

    find_peaks -> refine_peaks -> score_edges -> assign_edges -> build_quads -> complete_quads
    (infer_corner, seen_from_above) -> drop_duplicates

Topology: corners k1..k4 (heatmap channels 0..3, channel 4 = background), edges k1->k2, k2->k3,
k3->k4, k4->k1 (PAF channels 2e, 2e+1 for edge e).

Thresholds (constructor arguments). Public reference values: OpenPose NMS 0.05, samples
clamp(round(sqrt(5 len)), 5, 25), > 95 % of samples above 0.05; UGV-KPNet authors' code: peak
threshold 0.3, 10 samples, > 80 % above 0.05, an edge-length prior. Our defaults were tuned on a
rendered validation set with an interim model (see ``DEFAULTS_NOTE``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from recovery.geometry import EDGES
from recovery.keypoints.types import UgvDetection

#: How the defaults below were chosen (kept next to the code; repeated in the issue report).
DEFAULTS_NOTE = """
Start: the UGV-KPNet authors' values (peak 0.3, 10 samples, > 80 % of samples above 0.05).
min_edge_length 0.25 grid px: with the kpnet training targets as "perfect" network outputs
(150 rendered frames) 1.0 split far, end-on UGVs (short edges of 3-5 px) into two halves; 0.25
gave P = R = 98 % (the rest: 2-corner UGVs at the image border, which have no quad) and 0.19 px
Dist with refine_floor 0.
Tuned by coordinate descent (recovery.offline.keypoint_eval.evaluation.tune_assembler,
objective F1 then Dist) on the first 150 frames of a rendered validation set (ugv-recovery
render --n 300 --seed 4242 --split val:1.0) with an interim UGV-KPNet* (epoch 13 of the issue-5
run): peak_threshold 0.4, min_sample_fraction 0.5, min_quad_score 0.3, refine_floor 0.5; the
others kept (paf_threshold 0.05, 10 samples, nms_radius 2, complete_threshold 0.5).
P 38 -> 68 %, R 44 -> 52 %, Dist 1.5 -> 1.7 px on those frames. Re-tune with the final model
(``ugv-recovery eval --data VAL.json --tune``).
"""

N_CORNERS = 4


class AssemblyError(ValueError):
    """Heatmaps or PAFs of the wrong shape or with non-finite values."""


@dataclass(frozen=True)
class Connection:
    """One accepted edge candidate: peak ``a`` of corner i joined to peak ``b`` of corner j."""

    edge: int
    a: int
    b: int
    score: float


@dataclass(eq=False)
class _Group:
    """A quad under construction: peak index per corner (-1 = none) and edge scores (NaN = none)."""

    peaks: np.ndarray  # (4,) int
    edge_scores: np.ndarray  # (4,) float


def gaussian_smooth(grid: np.ndarray, sigma: float) -> np.ndarray:
    """Separable Gaussian blur of a 2-D array (sigma in pixels, edge-replicated); sigma 0 = copy."""
    if sigma <= 0:
        return np.array(grid, dtype=np.float64)
    r = max(1, int(np.ceil(3 * sigma)))
    k = np.exp(-0.5 * (np.arange(-r, r + 1) / sigma) ** 2)
    k /= k.sum()
    g = np.pad(np.asarray(grid, dtype=np.float64), r, mode="edge")
    h, w = g.shape[0] - 2 * r, g.shape[1] - 2 * r
    rows = sum(k[i] * g[i:i + h, :] for i in range(2 * r + 1))
    return sum(k[i] * rows[:, i:i + w] for i in range(2 * r + 1))


def bilinear(grid: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Bilinear interpolation of a 2-D array at float (x = column, y = row), clamped to the
    border."""
    h, w = grid.shape
    x = np.clip(np.asarray(x, dtype=np.float64), 0.0, w - 1.0)
    y = np.clip(np.asarray(y, dtype=np.float64), 0.0, h - 1.0)
    x0 = np.minimum(np.floor(x).astype(np.intp), w - 2 if w > 1 else 0)
    y0 = np.minimum(np.floor(y).astype(np.intp), h - 2 if h > 1 else 0)
    x1 = np.minimum(x0 + 1, w - 1)
    y1 = np.minimum(y0 + 1, h - 1)
    fx = x - x0
    fy = y - y0
    top = grid[y0, x0] * (1 - fx) + grid[y0, x1] * fx
    bottom = grid[y1, x0] * (1 - fx) + grid[y1, x1] * fx
    return top * (1 - fy) + bottom * fy


def _cross(o: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    """z of (a - o) x (b - o): > 0 when o -> a -> b turns clockwise on the screen (y down)."""
    return float((a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]))


def _segments_cross(a: np.ndarray, b: np.ndarray, c: np.ndarray, d: np.ndarray) -> bool:
    """Whether segments a-b and c-d cross at a point inside both."""
    return (_cross(a, b, c) * _cross(a, b, d) < 0) and (_cross(c, d, a) * _cross(c, d, b) < 0)


def seen_from_above(corners: np.ndarray) -> bool:
    """Whether 3 or 4 corners (n, 2), image or grid px (x right, y down), in channel order
    (k1, k2, k3, k4 with the missing one left out) can be the UGV's top face seen from above.

    The face is a rectangle; a camera above it sees its corners wound counter-clockwise on the
    screen (negative shoelace area in x-right, y-down coordinates) as a simple polygon. A
    reading wound clockwise has left and right swapped (a mirror image: its pose would be the
    UGV upside down); one whose opposite edges cross pairs corners that are not neighbours.
    This holds exactly in undistorted (pinhole) coordinates; a wide lens's barrel distortion
    can bend a corner in (allowed: convexity is not asked) and, rarely, cross the polygon.
    Fewer than 3 corners always pass (nothing to check); corners that coincide or are not
    finite (NaN: pass only the present ones) fail.
    """
    pts = np.asarray(corners, dtype=np.float64)
    if len(pts) < 3:
        return True
    ahead = np.roll(pts, -1, axis=0) - pts             # edge i: corner i -> corner i + 1
    if not (np.all(np.isfinite(pts)) and np.all(np.hypot(*ahead.T) > 0)):
        return False
    area = 0.5 * float(np.sum(pts[:, 0] * np.roll(pts[:, 1], -1)
                              - np.roll(pts[:, 0], -1) * pts[:, 1]))
    if not area < 0:
        return False
    if len(pts) == 4:
        return not (_segments_cross(pts[0], pts[1], pts[2], pts[3])
                    or _segments_cross(pts[1], pts[2], pts[3], pts[0]))
    return True


class QuadAssembler:
    """Corner peaks + PAF line integrals -> UGV quadrilaterals (OpenPose-style greedy grouping).

    Arguments (grid pixels are output-grid pixels, stride 8 input pixels):
        peak_threshold: minimum heatmap value of a corner peak.
        smooth_sigma: peaks are searched on the heatmap blurred by this Gaussian (grid px), so
            that a flat plateau (the circle-mask target) has one maximum at its centre; scores
            are read from the raw heatmap.
        nms_radius: peaks of one corner type closer than this (grid px) are one peak (the best).
        refine_radius: half size of the window of the weighted-centroid sub-pixel refinement.
        refine_floor: window weights are ``max(h - refine_floor * peak, 0)``.
        max_peaks: at most this many peaks per corner type (best first).
        paf_threshold: a PAF sample supports an edge when its dot product with the edge's unit
            vector exceeds this.
        samples_per_edge: points sampled on each candidate edge; None = OpenPose's
            clamp(round(sqrt(5 * length_input_px)), 5, 25) with ``stride`` input px per grid px.
        min_sample_fraction: an edge is valid when MORE than this fraction of samples support it.
        min_edge_length: shorter candidate edges (grid px) are rejected.
        length_prior: OpenPose's prior, score += min(length_prior * map_height / length - 1, 0).
        min_corners: quads with fewer corners are dropped (2 keeps partial UGVs).
        complete_threshold: a 3-corner quad whose 3 corner scores are all at least this gets
            its fourth corner inferred (flagged as such): the parallelogram rule (k_m = k_prev +
            k_next - k_opposite), then the PAF search below; None disables completion.
        complete_search: radius of the search around the parallelogram's corner, as a fraction
            of the shorter of the two missing edges (0 = the parallelogram alone). The point
            whose two missing edges the PAFs support best (their line integrals, plus
            ``complete_heat_weight`` times the missing channel's heatmap there) replaces the
            parallelogram's when both edges are supported (mean <PAF, unit edge> above
            ``paf_threshold``). Under perspective the far edge of the top face is shorter, so
            the parallelogram misses by a share of the UGV's size (median 10.7 px on validation
            renders, 15.8 px on the 4 real frames; the search 2.0 and 3.4 px:
            recovery/kpnet/MODELS.md, "Session 15").
        complete_heat_weight: weight of the missing corner's own (weak) heatmap in the search.
        min_quad_score: quads with a lower overall score are dropped.
        top_view_only: drop quads of 3 or 4 corners that the top face cannot make when seen
            from above (:func:`seen_from_above`): wound the mirror way (left and right
            swapped), crossed, or with corners on one point. Every camera of the carrier and
            of the transfer protocol is above the deck (0.3-2.0 m, the deck's top 0.23 m), but
            the check is exact only for an undistorted image: a wide lens's barrel distortion
            can bend or cross the corner polygon of a true UGV (5 of 2,978 renderer views), so
            it is off by default (opt in for a rectified or narrow-lens camera).
        duplicate_radius: a quad at least 3 of whose corners (all, if it has fewer) lie within
            this (grid px) of corners of a better-scoring quad, whatever their channels, is the
            same UGV read with other corner identities (front and rear swapped, a rotation) and
            is dropped; 0 keeps every quad.
        stride: input pixels per grid pixel (for the OpenPose sample-count rule only).
    """

    def __init__(self, peak_threshold: float = 0.4, smooth_sigma: float = 1.0,
                 nms_radius: float = 2.0,
                 refine_radius: int = 2, refine_floor: float = 0.5, max_peaks: int = 20,
                 paf_threshold: float = 0.05, samples_per_edge: int | None = 10,
                 min_sample_fraction: float = 0.5, min_edge_length: float = 0.25,
                 length_prior: float = 0.5, min_corners: int = 2,
                 complete_threshold: float | None = 0.5, complete_search: float = 0.6,
                 complete_heat_weight: float = 2.0, min_quad_score: float = 0.3,
                 duplicate_radius: float = 1.0, top_view_only: bool = False,
                 stride: int = 8) -> None:
        if not 0.0 < peak_threshold < 1.0:
            raise ValueError(f"peak_threshold must be in (0, 1), got {peak_threshold}")
        if nms_radius < 0 or refine_radius < 0 or max_peaks < 1:
            raise ValueError("nms_radius, refine_radius must be >= 0 and max_peaks >= 1")
        if samples_per_edge is not None and samples_per_edge < 2:
            raise ValueError(f"samples_per_edge must be >= 2 or None, got {samples_per_edge}")
        if not 0.0 <= min_sample_fraction < 1.0:
            raise ValueError(f"min_sample_fraction must be in [0, 1), got {min_sample_fraction}")
        if not 1 <= min_corners <= 4:
            raise ValueError(f"min_corners must be 1..4, got {min_corners}")
        if not duplicate_radius >= 0:
            raise ValueError(f"duplicate_radius must be >= 0, got {duplicate_radius}")
        if not (0.0 <= complete_search <= 1.0 and complete_heat_weight >= 0.0):
            raise ValueError(f"complete_search must be in [0, 1] and complete_heat_weight >= 0, "
                             f"got {complete_search}, {complete_heat_weight}")
        self.peak_threshold = float(peak_threshold)
        self.smooth_sigma = float(smooth_sigma)
        self.nms_radius = float(nms_radius)
        self.refine_radius = int(refine_radius)
        self.refine_floor = float(refine_floor)
        self.max_peaks = int(max_peaks)
        self.paf_threshold = float(paf_threshold)
        self.samples_per_edge = samples_per_edge
        self.min_sample_fraction = float(min_sample_fraction)
        self.min_edge_length = float(min_edge_length)
        self.length_prior = float(length_prior)
        self.min_corners = int(min_corners)
        self.complete_threshold = complete_threshold
        self.complete_search = float(complete_search)
        self.complete_heat_weight = float(complete_heat_weight)
        self.min_quad_score = float(min_quad_score)
        self.duplicate_radius = float(duplicate_radius)
        if not isinstance(top_view_only, bool):
            raise ValueError(f"top_view_only must be true or false, got {top_view_only!r}")
        self.top_view_only = top_view_only
        self.stride = int(stride)

    def params(self) -> dict[str, float | int | bool | None]:
        """The thresholds, for logs and reports."""
        return {k: v for k, v in vars(self).items()}

    # ----------------------------------------------------------------------------- pipeline
    def __call__(self, heatmaps: np.ndarray, pafs: np.ndarray) -> list[UgvDetection]:
        """UGVs in grid coordinates, best first, from (>=4, h, w) heatmaps and (8, h, w) PAFs."""
        heatmaps, pafs = self.check_maps(heatmaps, pafs)
        peaks = self.find_peaks(heatmaps)
        peaks = self.refine_peaks(heatmaps, peaks)
        candidates = [self.score_edges(pafs, peaks, e) for e in range(len(EDGES))]
        connections = [self.assign_edges(e, c) for e, c in enumerate(candidates)]
        groups = self.build_quads(peaks, connections)
        quads = self.complete_quads(heatmaps, pafs, peaks, groups)
        return self.drop_duplicates(sorted(quads, key=lambda d: -d.score))

    # ----------------------------------------------------------------------------- steps
    @staticmethod
    def check_maps(heatmaps: np.ndarray, pafs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Validate shapes and values; return float64 views."""
        hm = np.asarray(heatmaps)
        pf = np.asarray(pafs)
        if hm.ndim != 3 or hm.shape[0] < N_CORNERS:
            raise AssemblyError(f"heatmaps must be (5, h, w) (at least 4 corner channels), "
                                f"got shape {hm.shape}")
        if pf.ndim != 3 or pf.shape[0] != 2 * len(EDGES):
            raise AssemblyError(f"pafs must be (8, h, w), got shape {pf.shape}")
        if hm.shape[1:] != pf.shape[1:]:
            raise AssemblyError(f"heatmaps {hm.shape} and pafs {pf.shape} differ in size")
        if hm.shape[1] < 2 or hm.shape[2] < 2:
            raise AssemblyError(f"maps too small: {hm.shape}")
        if not (np.all(np.isfinite(hm[:N_CORNERS])) and np.all(np.isfinite(pf))):
            raise AssemblyError("heatmaps or pafs contain NaN or inf")
        return hm.astype(np.float64, copy=False), pf.astype(np.float64, copy=False)

    def find_peaks(self, heatmaps: np.ndarray) -> list[np.ndarray]:
        """Per corner type, (n, 3) [x, y, score] integer local maxima above ``peak_threshold``.

        A pixel is a candidate when no 8-neighbour of the smoothed map is larger and its raw
        value exceeds the threshold; candidates are then suppressed greedily (best smoothed value
        first) within ``nms_radius``. The score is the raw heatmap value.
        """
        out = []
        for c in range(N_CORNERS):
            raw = heatmaps[c]
            h = gaussian_smooth(raw, self.smooth_sigma)
            padded = np.pad(h, 1, mode="constant", constant_values=-np.inf)
            hh, ww = h.shape
            neigh = np.max(np.stack([padded[dy:dy + hh, dx:dx + ww]
                                     for dy in range(3) for dx in range(3)
                                     if not (dy == 1 and dx == 1)]), axis=0)
            ys, xs = np.nonzero((h >= neigh) & (raw > self.peak_threshold))
            scores = raw[ys, xs]
            order = np.argsort(-h[ys, xs], kind="stable")
            kept: list[tuple[float, float, float]] = []
            r2 = self.nms_radius ** 2
            for k in order:
                x, y = float(xs[k]), float(ys[k])
                if all((x - kx) ** 2 + (y - ky) ** 2 > r2 for kx, ky, _ in kept):
                    kept.append((x, y, float(scores[k])))
                    if len(kept) >= self.max_peaks:
                        break
            out.append(np.array(kept, dtype=np.float64).reshape(-1, 3))
        return out

    def refine_peaks(self, heatmaps: np.ndarray, peaks: list[np.ndarray]) -> list[np.ndarray]:
        """Sub-pixel positions: weighted centroid in a (2r+1)^2 window, weights h - floor * peak.

        Two passes, the second centred on the first's result, so that a flat plateau (the
        circle-mask training target) ends at its centre. The score stays the peak's value.
        """
        r = self.refine_radius
        out = []
        for c, pk in enumerate(peaks):
            h = heatmaps[c]
            hh, ww = h.shape
            refined = pk.copy()
            if r == 0:
                out.append(refined)
                continue
            for n, (x, y, s) in enumerate(pk):
                cx, cy = x, y
                for _ in range(2):
                    ix, iy = int(round(cx)), int(round(cy))
                    x0, x1 = max(ix - r, 0), min(ix + r + 1, ww)
                    y0, y1 = max(iy - r, 0), min(iy + r + 1, hh)
                    win = h[y0:y1, x0:x1]
                    wts = np.maximum(win - self.refine_floor * s, 0.0)
                    total = wts.sum()
                    if total <= 0:
                        break
                    cx = float(wts.sum(axis=0) @ np.arange(x0, x1) / total)
                    cy = float(wts.sum(axis=1) @ np.arange(y0, y1) / total)
                refined[n, 0], refined[n, 1] = cx, cy
            out.append(refined)
        return out

    def _n_samples(self, length_grid: np.ndarray) -> np.ndarray:
        if self.samples_per_edge is not None:
            return np.full(length_grid.shape, self.samples_per_edge, dtype=np.intp)
        return np.clip(np.round(np.sqrt(5.0 * length_grid * self.stride)), 5, 25).astype(np.intp)

    def score_edges(self, pafs: np.ndarray, peaks: list[np.ndarray], edge: int) -> np.ndarray:
        """Valid candidates of one edge as (k, 3) [a, b, score], all peak pairs scored at once.

        score = mean over samples of <PAF, unit(b - a)> + the length prior; a candidate is valid
        when more than ``min_sample_fraction`` of its samples exceed ``paf_threshold``, the score
        is positive and the edge is at least ``min_edge_length`` long.
        """
        i, j = EDGES[edge]
        pa, pb = peaks[i], peaks[j]
        if len(pa) == 0 or len(pb) == 0:
            return np.zeros((0, 3))
        ia, ib = np.meshgrid(np.arange(len(pa)), np.arange(len(pb)), indexing="ij")
        ia, ib = ia.ravel(), ib.ravel()
        a, b = pa[ia, :2], pb[ib, :2]
        d = b - a
        length = np.hypot(d[:, 0], d[:, 1])
        ok = length >= max(self.min_edge_length, 1e-9)
        unit = d / np.maximum(length, 1e-9)[:, None]
        n = self._n_samples(length)
        n_max = int(n.max())
        # (P, n_max) sample fractions; samples past a pair's own count are masked out.
        k = np.arange(n_max)[None, :]
        t = k / np.maximum(n[:, None] - 1, 1)
        valid_sample = k < n[:, None]
        t = np.where(valid_sample, t, 0.0)
        dots = np.where(valid_sample, self._paf_dots(pafs, edge, a, d, unit, t), 0.0)
        mean = dots.sum(axis=1) / n
        frac = ((dots > self.paf_threshold) & valid_sample).sum(axis=1) / n
        map_h = pafs.shape[1]
        prior = np.minimum(self.length_prior * map_h / np.maximum(length, 1e-9) - 1.0, 0.0)
        score = mean + prior
        keep = ok & (frac > self.min_sample_fraction) & (score > 0)
        return np.column_stack([ia[keep], ib[keep], score[keep]]).astype(np.float64)

    @staticmethod
    def assign_edges(edge: int, candidates: np.ndarray) -> list[Connection]:
        """Greedy bipartite matching: best score first, each peak used at most once per edge."""
        used_a: set[int] = set()
        used_b: set[int] = set()
        out: list[Connection] = []
        for a, b, s in candidates[np.argsort(-candidates[:, 2], kind="stable")]:
            a, b = int(a), int(b)
            if a in used_a or b in used_b:
                continue
            used_a.add(a)
            used_b.add(b)
            out.append(Connection(edge=edge, a=a, b=b, score=float(s)))
        return out

    @staticmethod
    def build_quads(peaks: list[np.ndarray], connections: list[list[Connection]]) -> list[_Group]:
        """Join connections into quads along the cycle k1-k2-k3-k4-k1.

        A connection extends the group that already holds one of its peaks, closes a group that
        holds both, merges two groups with disjoint corner slots, or starts a new group; a
        connection that would give a slot two different peaks is dropped. Corners that end in no
        group (no PAF support) are thereby dropped.
        """
        groups: list[_Group] = []

        def find(slot: int, peak: int) -> _Group | None:
            for g in groups:
                if g.peaks[slot] == peak:
                    return g
            return None

        for conns in connections:
            for con in conns:
                i, j = EDGES[con.edge]
                ga, gb = find(i, con.a), find(j, con.b)
                if ga is None and gb is None:
                    g = _Group(peaks=np.full(N_CORNERS, -1, dtype=np.intp),
                               edge_scores=np.full(len(EDGES), np.nan))
                    g.peaks[i], g.peaks[j] = con.a, con.b
                    g.edge_scores[con.edge] = con.score
                    groups.append(g)
                elif gb is None:
                    if ga.peaks[j] == -1:
                        ga.peaks[j] = con.b
                        ga.edge_scores[con.edge] = con.score
                elif ga is None:
                    if gb.peaks[i] == -1:
                        gb.peaks[i] = con.a
                        gb.edge_scores[con.edge] = con.score
                elif ga is gb:
                    ga.edge_scores[con.edge] = con.score
                elif not np.any((ga.peaks >= 0) & (gb.peaks >= 0)):
                    ga.peaks = np.where(ga.peaks >= 0, ga.peaks, gb.peaks)
                    ga.edge_scores = np.where(np.isnan(ga.edge_scores), gb.edge_scores,
                                              ga.edge_scores)
                    ga.edge_scores[con.edge] = con.score
                    groups[:] = [g for g in groups if g is not gb]
        return groups

    def complete_quads(self, heatmaps: np.ndarray, pafs: np.ndarray, peaks: list[np.ndarray],
                       groups: list[_Group]) -> list[UgvDetection]:
        """Groups -> UgvDetection (grid coordinates), 3-corner quads completed
        (:meth:`infer_corner`).

        Overall score = (sum of corner scores + sum of valid edge scores) / 8: about 1 for a
        clean 4-corner UGV, at most 3/8 for a 2-corner one. An inferred corner's score is the
        heatmap value at its position (0 outside the map).
        """
        out = []
        h, w = heatmaps.shape[1:]
        for g in groups:
            present = g.peaks >= 0
            if present.sum() < self.min_corners:
                continue
            corners = np.full((N_CORNERS, 2), np.nan)
            scores = np.zeros(N_CORNERS)
            for c in np.nonzero(present)[0]:
                corners[c] = peaks[c][g.peaks[c], :2]
                scores[c] = peaks[c][g.peaks[c], 2]
            inferred = np.zeros(N_CORNERS, dtype=bool)
            score = (scores.sum() + np.nansum(g.edge_scores)) / 8.0
            if (self.complete_threshold is not None and present.sum() == 3
                    and scores[present].min() >= self.complete_threshold):
                m = int(np.nonzero(~present)[0][0])
                corners[m] = self.infer_corner(heatmaps, pafs, corners, m)
                x, y = corners[m]
                inside = 0 <= x <= w - 1 and 0 <= y <= h - 1
                scores[m] = float(np.clip(bilinear(heatmaps[m], x, y), 0, 1)) if inside else 0.0
                present = present.copy()
                present[m] = True
                inferred[m] = True
            if score < self.min_quad_score:
                continue
            if self.top_view_only and not seen_from_above(corners[present]):
                continue
            out.append(UgvDetection(corners=corners, present=present, inferred=inferred,
                                    scores=scores, score=float(score)))
        return out

    def infer_corner(self, heatmaps: np.ndarray, pafs: np.ndarray, corners: np.ndarray,
                     m: int) -> np.ndarray:
        """Corner ``m`` (grid px) of a quad whose other three ``corners`` are known: the
        parallelogram's point, moved to where the PAFs of the two missing edges (k_prev -> k_m,
        k_m -> k_next) run (``complete_search``).

        A candidate's score is the two edges' PAF line integrals over their parts on the map
        (mean <PAF, unit edge> times the length, grid px: a mean alone would favour short
        edges ending where the field is strongest, near the known corners) plus
        ``complete_heat_weight`` times channel m's heatmap at it. Candidates lie on a grid of
        17 x 17 points over the search disc, then on finer grids around the best, down to 0.25
        grid px; ties go to the point nearest the parallelogram's.
        """
        prev, nxt, opp = (m - 1) % 4, (m + 1) % 4, (m + 2) % 4
        guess = corners[prev] + corners[nxt] - corners[opp]
        radius = self.complete_search * min(np.hypot(*(guess - corners[prev])),
                                            np.hypot(*(guess - corners[nxt])))
        if radius <= 0.25:
            return guess
        best, support = guess, 0.0
        half, pitch = radius, max(0.25, radius / 8.0)
        while True:
            offsets = np.arange(-half, half + 1e-9, pitch)
            gx, gy = np.meshgrid(offsets, offsets)
            inside = gx ** 2 + gy ** 2 <= half * half
            cand = best + np.column_stack([gx[inside], gy[inside]])
            mean_in, len_in = self._line_support(pafs, prev,
                                                 np.broadcast_to(corners[prev], cand.shape), cand)
            mean_out, len_out = self._line_support(pafs, m, cand,
                                                   np.broadcast_to(corners[nxt], cand.shape))
            score = (mean_in * len_in + mean_out * len_out
                     + self.complete_heat_weight * bilinear(heatmaps[m], cand[:, 0], cand[:, 1])
                     - 1e-3 * np.hypot(*(cand - guess).T) / radius)
            i = int(np.argmax(score))
            best, support = cand[i], min(mean_in[i], mean_out[i])
            if pitch <= 0.25:
                break
            half, pitch = pitch, max(0.25, pitch / 3.0)
        return best if support > self.paf_threshold else guess

    def _line_support(self, pafs: np.ndarray, edge: int, a: np.ndarray, b: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray]:
        """For segments a (P, 2) -> b (P, 2), grid px, clipped to the map: the mean <PAF of
        ``edge``, unit(b - a)> over ``samples_per_edge`` points (10 when None) of the part on
        the map, and that part's length (both (P,); 0 for a segment wholly off the map).

        A segment running off the map (a UGV cut by the image border) is judged by its part on
        the map alone: the field beyond is unknown, and the map's border values repeated there
        would reward a point the more the further out it lies."""
        d = b - a
        length = np.hypot(d[:, 0], d[:, 1])
        unit = d / np.maximum(length, 1e-9)[:, None]
        t0, t1 = self._clip_to_map(a, d, pafs.shape[1:])
        on = t1 > t0
        frac = np.linspace(0.0, 1.0, self.samples_per_edge or 10)[None, :]
        t = t0[:, None] + frac * np.where(on, t1 - t0, 0.0)[:, None]
        mean = np.where(on, self._paf_dots(pafs, edge, a, d, unit, t).mean(axis=1), 0.0)
        return mean, np.where(on, (t1 - t0) * length, 0.0)

    @staticmethod
    def _clip_to_map(a: np.ndarray, d: np.ndarray, hw: tuple[int, int]
                     ) -> tuple[np.ndarray, np.ndarray]:
        """The parameter range [t0, t1] of the segments a + t d, t in [0, 1] (a, d (P, 2) grid
        px), that lies on a map of ``hw`` = (h, w) grid px (Liang-Barsky); t1 <= t0 where none
        does."""
        t0, t1 = np.zeros(len(a)), np.ones(len(a))
        for k, size in ((0, hw[1]), (1, hw[0])):
            dk = d[:, k]
            with np.errstate(divide="ignore", invalid="ignore"):
                lo = (0.0 - a[:, k]) / dk
                hi = (size - 1.0 - a[:, k]) / dk
            moving = np.abs(dk) > 1e-12
            enter = np.where(moving, np.minimum(lo, hi), -np.inf)
            leave = np.where(moving, np.maximum(lo, hi), np.inf)
            still_off = ~moving & ((a[:, k] < 0) | (a[:, k] > size - 1))
            t0 = np.maximum(t0, enter)
            t1 = np.where(still_off, -1.0, np.minimum(t1, leave))
        return t0, t1

    @staticmethod
    def _paf_dots(pafs: np.ndarray, edge: int, a: np.ndarray, d: np.ndarray, unit: np.ndarray,
                  t: np.ndarray) -> np.ndarray:
        """(P, n) <PAF of ``edge``, unit> at the points a + t d of P segments (a, d, unit
        (P, 2) grid px; t (P or 1, n) fractions along each segment)."""
        px, py = a[:, 0:1] + t * d[:, 0:1], a[:, 1:2] + t * d[:, 1:2]
        return (bilinear(pafs[2 * edge], px, py) * unit[:, 0:1]
                + bilinear(pafs[2 * edge + 1], px, py) * unit[:, 1:2])

    def drop_duplicates(self, quads: list[UgvDetection]) -> list[UgvDetection]:
        """Keep, best first, the quads that are not the same UGV as a better one: two quads are
        one UGV when at least 3 corners of the worse (all of them, if it has fewer) lie within
        ``duplicate_radius`` grid px of corners of the better, in any channel (a corner channel
        ambiguity, e.g. front and rear, yields the same four points in another order)."""
        if self.duplicate_radius <= 0:
            return quads
        kept: list[UgvDetection] = []
        for q in quads:
            mine = q.corners[q.present]
            need = min(3, len(mine))
            if not any(self._shared_corners(mine, k.corners[k.present]) >= need for k in kept):
                kept.append(q)
        return kept

    def _shared_corners(self, mine: np.ndarray, theirs: np.ndarray) -> int:
        """How many of the points ``mine`` (n, 2) lie within ``duplicate_radius`` of a point of
        ``theirs`` (m, 2), grid px."""
        if not len(mine) or not len(theirs):
            return 0
        d = np.hypot(*(mine[:, None, :] - theirs[None, :, :]).transpose(2, 0, 1))
        return int(np.sum(d.min(axis=1) <= self.duplicate_radius))
