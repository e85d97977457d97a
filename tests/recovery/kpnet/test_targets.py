"""Targets on hand-made annotations: circle radius, PAF width and direction, background."""

from __future__ import annotations

import numpy as np
import pytest

from recovery.kpnet.targets import TargetSpec, make_targets, output_size


def _one(corners, spec, hw=(45, 80), heat=None, known=None):
    heat = np.ones(4, bool) if heat is None else np.asarray(heat)
    known = heat if known is None else np.asarray(known)
    return make_targets([np.asarray(corners, float)], [heat], [known], hw, spec)


SQUARE = [[100.5, 100.5], [100.5, 260.5], [300.5, 260.5], [300.5, 100.5]]


def test_circle_mask_area_and_radius():
    spec = TargetSpec(radius=12.0, supersample=8)
    hm, _ = _one(SQUARE, spec)
    # disc area in input px = sum of cell shares x 64 px per cell
    area = hm[0].sum() * 64
    assert area == pytest.approx(np.pi * 12 ** 2, rel=0.03)
    # nothing beyond the radius (cell fully outside the disc is 0)
    ys, xs = np.nonzero(hm[0] > 0)
    cx, cy = (xs + 0.5) * 8 - 0.5, (ys + 0.5) * 8 - 0.5
    assert np.all(np.hypot(cx - 100.5, cy - 100.5) <= 12 + 8 * np.sqrt(2) / 2 + 1e-6)
    # a wider radius covers more
    hm2, _ = _one(SQUARE, TargetSpec(radius=20.0, supersample=8))
    assert hm2[0].sum() > hm[0].sum() * 2


def test_background_is_one_minus_sum():
    hm, _ = _one(SQUARE, TargetSpec())
    np.testing.assert_allclose(hm[4], np.clip(1 - hm[:4].sum(0), 0, 1), atol=1e-6)
    assert hm[4].min() < 0.5 and hm[4].max() == 1.0


def test_paf_band_width_and_direction():
    spec = TargetSpec(paf_width=16.0, supersample=8)
    _, paf = _one(SQUARE, spec)
    # edge 0: k1 (100.5, 100.5) -> k2 (100.5, 260.5): straight down, unit (0, 1)
    assert np.allclose(paf[0], 0, atol=1e-6)
    assert paf[1].max() == pytest.approx(1.0)
    # band area = length x width (input px)
    assert paf[1].sum() * 64 == pytest.approx(160 * 16, rel=0.05)
    # edge 1: k2 -> k3: to the right, unit (1, 0)
    assert paf[2].max() == pytest.approx(1.0) and np.allclose(paf[3], 0, atol=1e-6)
    # edge 3: k4 -> k1: to the left
    assert paf[6].min() == pytest.approx(-1.0)
    # paper width 6 px: narrower band, same direction
    _, paf6 = _one(SQUARE, TargetSpec(paf_width=6.0, supersample=8))
    assert paf6[1].sum() * 64 == pytest.approx(160 * 6, rel=0.1)


def test_gaussian_option_peak_and_truncation():
    spec = TargetSpec(kind="gaussian", sigma=6.0)
    c = [[(10 + 0.5) * 8 - 0.5, (20 + 0.5) * 8 - 0.5]] * 4  # on cell (20, 10)'s centre
    hm, _ = _one(c, spec)
    assert hm[0][20, 10] == pytest.approx(1.0)
    assert hm[0][20, 13] == 0.0  # 24 px > 3 sigma


def test_unlabelled_corner_has_no_heatmap_but_known_edge_is_drawn():
    heat = np.array([True, True, True, False])
    known = np.array([True, True, True, True])
    hm, paf = _one(SQUARE, TargetSpec(), heat=heat, known=known)
    assert hm[3].sum() == 0 and hm[0].sum() > 0
    assert np.abs(paf[4:8]).sum() > 0  # edges k3->k4 and k4->k1 use the known position
    hm, paf = _one(SQUARE, TargetSpec(), heat=heat, known=heat)
    assert np.abs(paf[4:8]).sum() == 0


def test_bad_inputs_raise():
    with pytest.raises(ValueError, match="kind"):
        TargetSpec(kind="square")
    with pytest.raises(ValueError, match="radius"):
        TargetSpec(radius=-1)
    bad = np.array(SQUARE, float)
    bad[0] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        _one(bad, TargetSpec())
    assert output_size(360, 640) == (45, 80) and output_size(161, 256) == (21, 32)
