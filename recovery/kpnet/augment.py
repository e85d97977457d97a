"""Geometric and photometric augmentation (numpy + OpenCV), corner order preserved.

One affine map ``A`` (2 x 3) takes original-image pixels to network-input pixels (pixel centres
at integers): the letterbox to the input size (what the detector does at run time), then a
random scale (0.8-1.1) and rotation (+-10 deg) about the UGV (and, for a share of the crops, a
vertical squash that flattens the view, a shrink of a near UGV or an enlargement of a small
one), then a crop of ``crop`` = (h, w) placed so that the UGV is inside it where it fits. No
flips: a mirror image would swap the corner order (k1..k4 go round the top face in one sense).

Photometric augmentation changes pixel values only (the corners stay where they are). "basic" is
brightness and contrast; "camera" adds what differs from one real camera to another and from
our renderer to a photograph: white balance (per-channel gain), hue and saturation, defocus or
sharpening, sensor noise and JPEG recompression; ``hue_spin`` turns the hue of some crops by any
angle, so that no body or tape colour is a cue. The renderer draws crisp, clean textures; a
network trained on them alone keys on that crispness (MODELS.md, "the plate swap").

Plate mixing (:func:`paste_plate`, ``plate_mix``) puts another frame's top plate on a UGV through
the corner homography: the plate's look then varies independently of the hull, the ground and
the light, so the network must find the corners from the plate's outline and its context.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from recovery.coco import polygon_area


@dataclass(frozen=True)
class AugmentSpec:
    """Augmentation ranges. ``crop`` None trains on whole ``input_hw`` frames."""

    input_hw: tuple[int, int] = (360, 640)
    crop: tuple[int, int] | None = (160, 256)
    scale: tuple[float, float] = (0.8, 1.1)
    rotation_deg: float = 10.0
    #: share of crops squashed vertically (image rows) by a factor in ``squash`` about the UGV:
    #: flatter top faces and lower-looking views than the renderer's cameras give
    squash_prob: float = 0.0
    squash: tuple[float, float] = (0.6, 0.95)
    #: share of crops whose UGV, when above ``shrink_above_px`` (sqrt of its quad's area, input
    #: px, after the random scale), is shrunk by a factor in ``shrink``: near UGVs seen at the
    #: size the detector's zoom out shows them (MODELS.md, "Zoom out")
    shrink_prob: float = 0.0
    shrink_above_px: float = 70.0
    shrink: tuple[float, float] = (0.4, 0.7)
    #: share of crops whose UGV, when below ``enlarge_below_px`` (sqrt of its quad's area, input
    #: px, after the random scale), is enlarged by a factor in ``enlarge``: small UGVs upsampled
    #: (bilinear) as the detector's two-pass zoom shows them (MODELS.md, "Session 17")
    enlarge_prob: float = 0.0
    enlarge_below_px: float = 45.0
    enlarge: tuple[float, float] = (1.5, 2.5)
    brightness: float = 0.25
    contrast: float = 0.3
    random_crop_prob: float = 0.1
    enabled: bool = True
    #: "basic" (brightness, contrast) or "camera" (also the camera-to-camera changes below)
    photometric: str = "camera"
    #: white balance: each channel's gain in 1 +- this
    channel_gain: float = 0.1
    #: hue shift, +- degrees
    hue_deg: float = 8.0
    #: share of crops whose hue turns by any angle (0-360 deg): body and tape colours the
    #: renderer never drew, greys untouched, so the corners must come from shape, not colour
    hue_spin: float = 0.0
    #: saturation factor range
    saturation: tuple[float, float] = (0.6, 1.4)
    #: share of crops defocused, Gaussian sigma range (px)
    blur_prob: float = 0.25
    blur_sigma: tuple[float, float] = (0.4, 1.3)
    #: share of crops sharpened (unsharp mask), amount range
    sharpen_prob: float = 0.15
    sharpen_amount: tuple[float, float] = (0.3, 1.0)
    #: share of crops with Gaussian sensor noise, sigma range (grey levels)
    noise_prob: float = 0.3
    noise_sigma: tuple[float, float] = (1.0, 6.0)
    #: share of crops recompressed as JPEG, quality range
    jpeg_prob: float = 0.3
    jpeg_quality: tuple[int, int] = (30, 90)
    #: share of training frames whose UGV wears the top plate of another frame's UGV
    #: (:func:`paste_plate`; recovery.kpnet.dataset picks the donor)
    plate_mix: float = 0.0

    def __post_init__(self) -> None:
        if self.photometric not in PHOTOMETRIC_MODES:
            raise ValueError(f"photometric augmentation must be one of {PHOTOMETRIC_MODES}, "
                             f"got {self.photometric!r}")
        for name in ("blur_prob", "sharpen_prob", "noise_prob", "jpeg_prob", "plate_mix",
                     "hue_spin", "squash_prob", "shrink_prob", "enlarge_prob"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {getattr(self, name)}")


#: The photometric augmentation modes of :class:`AugmentSpec`.
PHOTOMETRIC_MODES = ("basic", "camera")


def letterbox_affine(src_wh: tuple[int, int], dst_hw: tuple[int, int]) -> np.ndarray:
    """Affine (2 x 3) of the aspect-keeping resize of a ``src_wh`` image, centred in ``dst_hw``."""
    sw, sh = src_wh
    dh, dw = dst_hw
    if sw <= 0 or sh <= 0:
        raise ValueError(f"image size must be positive, got {src_wh}")
    s = min(dw / sw, dh / sh)
    ox = (dw - s * sw) / 2
    oy = (dh - s * sh) / 2
    # pixel-centre convention: x' + 0.5 = s (x + 0.5) + ox
    return np.array([[s, 0, s * 0.5 - 0.5 + ox], [0, s, s * 0.5 - 0.5 + oy]], np.float64)


def _h(a: np.ndarray) -> np.ndarray:
    return np.vstack([a, [0.0, 0.0, 1.0]])


def apply_affine(a: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Map (N, 2) points by a 2 x 3 affine."""
    pts = np.asarray(pts, np.float64).reshape(-1, 2)
    return pts @ a[:, :2].T + a[:, 2]


