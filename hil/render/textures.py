"""Procedural, tileable ground textures for the paper's scene kinds.

Each kind has a detail tile (``TILE`` px square, ``metres`` wide on the ground, seamless so the
ground warp can wrap it) and a coarse multiplicative colour map (``macro``, ``macro_metres`` wide)
that breaks up the tile's repetition. Textures are a pure function of (kind, variant): the same
arguments give the same bytes, whatever was generated before. BGR, uint8.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache

import cv2
import numpy as np

from hil.render.noise import periodic_noise, wrap_offsets

#: The scene kinds of the paper's capture (ground types).
SCENE_KINDS = ("grass", "mud", "asphalt", "stone", "concrete", "sports_hall")
#: Every ground kind the renderer draws: the procedural ones and "photo", a tinted photograph
#: (:mod:`hil.render.photos`, needs scikit-image) used by the domain randomisation.
GROUND_KINDS = SCENE_KINDS + ("photo",)
TILE = 512


@dataclass(frozen=True)
class GroundTexture:
    """A ground kind's detail tile and its coarse colour-variation map."""

    kind: str
    variant: int
    detail: np.ndarray = field(repr=False)        # (TILE, TILE, 3) uint8 BGR
    metres: float                                 # ground width covered by the tile, m
    macro: np.ndarray = field(repr=False)         # (M, M, 3) float32 gain around 1
    macro_metres: float                           # ground width covered by the macro map, m
    blurred: np.ndarray = field(repr=False)       # the detail tile low-passed (far field)


