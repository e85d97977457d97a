"""QuadAssembler on constructed heatmaps and PAFs: each step and the whole pipeline."""

from __future__ import annotations

import numpy as np
import pytest

from recovery.geometry import EDGES
from recovery.keypoints.assembly import AssemblyError, QuadAssembler, bilinear, seen_from_above

from .synth import QUAD_A, QUAD_B, add_corner, add_edge, add_ugv, blank_maps


def _match(det, quad, tol=0.15):
    return np.allclose(det.corners, quad, atol=tol)


def test_clean_ugv_found_with_subpixel_corners():
    hm, pafs = blank_maps()
    quad = QUAD_A + np.array([[0.3, -0.2], [0.4, 0.1], [-0.25, 0.35], [0.1, 0.45]])
    add_ugv(hm, pafs, quad)
    dets = QuadAssembler()(hm, pafs)
    assert len(dets) == 1
    d = dets[0]
    assert d.present.all() and not d.inferred.any()
    # Sub-pixel: better than the 0.5 px of integer peaks.
    assert np.abs(d.corners - quad).max() < 0.15
    assert d.score > 0.8
    assert np.all(d.scores > 0.8)


def test_find_peaks_nms_and_threshold():
    hm, _ = blank_maps()
    add_corner(hm, 0, 10, 10, peak=0.9)
    add_corner(hm, 0, 11, 10, peak=0.5)  # within nms_radius of a better one: suppressed
    add_corner(hm, 0, 40, 20, peak=0.2)  # below peak_threshold
    add_corner(hm, 0, 60, 30, peak=0.6)
    peaks = QuadAssembler(peak_threshold=0.3, nms_radius=2.0).find_peaks(hm)
    assert peaks[0].shape == (2, 3)
    assert tuple(peaks[0][0, :2]) == (10.0, 10.0) and tuple(peaks[0][1, :2]) == (60.0, 30.0)
    assert all(len(p) == 0 for p in peaks[1:])


def test_refine_plateau_ends_at_centre():
    hm, _ = blank_maps()
    hm[1, 20:23, 30:34] = 1.0  # flat 3 x 4 plateau, centre (31.5, 21)
    asm = QuadAssembler()
    refined = asm.refine_peaks(hm, asm.find_peaks(hm))
    assert refined[1].shape == (1, 3)
    assert refined[1][0, 0] == pytest.approx(31.5, abs=0.05)
    assert refined[1][0, 1] == pytest.approx(21.0, abs=0.05)


def test_false_corner_without_paf_support_is_dropped():
    hm, pafs = blank_maps()
    add_ugv(hm, pafs, QUAD_A)
    add_corner(hm, 0, 70, 40, peak=0.95)  # a confident k1 elsewhere, no PAF towards it
    add_corner(hm, 2, 8, 40, peak=0.9)
    asm = QuadAssembler()
    peaks = asm.find_peaks(hm)
    assert len(peaks[0]) == 2 and len(peaks[2]) == 2
    dets = asm(hm, pafs)
    assert len(dets) == 1 and _match(dets[0], QUAD_A)


def test_score_edges_rejects_wrong_direction():
    hm, pafs = blank_maps()
    add_ugv(hm, pafs, QUAD_A)
    pafs[0:2] *= -1  # edge k1->k2 now points k2->k1
    asm = QuadAssembler()
    peaks = asm.refine_peaks(hm, asm.find_peaks(hm))
    assert len(asm.score_edges(pafs, peaks, 0)) == 0
    assert len(asm.score_edges(pafs, peaks, 1)) == 1


def test_two_ugvs_kept_apart():
    hm, pafs = blank_maps()
    add_ugv(hm, pafs, QUAD_A)
    add_ugv(hm, pafs, QUAD_B, peak=0.8)
    dets = QuadAssembler()(hm, pafs)
    assert len(dets) == 2
    assert _match(dets[0], QUAD_A) and _match(dets[1], QUAD_B)
    assert dets[0].score > dets[1].score