def sample_affine(rng: np.random.Generator, src_wh: tuple[int, int], spec: AugmentSpec,
                  centre: np.ndarray | None, extent: np.ndarray | None) -> tuple[np.ndarray,
                                                                                 tuple[int, int]]:
    """Random affine from the original image to the network input, and the input (h, w).

    centre: UGV centre in original pixels (None: no UGV). extent: (N, 2) original-pixel points
    that the crop should contain where it can (the UGV's known corners).
    """
    base = letterbox_affine(src_wh, spec.input_hw)
    ih, iw = spec.input_hw
    out_hw = spec.crop if spec.crop is not None else spec.input_hw
    oh, ow = out_hw
    if not spec.enabled:
        if spec.crop is None:
            return base, out_hw
        c = apply_affine(base, centre[None])[0] if centre is not None else np.array(
            [iw / 2, ih / 2])
        t = np.array([[1, 0, ow / 2 - c[0]], [0, 1, oh / 2 - c[1]]], np.float64)
        return (_h(t) @ _h(base))[:2], out_hw
    s = rng.uniform(*spec.scale)
    if spec.shrink_prob > 0 and extent is not None and len(extent) == 4 \
            and rng.random() < spec.shrink_prob \
            and np.sqrt(polygon_area(extent)) * base[0, 0] * s \
            > spec.shrink_above_px:
        s *= rng.uniform(*spec.shrink)
    elif spec.enlarge_prob > 0 and extent is not None and len(extent) == 4 \
            and rng.random() < spec.enlarge_prob \
            and np.sqrt(polygon_area(extent)) * base[0, 0] * s < spec.enlarge_below_px:
        s *= rng.uniform(*spec.enlarge)
    th = np.deg2rad(rng.uniform(-spec.rotation_deg, spec.rotation_deg))
    q = rng.uniform(*spec.squash) if spec.squash_prob > 0 and rng.random() < spec.squash_prob \
        else 1.0
    random_crop = centre is None or rng.random() < spec.random_crop_prob
    if random_crop:
        c_in = np.array([rng.uniform(0, iw), rng.uniform(0, ih)])
    else:
        c_in = apply_affine(base, centre[None])[0]
    cs, sn = s * np.cos(th), s * np.sin(th)
    rot = np.array([[cs, -sn, 0], [q * sn, q * cs, 0]], np.float64)   # rows squashed by q
    rot[:, 2] = c_in - rot[:, :2] @ c_in  # rotate/scale/squash about c_in (input frame)
    m = _h(rot) @ _h(base)
    if spec.crop is None:
        ty = rng.uniform(-0.1, 0.1) * oh
        tx = rng.uniform(-0.1, 0.1) * ow
        t = np.array([[1, 0, tx], [0, 1, ty]], np.float64)
        return (_h(t) @ m)[:2], out_hw
    # place the crop: the UGV's points inside if they fit, else centred with jitter
    if random_crop:
        x0 = rng.uniform(-ow * 0.25, iw - ow * 0.75)
        y0 = rng.uniform(-oh * 0.25, ih - oh * 0.75)
    else:
        pts = apply_affine(m[:2], extent) if extent is not None and len(extent) else c_in[None]
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        margin = 4.0
        x0 = _place(rng, lo[0] - margin, hi[0] + margin, ow)
        y0 = _place(rng, lo[1] - margin, hi[1] + margin, oh)
    t = np.array([[1, 0, -x0], [0, 1, -y0]], np.float64)
    return (_h(t) @ m)[:2], out_hw


