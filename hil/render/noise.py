"""Periodic procedural noise for seamless (tileable) textures, numpy FFT based."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np


def periodic_noise(rng: np.random.Generator, size: int | tuple[int, int], beta: float = 2.0,
                   cutoff: float = 0.0, aspect: float = 1.0) -> np.ndarray:
    """Tileable 1/f^beta noise of shape ``size`` (rows, cols), float32, zero mean, unit std.

    ``cutoff`` (cycles per pixel) removes frequencies above it when > 0; ``aspect`` > 1 stretches
    the noise along the columns (x), e.g. for wood grain.
    """
    rows, cols = (size, size) if isinstance(size, int) else size
    white = rng.standard_normal((rows, cols))
    fy = np.fft.fftfreq(rows)[:, None]
    fx = np.fft.rfftfreq(cols)[None, :] * aspect
    f = np.sqrt(fx * fx + fy * fy)
    f[0, 0] = 1.0
    amp = f ** (-beta / 2.0)
    if cutoff > 0:
        amp *= np.exp(-((f / cutoff) ** 2))
    amp[0, 0] = 0.0
    out = np.fft.irfft2(np.fft.rfft2(white) * amp, s=(rows, cols))
    out -= out.mean()
    std = out.std()
    return (out / std if std > 0 else out).astype(np.float32)


def wrap_offsets(x: float, y: float, radius: float, size: int) -> Iterator[tuple[float, float]]:
    """Positions at which to draw a primitive at (x, y) of ``radius`` px on a periodic tile."""
    xs = [0.0]
    ys = [0.0]
    if x - radius < 0:
        xs.append(float(size))
    if x + radius >= size:
        xs.append(-float(size))
    if y - radius < 0:
        ys.append(float(size))
    if y + radius >= size:
        ys.append(-float(size))
    for dx in xs:
        for dy in ys:
            yield x + dx, y + dy
