"""Photometric augmentation: pixel values only, reproducible from the generator, both modes."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from recovery.kpnet.augment import (
    AugmentSpec,
    apply_affine,
    camera_changes,
    photometric,
    sample_affine,
)


def _scene() -> np.ndarray:
    """A grey image with a sharp white quad and a red stripe (edges and a saturated colour)."""
    img = np.full((96, 160, 3), 90, np.uint8)
    cv2.fillConvexPoly(img, np.array([[40, 20], [120, 25], [115, 70], [45, 75]]), (235, 235, 235))
    img[40:48, 30:130] = (40, 40, 210)
    return img


def test_disabled_is_the_identity():
    img = _scene()
    out = photometric(np.random.default_rng(0), img, AugmentSpec(enabled=False))
    assert out is img


def test_same_generator_state_gives_the_same_image():
    img = _scene()
    a = photometric(np.random.default_rng(5), img, AugmentSpec())
    b = photometric(np.random.default_rng(5), img, AugmentSpec())
    assert a.dtype == np.uint8 and a.shape == img.shape
    np.testing.assert_array_equal(a, b)


def test_camera_mode_changes_colour_beyond_brightness_and_contrast():
    """Basic mode maps every channel by the same affine function; camera mode changes the
    colour balance (red vs grey), so the channel ratios of the red stripe move."""
    img = _scene()
    spread_basic, spread_camera = [], []
    for seed in range(20):
        for mode, spreads in (("basic", spread_basic), ("camera", spread_camera)):
            out = photometric(np.random.default_rng(seed), img, AugmentSpec(photometric=mode))
            red = out[42:46, 60:100].reshape(-1, 3).astype(float).mean(0)
            spreads.append(red[2] - red[1])
    assert np.std(spread_camera) > 1.5 * np.std(spread_basic)


def test_camera_changes_blur_and_sharpen_when_forced():
    img = _scene()

    def sharpness(x):
        return float(cv2.Laplacian(cv2.cvtColor(x, cv2.COLOR_BGR2GRAY), cv2.CV_32F).var())

    quiet = dict(channel_gain=0.0, hue_deg=0.0, saturation=(1.0, 1.0), noise_prob=0.0,
                 jpeg_prob=0.0)
    blurred = camera_changes(np.random.default_rng(1), img,
                             AugmentSpec(blur_prob=1.0, sharpen_prob=0.0, **quiet))
    sharpened = camera_changes(np.random.default_rng(1), img,
                               AugmentSpec(blur_prob=0.0, sharpen_prob=1.0, **quiet))
    assert sharpness(blurred) < 0.7 * sharpness(img) < 0.7 * sharpness(sharpened)


def test_camera_changes_noise_and_jpeg_keep_the_image_close():
    img = _scene()
    spec = AugmentSpec(channel_gain=0.0, hue_deg=0.0, saturation=(1.0, 1.0), blur_prob=0.0,
                       sharpen_prob=0.0, noise_prob=1.0, jpeg_prob=1.0)
    out = camera_changes(np.random.default_rng(2), img, spec)
    diff = np.abs(out.astype(int) - img.astype(int))
    assert 0.5 < diff.mean() < 12.0


@pytest.mark.parametrize("bad", [dict(photometric="strong"), dict(blur_prob=1.5),
                                 dict(jpeg_prob=-0.1), dict(hue_spin=1.2),
                                 dict(squash_prob=2.0), dict(shrink_prob=-0.5),
                                 dict(enlarge_prob=1.5)])
def test_bad_spec_is_refused_with_its_name(bad):
    with pytest.raises(ValueError, match=next(iter(bad))):
        AugmentSpec(**bad)


def test_hue_spin_recolours_the_stripe_and_leaves_greys_alone():
    """With hue_spin 1 the red stripe takes hues far from red (over many crops) while the grey
    ground and the white quad keep their values; with 0 the hue stays within +-hue_deg."""
    img = _scene()
    quiet = dict(channel_gain=0.0, saturation=(1.0, 1.0), blur_prob=0.0, sharpen_prob=0.0,
                 noise_prob=0.0, jpeg_prob=0.0)

    def stripe_hue(spec: AugmentSpec, seed: int) -> tuple[int, np.ndarray]:
        out = camera_changes(np.random.default_rng(seed), img, spec)
        hsv = cv2.cvtColor(out[40:48, 30:130], cv2.COLOR_BGR2HSV)
        return int(np.median(hsv[..., 0])), out

    red = int(np.median(cv2.cvtColor(img[40:48, 30:130], cv2.COLOR_BGR2HSV)[..., 0]))

    def hue_gap(h: int) -> int:   # OpenCV hue units (2 deg), on the circle of 180
        return min(abs(h - red), 180 - abs(h - red))

    spun = [stripe_hue(AugmentSpec(hue_spin=1.0, **quiet), s) for s in range(12)]
    assert max(hue_gap(h) for h, _ in spun) > 30           # > 60 deg away from red
    for _, out in spun:
        np.testing.assert_allclose(out[:10, :10].astype(int), img[:10, :10].astype(int), atol=2)
        np.testing.assert_allclose(out[55:60, 60:90].astype(int), img[55:60, 60:90].astype(int),
                                   atol=2)
    kept = [stripe_hue(AugmentSpec(hue_spin=0.0, hue_deg=8.0, **quiet), s)[0] for s in range(12)]
    assert max(hue_gap(h) for h in kept) <= 5              # within +-8 deg (+ rounding)


def test_squash_flattens_the_quad_about_the_ugv_and_keeps_the_affine_exact():
    """squash_prob 1, no scale or rotation: the corners' vertical spread shrinks by a factor in
    the squash range, the horizontal one does not, and the UGV centre stays put in the crop."""
    quad = np.array([[200.0, 150.0], [440.0, 150.0], [440.0, 250.0], [200.0, 250.0]])
    centre = quad.mean(axis=0)
    plain = AugmentSpec(scale=(1.0, 1.0), rotation_deg=0.0, random_crop_prob=0.0,
                        input_hw=(360, 640), crop=(192, 320))
    squashed = AugmentSpec(**{**plain.__dict__, "squash_prob": 1.0})
    ratios = []
    for seed in range(10):
        a0, _ = sample_affine(np.random.default_rng(seed), (640, 360), plain, centre, quad)
        a1, _ = sample_affine(np.random.default_rng(seed), (640, 360), squashed, centre, quad)
        p0, p1 = apply_affine(a0, quad), apply_affine(a1, quad)
        assert np.ptp(p1[:, 0]) == pytest.approx(np.ptp(p0[:, 0]), rel=1e-9)
        ratios.append(np.ptp(p1[:, 1]) / np.ptp(p0[:, 1]))
    assert all(squashed.squash[0] - 1e-9 <= r <= squashed.squash[1] + 1e-9 for r in ratios)
    assert np.ptp(ratios) > 0.05                      # a random factor, not a fixed one


def _square(x0: float, y0: float, side: float) -> np.ndarray:
    return np.array([[x0, y0], [x0 + side, y0], [x0 + side, y0 + side], [x0, y0 + side]])


@pytest.mark.parametrize("option, changed, kept", [
    # near UGVs shrunk to the zoom out's size, small ones left
    ("shrink", _square(200, 50, 155), _square(300, 150, 50)),
    # small UGVs enlarged to the two-pass zoom's size, big ones left
    ("enlarge", _square(300, 150, 30), _square(200, 100, 100)),
])
def test_size_options_scale_only_the_ugvs_of_their_band(option, changed, kept):
    """<option>_prob 1, no scale or rotation: a UGV in the option's size band comes out a random
    factor in its range times its size, inside the crop; one outside the band exactly as
    without the option."""
    plain = AugmentSpec(scale=(1.0, 1.0), rotation_deg=0.0, random_crop_prob=0.0,
                        input_hw=(360, 640), crop=(192, 320))
    spec = AugmentSpec(**{**plain.__dict__, f"{option}_prob": 1.0})

    def size(q: np.ndarray) -> float:
        return float(np.sqrt(cv2.contourArea(q.astype(np.float32))))

    ratios = []
    for seed in range(10):
        for quad in (changed, kept):
            c = quad.mean(axis=0)
            a0, _ = sample_affine(np.random.default_rng(seed), (640, 360), plain, c, quad)
            a1, hw = sample_affine(np.random.default_rng(seed), (640, 360), spec, c, quad)
            p1 = apply_affine(a1, quad)
            r = size(p1) / size(apply_affine(a0, quad))
            if quad is kept:
                assert r == pytest.approx(1.0, rel=1e-6)   # (float32 areas)
            else:
                ratios.append(r)
                assert (p1 >= 0).all() and (p1[:, 0] < hw[1]).all() and (p1[:, 1] < hw[0]).all()
    lo, hi = getattr(spec, option)            # the factor range
    assert all(lo - 1e-9 <= r <= hi + 1e-9 for r in ratios)
    assert np.ptp(ratios) > 0.05                      # a random factor, not a fixed one