def _place(rng: np.random.Generator, lo: float, hi: float, size: int) -> float:
    """Origin of a window of ``size`` that contains [lo, hi] where it fits."""
    span = hi - lo
    if span >= size:
        mid = (lo + hi) / 2
        return mid - size / 2 + rng.uniform(-0.25, 0.25) * (span - size + 1)
    return rng.uniform(hi - size, lo)


def warp_image(img: np.ndarray, a: np.ndarray, out_hw: tuple[int, int]) -> np.ndarray:
    """Warp ``img`` (H, W, 3) uint8 by ``a`` into an (h, w, 3) image; outside = black."""
    oh, ow = out_hw
    return cv2.warpAffine(img, a.astype(np.float64), (ow, oh), flags=cv2.INTER_LINEAR,
                          borderMode=cv2.BORDER_CONSTANT, borderValue=(0, 0, 0))


def valid_cells(a: np.ndarray, src_wh: tuple[int, int], out_hw: tuple[int, int],
                stride: int) -> np.ndarray:
    """Share (0 or 1 per cell, judged at the cell centre) of output cells showing image content."""
    oh, ow = -(-out_hw[0] // stride), -(-out_hw[1] // stride)
    cy = (np.arange(oh) + 0.5) * stride - 0.5
    cx = (np.arange(ow) + 0.5) * stride - 0.5
    gx, gy = np.meshgrid(cx, cy)
    inv = cv2.invertAffineTransform(a)
    pts = apply_affine(inv, np.stack([gx.ravel(), gy.ravel()], 1))
    sw, sh = src_wh
    ok = (pts[:, 0] >= -0.5) & (pts[:, 0] <= sw - 0.5) & (pts[:, 1] >= -0.5) & (
        pts[:, 1] <= sh - 0.5)
    return ok.reshape(oh, ow).astype(np.float32)


def paste_plate(image: np.ndarray, corners: np.ndarray, donor: np.ndarray,
                donor_corners: np.ndarray) -> np.ndarray:
    """``image`` (BGR) with the top plate of ``donor`` warped onto the quad ``corners`` (4, 2)
    through the homography of the four corners (k1 onto k1, ...: the donor's front lands on the
    front). Pixels outside the quad are ``image``'s; a new array."""
    h, w = image.shape[:2]
    H = cv2.getPerspectiveTransform(np.asarray(donor_corners, np.float32),
                                    np.asarray(corners, np.float32))
    warped = cv2.warpPerspective(donor, H, (w, h), flags=cv2.INTER_LINEAR)
    mask = np.zeros((h, w), np.uint8)
    cv2.fillPoly(mask, [np.round(np.asarray(corners)).astype(np.int32)], 1)
    out = image.copy()
    out[mask > 0] = warped[mask > 0]
    return out


def photometric(rng: np.random.Generator, img: np.ndarray, spec: AugmentSpec) -> np.ndarray:
    """Random contrast (x in 1 +- contrast) and brightness (+- brightness * 255) of a BGR uint8
    image; in "camera" mode then :func:`camera_changes`. uint8 out, same shape."""
    if not spec.enabled:
        return img
    alpha = 1.0 + rng.uniform(-spec.contrast, spec.contrast)
    beta = rng.uniform(-spec.brightness, spec.brightness) * 255.0
    mean = float(img.mean())
    out = np.clip((img.astype(np.float32) - mean) * alpha + mean + beta, 0, 255).astype(np.uint8)
    if spec.photometric == "camera":
        out = camera_changes(rng, out, spec)
    return out


def turn_hue(img: np.ndarray, shift: int, saturation: float = 1.0) -> np.ndarray:
    """A BGR uint8 image with every pixel's hue turned by ``shift`` OpenCV hue units (2 deg each;
    greys stay grey) and its saturation scaled by ``saturation`` (clipped to 255)."""
    hsv = cv2.cvtColor(img, cv2.COLOR_BGR2HSV)   # H in 0..179
    hsv[..., 0] = ((hsv[..., 0].astype(np.int16) + shift) % 180).astype(np.uint8)
    hsv[..., 1] = np.clip(hsv[..., 1].astype(np.float32) * saturation, 0, 255).astype(np.uint8)
    return cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR)