@pytest.mark.parametrize("missing", [0, 1, 2, 3])
def test_three_corner_ugv_completed_by_parallelogram(missing):
    hm, pafs = blank_maps()
    vis = [1, 1, 1, 1]
    vis[missing] = 0
    add_ugv(hm, pafs, QUAD_A, visible=vis)
    d = QuadAssembler(complete_threshold=0.5)(hm, pafs)
    assert len(d) == 1
    d = d[0]
    assert d.present.all()
    assert d.inferred.tolist() == [c == missing for c in range(4)]
    assert d.visible_mask().sum() == 3
    prev, nxt, opp = (missing - 1) % 4, (missing + 1) % 4, (missing + 2) % 4
    expect = QUAD_A[prev] + QUAD_A[nxt] - QUAD_A[opp]
    assert np.allclose(d.corners[missing], expect, atol=0.3)
    keep = [c for c in range(4) if c != missing]
    assert np.allclose(d.corners[keep], QUAD_A[keep], atol=0.15)


def test_three_corner_ugv_not_completed_when_unsure():
    hm, pafs = blank_maps()
    add_ugv(hm, pafs, QUAD_A, visible=(1, 1, 1, 0), peak=0.45)
    d = QuadAssembler(complete_threshold=0.5)(hm, pafs)
    assert len(d) == 1
    assert d[0].present.tolist() == [True, True, True, False]
    assert not d[0].inferred.any()
    assert np.isnan(d[0].corners[3]).all() and d[0].scores[3] == 0


def test_two_corner_partial_kept_and_min_corners():
    hm, pafs = blank_maps()
    add_ugv(hm, pafs, QUAD_A, visible=(0, 1, 1, 0))
    d = QuadAssembler()(hm, pafs)
    assert len(d) == 1 and d[0].present.tolist() == [False, True, True, False]
    assert d[0].score <= 3 / 8 + 1e-6
    assert QuadAssembler(min_corners=3)(hm, pafs) == []


def test_empty_maps_give_nothing():
    hm, pafs = blank_maps()
    assert QuadAssembler()(hm, pafs) == []
    hm[:4] = 0.1  # uniform low confidence
    assert QuadAssembler()(hm, pafs) == []


def test_openpose_sample_rule_and_length_prior():
    hm, pafs = blank_maps()
    add_ugv(hm, pafs, QUAD_A)
    assert len(QuadAssembler(samples_per_edge=None)(hm, pafs)) == 1
    # The prior penalises edges longer than length_prior * map height: a lower score.
    plain = QuadAssembler()(hm, pafs)[0].score
    assert QuadAssembler(length_prior=0.2)(hm, pafs)[0].score < plain - 0.1


def test_bad_maps_raise():
    hm, pafs = blank_maps()
    asm = QuadAssembler()
    with pytest.raises(AssemblyError, match="pafs must be"):
        asm(hm, pafs[:6])
    with pytest.raises(AssemblyError, match="heatmaps must be"):
        asm(hm[:3], pafs)
    with pytest.raises(AssemblyError, match="differ"):
        asm(hm[:, :20], pafs)
    bad = hm.copy()
    bad[0, 3, 3] = np.nan
    with pytest.raises(AssemblyError, match="NaN"):
        asm(bad, pafs)
    with pytest.raises(ValueError, match="peak_threshold"):
        QuadAssembler(peak_threshold=1.5)


def test_bilinear_matches_linear_function():
    gy, gx = np.mgrid[0:10, 0:12].astype(float)
    grid = 2 * gx + 3 * gy
    x, y = np.array([0.0, 3.25, 10.9, 11.0]), np.array([0.0, 4.5, 8.1, 9.0])
    assert np.allclose(bilinear(grid, x, y), 2 * x + 3 * y)


def test_add_edge_helper_sanity():
    _, pafs = blank_maps()
    add_edge(pafs, 0, np.array([10.0, 10.0]), np.array([20.0, 10.0]))
    assert pafs[0, 10, 15] == pytest.approx(1.0) and pafs[1, 10, 15] == pytest.approx(0.0)


def test_one_ugv_read_twice_with_other_identities_is_one_detection():
    """Peaks of two corner channels on each corner (front and rear read both ways) group into
    the same four points twice; the worse reading is dropped, a neighbour sharing an edge is
    not."""
    hm, pafs = blank_maps()
    add_ugv(hm, pafs, QUAD_A)
    add_ugv(hm, pafs, np.roll(QUAD_A, 2, axis=0), peak=0.8)       # k1 on k3, k2 on k4, ...
    assert len(QuadAssembler(duplicate_radius=0)(hm, pafs)) == 2
    dets = QuadAssembler()(hm, pafs)
    assert len(dets) == 1 and _match(dets[0], QUAD_A)
    hm, pafs = blank_maps()
    add_ugv(hm, pafs, QUAD_A)
    # a second UGV beside it, its k1-k2 edge on QUAD_A's k4-k3 edge: 2 shared corners
    beside = np.array([QUAD_A[3], QUAD_A[2], QUAD_A[2] + [18.0, 0.0], QUAD_A[3] + [18.0, 0.0]])
    add_ugv(hm, pafs, beside, peak=0.8)
    assert len(QuadAssembler()(hm, pafs)) == 2
    with pytest.raises(ValueError, match="duplicate_radius"):
        QuadAssembler(duplicate_radius=-1.0)