def _mix(a: np.ndarray, b: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Per-pixel blend of colours a, b (3,) by t (H, W) in [0, 1] -> (H, W, 3) float32."""
    t = np.clip(t, 0.0, 1.0)[..., None]
    return (np.asarray(a, np.float32) * (1 - t) + np.asarray(b, np.float32) * t).astype(np.float32)


def _sig(x: np.ndarray, k: float = 1.0) -> np.ndarray:
    return 1.0 / (1.0 + np.exp(-k * x))


def _grass(rng: np.random.Generator) -> tuple[np.ndarray, float]:
    n = TILE
    hue = rng.uniform(-1, 1)
    dark = np.array([25, 70 + 15 * hue, 35 + 20 * max(hue, 0)], np.float32)
    light = np.array([45, 140 + 20 * hue, 95 + 45 * max(hue, 0)], np.float32)
    dry = np.array([70, 150, 170], np.float32)
    low = periodic_noise(rng, n, 1.6)
    img = _mix(dark, light, 0.5 + 0.14 * low)
    dryness = rng.uniform(0.0, 0.4)
    dry_map = _sig(periodic_noise(rng, n, 1.8) * 2 - 1)[..., None]
    img = img * (1 - dryness * dry_map) + dry * dryness * dry_map
    img += 18 * periodic_noise(rng, n, 0.6)[..., None]
    img = np.clip(img, 0, 255).astype(np.uint8)
    # Blades: short strokes of varied green, drawn seamlessly.
    count = int(rng.integers(5000, 9000))
    xs = rng.uniform(0, n, count)
    ys = rng.uniform(0, n, count)
    ang = rng.uniform(0, 2 * np.pi, count)
    lens = rng.uniform(4, 16, count)
    shade = rng.uniform(0.55, 1.45, count)
    for x, y, a, ln, s in zip(xs, ys, ang, lens, shade, strict=True):
        base = img[int(y), int(x)].astype(np.float32)
        col = tuple(float(c) for c in np.clip(base * s + rng.normal(0, 6, 3), 0, 255))
        dx, dy = math.cos(a) * ln, math.sin(a) * ln
        for px, py in wrap_offsets(x, y, ln, n):
            cv2.line(img, (int(px), int(py)), (int(px + dx), int(py + dy)), col, 1, cv2.LINE_AA)
    # A few clover/flower specks.
    for _ in range(int(rng.integers(0, 120))):
        x, y = rng.uniform(0, n, 2)
        col = (200, 230, 240) if rng.random() < 0.6 else (40, 200, 230)
        for px, py in wrap_offsets(x, y, 3, n):
            cv2.circle(img, (int(px), int(py)), int(rng.integers(1, 3)), col, -1, cv2.LINE_AA)
    return img, float(rng.uniform(1.8, 2.6))


def _mud(rng: np.random.Generator) -> tuple[np.ndarray, float]:
    n = TILE
    dry = np.array([70, 105, 135], np.float32) * rng.uniform(0.8, 1.2)
    wet = np.array([30, 45, 60], np.float32) * rng.uniform(0.8, 1.2)
    wetness = periodic_noise(rng, n, 2.0)
    img = _mix(dry, wet, 0.5 + 0.3 * wetness)
    img += 22 * periodic_noise(rng, n, 1.2)[..., None]
    img += 10 * periodic_noise(rng, n, 0.3)[..., None]
    # Puddles: smooth grey-blue reflections where the wetness peaks.
    puddle = _sig((wetness - rng.uniform(1.5, 2.2)) * 8)[..., None]
    sky = np.array([150, 140, 125], np.float32) + 25 * periodic_noise(rng, n, 3.5)[..., None]
    img = img * (1 - 0.8 * puddle) + sky * 0.8 * puddle
    img = np.clip(img, 0, 255).astype(np.uint8)
    # Pebbles.
    for _ in range(int(rng.integers(150, 500))):
        x, y = rng.uniform(0, n, 2)
        r = rng.uniform(1.5, 5)
        g = rng.uniform(70, 160)
        col = (g * 0.95, g, g * 1.05)
        for px, py in wrap_offsets(x, y, r + 1, n):
            cv2.ellipse(img, (int(px), int(py)), (int(r), int(r * rng.uniform(0.6, 1))),
                        float(rng.uniform(0, 180)), 0, 360, col, -1, cv2.LINE_AA)
    return img, float(rng.uniform(3.0, 4.5))


def _asphalt(rng: np.random.Generator) -> tuple[np.ndarray, float]:
    n = TILE
    g = rng.uniform(55, 95)
    base = np.array([g * 1.02, g, g * 0.97], np.float32)
    img = base[None, None, :] + 9 * periodic_noise(rng, n, 2.0)[..., None]
    img = img + 10 * periodic_noise(rng, n, 1.0)[..., None]
    speck = rng.standard_normal((n, n)).astype(np.float32)
    img += (np.clip(np.abs(speck) - 1.6, 0, None) * np.sign(speck) * 45)[..., None]
    img += 6 * rng.standard_normal((n, n, 1)).astype(np.float32)
    img = np.clip(img, 0, 255).astype(np.uint8)
    # Cracks: random-walk polylines.
    for _ in range(int(rng.integers(0, 5))):
        p = rng.uniform(0, n, 2)
        a = rng.uniform(0, 2 * np.pi)
        pts = [p.copy()]
        for _ in range(int(rng.integers(10, 40))):
            a += rng.normal(0, 0.5)
            p = p + 6 * np.array([math.cos(a), math.sin(a)])
            pts.append(p.copy())
        poly = np.array(pts)
        for dx in (-n, 0, n):
            for dy in (-n, 0, n):
                cv2.polylines(img, [(poly + (dx, dy)).astype(np.int32)], False,
                              (g * 0.35,) * 3, 1, cv2.LINE_AA)
    # Oil stains / patches.
    for _ in range(int(rng.integers(0, 4))):
        x, y = rng.uniform(0, n, 2)
        r = rng.uniform(15, 60)
        patch = np.zeros((n, n), np.float32)
        for px, py in wrap_offsets(x, y, r * 1.5, n):
            cv2.ellipse(patch, (int(px), int(py)), (int(r), int(r * rng.uniform(0.4, 1))),
                        float(rng.uniform(0, 180)), 0, 360, 1.0, -1, cv2.LINE_AA)
        patch = cv2.GaussianBlur(patch, (0, 0), r / 4)
        img = (img * (1 - 0.35 * patch[..., None])).astype(np.uint8)
    return img, float(rng.uniform(1.8, 2.8))


def _stone(rng: np.random.Generator) -> tuple[np.ndarray, float]:
    """Cobblestones / setts in running bond with mortar gaps."""
    n = TILE
    mortar = np.array([60, 75, 85], np.float32) * rng.uniform(0.7, 1.3)
    img = np.zeros((n, n, 3), np.float32) + mortar + 12 * periodic_noise(rng, n, 1.5)[..., None]
    rows = int(rng.choice([14, 16, 20, 24]))
    rh = n / rows
    base_tone = rng.uniform(90, 150)
    warm = rng.uniform(-0.15, 0.15)
    gap = rng.uniform(1.5, 3.5)
    fine = periodic_noise(rng, n, 0.8)
    stones = np.zeros((n, n, 3), np.float32)
    mask = np.zeros((n, n), np.float32)
    for r in range(rows):
        widths = []
        total = 0.0
        while total < n - 1.5 * rh:
            w = rh * rng.uniform(0.9, 1.8)
            widths.append(w)
            total += w
        widths.append(n - total)
        x = rng.uniform(0, rh)
        y0 = r * rh
        for w in widths:
            tone = base_tone * rng.uniform(0.7, 1.3)
            col = (tone * (1 - warm), tone, tone * (1 + warm))
            cx, cy = x + w / 2, y0 + rh / 2
            ax, ay = max(w / 2 - gap, 2), max(rh / 2 - gap, 2)
            for px, py in wrap_offsets(cx, cy, max(ax, ay) + 2, n):
                box = np.array([[px - ax, py - ay], [px + ax, py - ay], [px + ax, py + ay],
                                [px - ax, py + ay]])
                jitter = rng.normal(0, gap * 0.4, box.shape)
                poly = (box + jitter).astype(np.int32)
                cv2.fillConvexPoly(stones, poly, col, cv2.LINE_AA)
                cv2.fillConvexPoly(mask, poly, 1.0, cv2.LINE_AA)
            x += w
    # Rounded stone tops: darken towards the mortar.
    edge = cv2.GaussianBlur(mask, (0, 0), rh * 0.12)
    shade = 0.65 + 0.35 * np.clip(edge * 1.4 - 0.2, 0, 1)
    stones = stones * shade[..., None] * (1 + 0.12 * fine[..., None])
    img = img * (1 - mask[..., None]) + stones * mask[..., None]
    img += 5 * rng.standard_normal((n, n, 1)).astype(np.float32)
    if rng.random() < 0.5:   # moss in the joints
        moss = np.clip(periodic_noise(rng, n, 2.5), 0, None)[..., None] * (1 - mask[..., None])
        img = img * (1 - 0.6 * moss) + np.array([40, 90, 60], np.float32) * 0.6 * moss
    return np.clip(img, 0, 255).astype(np.uint8), float(rng.uniform(1.6, 2.6))


def _concrete(rng: np.random.Generator) -> tuple[np.ndarray, float]:
    n = TILE
    epoxy = rng.random() < 0.3
    if epoxy:
        base = np.array(rng.choice([[110, 140, 90], [150, 150, 150], [90, 110, 140]]), np.float32)
    else:
        g = rng.uniform(120, 185)
        base = np.array([g * 0.98, g, g * 1.01], np.float32)
    img = base + 8 * periodic_noise(rng, n, 2.0)[..., None] + \
        5 * periodic_noise(rng, n, 1.0)[..., None]
    img += 3.5 * rng.standard_normal((n, n, 1)).astype(np.float32)
    # Trowel marks / tyre scuffs: faint arcs.
    for _ in range(int(rng.integers(0, 8))):
        c = rng.uniform(0, n, 2)
        r = rng.uniform(40, 200)
        a0 = rng.uniform(0, 360)
        layer = np.zeros((n, n), np.float32)
        for dx in (-n, 0, n):
            for dy in (-n, 0, n):
                cv2.ellipse(layer, (int(c[0] + dx), int(c[1] + dy)), (int(r), int(r * 0.7)), 0,
                            a0, a0 + rng.uniform(30, 120), 1.0, int(rng.integers(2, 6)),
                            cv2.LINE_AA)
        img -= (layer * rng.uniform(8, 25))[..., None]
    # Stains.
    stain = np.clip(periodic_noise(rng, n, 2.2) - rng.uniform(1.2, 2.0), 0, None)
    img *= (1 - 0.25 * stain)[..., None]
    # Pits.
    for _ in range(int(rng.integers(50, 300))):
        x, y = rng.uniform(0, n, 2)
        for px, py in wrap_offsets(x, y, 2, n):
            cv2.circle(img, (int(px), int(py)), 1, tuple(float(v) * 0.6 for v in base), -1,
                       cv2.LINE_AA)
    return np.clip(img, 0, 255).astype(np.uint8), float(rng.uniform(2.5, 3.5))


def _sports_hall(rng: np.random.Generator) -> tuple[np.ndarray, float]:
    n = TILE
    if rng.random() < 0.3:   # poured rubber / PU sports floor
        base = np.array(rng.choice([[140, 90, 40], [60, 120, 60], [50, 90, 170], [120, 120, 120]]),
                        np.float32) * rng.uniform(0.8, 1.2)
        img = base + 6 * periodic_noise(rng, n, 2.5)[..., None] + \
            4 * rng.standard_normal((n, n, 1)).astype(np.float32)
        return np.clip(img, 0, 255).astype(np.uint8), float(rng.uniform(2.5, 3.5))
    # Parquet: planks along x, varying tone and grain.
    wood = np.array([60, 120, 185], np.float32) * rng.uniform(0.8, 1.15)
    plank_rows = int(rng.choice([24, 32]))
    ph = n / plank_rows
    grain = periodic_noise(rng, n, 2.0, aspect=12.0)
    fine = periodic_noise(rng, n, 1.0, aspect=20.0)
    img = np.zeros((n, n, 3), np.float32)
    for r in range(plank_rows):
        y0, y1 = int(round(r * ph)), int(round((r + 1) * ph))
        # Plank joints along the row (periodic: the last plank wraps to the first joint).
        x = float(rng.uniform(0, n))
        joints = [x]
        while True:
            x += rng.uniform(n * 0.25, n * 0.7)
            if x >= joints[0] + n - n * 0.15:
                break
            joints.append(x)
        ends = joints[1:] + [joints[0] + n]
        for a, b in zip(joints, ends, strict=True):
            tone = wood * rng.uniform(0.82, 1.15)
            for off in (-n, 0, n):
                ia, ib = int(max(0, round(a + off))), int(min(n, round(b + off)))
                if ib > ia:
                    img[y0:y1, ia:ib] = tone
            j = int(round(b)) % n
            img[y0:y1, j] *= 0.6
        img[y0] *= 0.7
    img *= (1 + 0.08 * grain[..., None] + 0.05 * fine[..., None])
    img += 3 * rng.standard_normal((n, n, 1)).astype(np.float32)
    return np.clip(img, 0, 255).astype(np.uint8), float(rng.uniform(2.0, 3.0))


def _photo(rng: np.random.Generator) -> tuple[np.ndarray, float]:
    """A real photograph of grass, gravel or brick (greyscale), seamless by mirroring, tinted
    towards a random natural ground colour (green, earth, grey, red brick)."""
    from hil.render.photos import GROUND_PHOTOS, photo, seamless_tile
    name = GROUND_PHOTOS[int(rng.integers(len(GROUND_PHOTOS)))]
    grey = seamless_tile(photo(name), TILE).astype(np.float32).mean(axis=2, keepdims=True)
    tints = {"grass": [[60, 140, 90], [50, 110, 120], [70, 120, 110]],
             "gravel": [[120, 125, 130], [95, 115, 140], [140, 140, 135]],
             "brick": [[70, 90, 150], [110, 115, 120], [60, 100, 140]]}[name]
    tint = np.asarray(tints[int(rng.integers(len(tints)))], np.float32) * rng.uniform(0.75, 1.2)
    img = grey / max(float(grey.mean()), 1.0) * tint
    return np.clip(img, 0, 255).astype(np.uint8), float(rng.uniform(1.5, 4.0))


_GENERATORS = {"grass": _grass, "mud": _mud, "asphalt": _asphalt, "stone": _stone,
               "concrete": _concrete, "sports_hall": _sports_hall, "photo": _photo}


@lru_cache(maxsize=64)
def ground_texture(kind: str, variant: int = 0) -> GroundTexture:
    """The (cached) texture of a ground ``kind`` (one of :data:`GROUND_KINDS`) and ``variant``."""
    if kind not in _GENERATORS:
        raise ValueError(f"unknown scene kind {kind!r}; expected one of {GROUND_KINDS}")
    seed = [GROUND_KINDS.index(kind), int(variant), 0x6E0D]
    rng = np.random.default_rng(seed)
    detail, metres = _GENERATORS[kind](rng)
    detail = np.ascontiguousarray(detail)
    macro_n = 128
    amp = {"grass": 0.25, "mud": 0.28, "asphalt": 0.14, "stone": 0.13, "concrete": 0.15,
           "sports_hall": 0.07, "photo": 0.12}[kind]
    lum = periodic_noise(rng, macro_n, 2.4)
    chroma = periodic_noise(rng, (macro_n, macro_n), 3.0)
    macro = np.empty((macro_n, macro_n, 3), np.float32)
    macro[..., 0] = 1 + amp * lum - 0.3 * amp * chroma
    macro[..., 1] = 1 + amp * lum
    macro[..., 2] = 1 + amp * lum + 0.3 * amp * chroma
    blurred = cv2.GaussianBlur(detail, (0, 0), 2.5, borderType=cv2.BORDER_WRAP) \
        if False else _wrap_blur(detail, 2.5)
    return GroundTexture(kind=kind, variant=int(variant), detail=detail, metres=metres,
                         macro=np.clip(macro, 0.5, 1.5), macro_metres=float(rng.uniform(18, 30)),
                         blurred=blurred)


def _wrap_blur(img: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian blur of a periodic tile (pads by wrapping, blurs, crops)."""
    pad = int(3 * sigma) + 1
    big = np.pad(img, ((pad, pad), (pad, pad), (0, 0)), mode="wrap")
    out = cv2.GaussianBlur(big, (0, 0), sigma)
    return np.ascontiguousarray(out[pad:-pad, pad:-pad])