def camera_changes(rng: np.random.Generator, img: np.ndarray, spec: AugmentSpec) -> np.ndarray:
    """What another camera would change in a BGR uint8 image: white balance, hue and
    saturation, then (each with its probability) defocus or sharpening, sensor noise and
    JPEG recompression."""
    gain = 1.0 + rng.uniform(-spec.channel_gain, spec.channel_gain, 3)
    out = np.clip(img.astype(np.float32) * gain.astype(np.float32), 0, 255).astype(np.uint8)
    if spec.hue_spin > 0 and rng.random() < spec.hue_spin:
        shift = int(rng.integers(0, 180))
    else:
        shift = int(round(rng.uniform(-spec.hue_deg, spec.hue_deg) / 2.0))
    out = turn_hue(out, shift, rng.uniform(*spec.saturation))
    u = rng.random()
    if u < spec.blur_prob:
        out = cv2.GaussianBlur(out, (0, 0), rng.uniform(*spec.blur_sigma))
    elif u < spec.blur_prob + spec.sharpen_prob:
        amount = rng.uniform(*spec.sharpen_amount)
        soft = cv2.GaussianBlur(out, (0, 0), 1.0)
        out = cv2.addWeighted(out, 1.0 + amount, soft, -amount, 0)
    if rng.random() < spec.noise_prob:
        noise = rng.normal(0.0, rng.uniform(*spec.noise_sigma), out.shape).astype(np.float32)
        out = np.clip(out.astype(np.float32) + noise, 0, 255).astype(np.uint8)
    if rng.random() < spec.jpeg_prob:
        q = int(rng.integers(spec.jpeg_quality[0], spec.jpeg_quality[1] + 1))
        buf = cv2.imencode(".jpg", out, [cv2.IMWRITE_JPEG_QUALITY, q])[1]
        out = cv2.imdecode(buf, cv2.IMREAD_COLOR)
    return out