#: A top face under perspective (grid px): the far edge k2 -> k3 shorter than the near k4 -> k1.
TRAPEZOID = np.array([[54.0, 32.0], [53.0, 14.0], [31.0, 14.0], [28.0, 32.0]])


def _trapezoid_without(missing: int):
    """Maps of TRAPEZOID whose corner ``missing`` has no heatmap peak, all 4 PAF edges drawn
    (the network sees the edges run into a corner it does not peak)."""
    hm, pafs = blank_maps()
    vis = [1, 1, 1, 1]
    vis[missing] = 0
    add_ugv(hm, pafs, TRAPEZOID, visible=vis)
    for e, (i, j) in enumerate(EDGES):
        if missing in (i, j):
            add_edge(pafs, e, TRAPEZOID[i], TRAPEZOID[j])
    return hm, pafs


@pytest.mark.parametrize("missing", [0, 1, 2, 3])
def test_three_corner_ugv_under_perspective_completed_where_its_pafs_run(missing):
    """The parallelogram puts the missing corner of a foreshortened top face 4 grid px off; the
    PAF search finds it where the two missing edges' fields meet."""
    hm, pafs = _trapezoid_without(missing)
    prev, nxt, opp = (missing - 1) % 4, (missing + 1) % 4, (missing + 2) % 4
    parallelogram = TRAPEZOID[prev] + TRAPEZOID[nxt] - TRAPEZOID[opp]
    assert np.hypot(*(parallelogram - TRAPEZOID[missing])) > 3.5
    d = QuadAssembler(complete_threshold=0.5)(hm, pafs)
    assert len(d) == 1 and d[0].inferred.tolist() == [c == missing for c in range(4)]
    assert np.hypot(*(d[0].corners[missing] - TRAPEZOID[missing])) < 0.6


def test_completion_search_off_keeps_the_parallelogram():
    hm, pafs = _trapezoid_without(2)
    d = QuadAssembler(complete_threshold=0.5, complete_search=0.0)(hm, pafs)
    assert np.allclose(d[0].corners[2], TRAPEZOID[1] + TRAPEZOID[3] - TRAPEZOID[0])


def test_completion_search_without_paf_support_keeps_the_parallelogram():
    """Nothing to follow (no PAF on the missing edges): the parallelogram's point, not the
    search disc's first candidate."""
    hm, pafs = blank_maps()
    add_ugv(hm, pafs, TRAPEZOID, visible=(1, 1, 0, 1))
    d = QuadAssembler(complete_threshold=0.5)(hm, pafs)
    assert np.allclose(d[0].corners[2], TRAPEZOID[1] + TRAPEZOID[3] - TRAPEZOID[0])


#: A top face whose k1 pokes out of the map's left border (grid px; the far corner k3 nearer its
#: neighbours than a parallelogram puts it), shifted left by the parametrised amount.
DIAMOND = np.array([[-4.0, 22.0], [12.0, 37.0], [26.0, 22.0], [12.0, 9.0]])


@pytest.mark.parametrize("out_by", [0.0, 2.0, 6.0])
def test_corner_cut_by_the_border_completed_where_its_pafs_leave_the_map(out_by):
    """The two missing edges run off the map; judged by their parts on the map, the search
    puts k1 near where they meet outside it (the border's values repeated beyond the map
    would pull it further out the further out it lies: 6.6 grid px off at 10 px out)."""
    quad = DIAMOND - [out_by, 0.0]
    hm, pafs = blank_maps()
    add_ugv(hm, pafs, quad, visible=(0, 1, 1, 1))
    add_edge(pafs, 3, quad[3], quad[0])
    add_edge(pafs, 0, quad[0], quad[1])
    d = QuadAssembler(complete_threshold=0.2)(hm, pafs)
    assert len(d) == 1 and d[0].inferred.tolist() == [True, False, False, False]
    assert np.hypot(*(d[0].corners[0] - quad[0])) < 1.5
    parallelogram = quad[1] + quad[3] - quad[2]
    assert np.hypot(*(parallelogram - quad[0])) > 2.5


