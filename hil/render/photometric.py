"""The camera response chain on the distorted output image: exposure, white balance, contrast,
gamma and saturation (one LUT), vignetting, defocus and shake blur, sensor noise, JPEG."""

from __future__ import annotations

import cv2
import numpy as np

from hil.render.spec import Photometric

NOISE_SCALE = 64.0
VIGNETTE_STEP = 0.025


class PhotometricChain:
    """Applies a :class:`Photometric` to BGR uint8 images of one size (width, height) px."""

    def __init__(self, width: int, height: int, noise_bank: int = 2) -> None:
        self.size = (width, height)
        cols, rows = np.meshgrid(np.linspace(-1, 1, width), np.linspace(-1, 1, height))
        r2 = (cols ** 2 * (width / max(width, height)) ** 2 * 1.0
              + rows ** 2 * (height / max(width, height)) ** 2)
        self._r2 = (r2 / r2.max()).astype(np.float32)
        rng = np.random.default_rng(0x5E75)
        pad = 64
        self._pad = pad
        # Unit-variance noise stored as int16 x NOISE_SCALE (added with cv2.addWeighted).
        self._noise = [np.clip(rng.standard_normal((height + pad, width + pad, 3)) * NOISE_SCALE,
                               -32000, 32000).astype(np.int16) for _ in range(noise_bank)]
        self._vignettes: dict[int, np.ndarray] = {}
        self._x = np.arange(256, dtype=np.float64) / 255.0

    def _vignette(self, strength: float) -> np.ndarray:
        """uint8 3-channel gain map 255 * (1 - strength * r^2), strength quantised (cached)."""
        k = int(round(strength / VIGNETTE_STEP))
        hit = self._vignettes.get(k)
        if hit is None:
            g = np.clip(255.0 * (1.0 - k * VIGNETTE_STEP * self._r2), 0, 255).astype(np.uint8)
            hit = np.ascontiguousarray(np.repeat(g[..., None], 3, axis=2))
            self._vignettes[k] = hit
        return hit

    def lut(self, p: Photometric) -> np.ndarray:
        """The (1, 256, 3) uint8 LUT of exposure, white balance, contrast and gamma."""
        chans = []
        for gain in p.wb:
            v = self._x * p.exposure * gain
            v = v / (1.0 + 0.25 * np.clip(v - 0.8, 0, None) ** 2)   # soft highlight roll-off
            v = np.clip((v - 0.5) * p.contrast + 0.5, 0, 1)
            v = v ** (1.0 / p.gamma)
            chans.append(np.clip(v * 255.0 + 0.5, 0, 255))
        return np.stack(chans, axis=-1).astype(np.uint8).reshape(1, 256, 3)

    def apply(self, img: np.ndarray, p: Photometric, rng: np.random.Generator) -> np.ndarray:
        """Return the processed image (a new array); ``rng`` picks the noise offsets."""
        out = cv2.LUT(img, self.lut(p))
        if abs(p.saturation - 1.0) > 1e-3:
            grey = cv2.cvtColor(out, cv2.COLOR_BGR2GRAY)
            grey3 = cv2.cvtColor(grey, cv2.COLOR_GRAY2BGR)
            out = cv2.addWeighted(out, p.saturation, grey3, 1.0 - p.saturation, 0.0)
        if p.shake_px > 0.75:
            out = motion_blur(out, p.shake_px, p.shake_angle)
        if p.blur_sigma > 0.2:
            out = cv2.GaussianBlur(out, (0, 0), p.blur_sigma)
        if p.vignette > 0:
            out = cv2.multiply(out, self._vignette(p.vignette), scale=1.0 / 255.0)
        if p.noise_sigma > 0:
            bank = self._noise[int(rng.integers(len(self._noise)))]
            ox, oy = (int(v) for v in rng.integers(0, self._pad, 2))
            w, h = self.size
            out = cv2.addWeighted(out, 1.0, bank[oy:oy + h, ox:ox + w],
                                  float(p.noise_sigma) / NOISE_SCALE, 0.0, dtype=cv2.CV_8U)
        if p.jpeg_quality > 0:
            ok, buf = cv2.imencode(".jpg", out, [cv2.IMWRITE_JPEG_QUALITY, int(p.jpeg_quality)])
            if not ok:
                raise RuntimeError("JPEG encoding failed")
            out = cv2.imdecode(buf, cv2.IMREAD_COLOR)
        return out


def line_kernel(length_px: float, angle: float) -> np.ndarray:
    """Normalised linear motion-blur kernel ``length_px`` long at ``angle`` rad (x right,
    y down)."""
    n = int(np.ceil(length_px)) | 1
    k = np.zeros((n, n), np.float32)
    c = (n - 1) / 2
    dx, dy = np.cos(angle) * length_px / 2, np.sin(angle) * length_px / 2
    cv2.line(k, (int(round((c - dx) * 16)), int(round((c - dy) * 16))),
             (int(round((c + dx) * 16)), int(round((c + dy) * 16))), 1.0, 1, cv2.LINE_AA, 4)
    s = k.sum()
    if s <= 0:
        k[int(c), int(c)] = 1.0
        s = 1.0
    return k / s


def motion_blur(img: np.ndarray, length_px: float, angle: float) -> np.ndarray:
    """Linear motion blur of the whole image."""
    return cv2.filter2D(img, -1, line_kernel(length_px, angle), borderType=cv2.BORDER_REPLICATE)