def test_line_support_counts_only_the_part_on_the_map():
    _, pafs = blank_maps(h=10, w=20)
    pafs[0] = 1.0                                     # edge 0's field: +x everywhere on the map
    a = np.array([[-10.0, 5.0], [5.0, 5.0], [-5.0, -5.0]])
    b = np.array([[9.0, 5.0], [25.0, 5.0], [-1.0, -1.0]])
    mean, length = QuadAssembler(samples_per_edge=5)._line_support(pafs, 0, a, b)
    assert np.allclose(mean, [1.0, 1.0, 0.0])
    assert np.allclose(length, [9.0, 14.0, 0.0])      # x 0..9, x 5..19, wholly off the map


@pytest.mark.parametrize("kwargs", [{"complete_search": -0.1}, {"complete_search": 1.5},
                                    {"complete_heat_weight": -1.0}])
def test_completion_search_arguments_checked(kwargs):
    with pytest.raises(ValueError, match="complete_search"):
        QuadAssembler(**kwargs)


def test_a_mirror_or_crossed_reading_is_no_ugv_unless_the_camera_may_be_below():
    """A camera above the deck never sees the top face wound clockwise (left and right
    swapped) or crossed; with ``top_view_only`` (opt-in) such a reading is dropped."""
    mirror = QUAD_A[[3, 2, 1, 0]]
    crossed = QUAD_A[[0, 1, 3, 2]]
    for quad, vis in ((mirror, (1, 1, 1, 1)), (crossed, (1, 1, 1, 1)), (mirror, (1, 1, 1, 0)),
                      (mirror, (0, 1, 1, 1))):
        hm, pafs = blank_maps()
        add_ugv(hm, pafs, quad, visible=vis)
        assert QuadAssembler(complete_threshold=None, top_view_only=True)(hm, pafs) == []
        with pytest.raises(ValueError, match="top_view_only"):
            QuadAssembler(top_view_only="false")
        kept = QuadAssembler(complete_threshold=None, top_view_only=False)(hm, pafs)
        assert len(kept) == 1 and np.allclose(kept[0].corners[kept[0].present],
                                              quad[np.array(vis, bool)], atol=0.15)
    hm, pafs = blank_maps()
    add_ugv(hm, pafs, QUAD_A, visible=(1, 1, 0, 0))     # two corners: nothing to judge
    assert len(QuadAssembler(top_view_only=True)(hm, pafs)) == 1


def test_seen_from_above_takes_a_lens_bent_quad_and_refuses_crossed_or_mirror_ones():
    """k3 on the line k2 -> k4, then pulled inward: a bent-in corner is what a wide lens makes
    of a near one, and passes; crossed, mirror-wound or coinciding readings do not."""
    k1, k2, k4 = np.array([0.0, 0.0]), np.array([0.0, 4.0]), np.array([10.0, 0.0])
    inward = np.array([-4.0, -10.0]) / np.hypot(4.0, 10.0)
    half = np.hypot(*(k4 - k2)) / 2

    def with_fold(deg: float) -> np.ndarray:
        k3 = (k2 + k4) / 2 + inward * half * np.tan(np.radians(deg / 2))
        return np.array([k1, k2, k3, k4])

    for deg in (0.0, 4.0, 20.0):
        assert seen_from_above(with_fold(deg)), deg
    # a low-mount renderer view through a strong barrel lens: k3 bent in by 32 deg
    lens = np.array([[395.3, 126.9], [493.5, 341.0], [525.8, 240.4], [625.1, 155.8]])
    assert seen_from_above(lens)
    square = np.array([k1, k2, [10.0, 4.0], k4])
    assert not seen_from_above(square[[0, 2, 1, 3]])                      # crossed
    assert not seen_from_above(square[[3, 2, 1, 0]])                      # wound the other way
    assert not seen_from_above(with_fold(0.0)[[3, 2, 1, 0]])
    assert not seen_from_above(np.array([k1, k1, k4]))                   # two corners coincide
    assert not seen_from_above(np.array([k1, [np.nan, np.nan], k4]))     # pass present ones
    assert seen_from_above(np.array([k1, k4]))                           # two: nothing to judge
