"""The crawler UGV model: deck box with the paper's dimensions, lower hull, two tracks along the
sides, and details that make the front differ from the rear.

Frame F^R (metres): origin at the UGV centre, X starboard, Y forward, Z up; the deck's top face
spans x in [-W/2, W/2], y in [-L/2, L/2] at z = +H/2 (its corners are k1..k4), the tracks touch
the ground at z = -H/2.

Front (+Y): a sensor head with a lens on top, two headlights and a grille on the front face.
Rear (-Y): a hatch with a carry handle, a mast with a beacon and a whip antenna, tail lights and a
connector panel on the rear face. Lid seams and bolts on the top; road wheels on the tracks.

Appearance families (:data:`APPEARANCE_FAMILIES`), one block of livery indices each
(:func:`livery_index`): "classic" (the painted liveries above), "paper" (the paper's real UGV:
dark body, red-and-white diagonal reflective tape along the top edges, two white target discs,
small black boxes on top, no mast), "random" (any colour, random tape, decals, long bands and
payloads: domain randomisation), "bright" (saturated colours with racing stripes) and "camo"
(dull military camouflage blotches, top and sides); the last two are held out of training by
the transfer protocol (camo since renderer 18, a family no design change has been probed on).
Every family keeps the front (+Y) different from the
rear: the sensor head (or the paper UGV's sensor) sits at the front; the random family's
payloads sit on either half (renderer 19), the other families' on the front half.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import cv2
import numpy as np

from hil.render.mesh import Face, Part, box, extrude_x, quad
from hil.render.noise import periodic_noise
from hil.render.photos import PHOTOS, photo

#: Livery base colours (BGR): olive, dark green, sand, black, grey, safety orange, navy, white.
LIVERY_COLOURS = ((55, 95, 90), (50, 80, 55), (115, 160, 190), (38, 38, 40), (110, 112, 108),
                  (30, 120, 215), (110, 65, 35), (185, 188, 185))
PX_PER_M = 500.0
#: Appearance families; livery indices ``FAMILY_STRIDE * i + k`` belong to family i.
APPEARANCE_FAMILIES = ("classic", "paper", "random", "bright", "camo")
FAMILY_STRIDE = 1000


def livery_index(family: str, k: int) -> int:
    """Livery index of variant ``k`` (0 <= k < FAMILY_STRIDE) of appearance ``family``."""
    if family not in APPEARANCE_FAMILIES:
        raise ValueError(f"unknown appearance family {family!r}; expected one of "
                         f"{APPEARANCE_FAMILIES}")
    return APPEARANCE_FAMILIES.index(family) * FAMILY_STRIDE + int(k) % FAMILY_STRIDE


def family_of(index: int) -> str:
    """The appearance family of livery ``index``."""
    i = int(index) // FAMILY_STRIDE
    if not 0 <= i < len(APPEARANCE_FAMILIES):
        raise ValueError(f"livery index {index} is outside every appearance family")
    return APPEARANCE_FAMILIES[i]


@dataclass(frozen=True)
class Livery:
    """Paint scheme of one UGV: colours and the face textures (BGR uint8)."""

    index: int
    body: tuple[float, float, float]
    textures: dict[str, np.ndarray] = field(repr=False)


def _paint(rng: np.random.Generator, w: int, h: int, colour) -> np.ndarray:
    base = np.asarray(colour, np.float32)
    wear = periodic_noise(rng, (h, w), 2.5)
    fine = rng.standard_normal((h, w)).astype(np.float32)
    img = base * (1 + 0.06 * wear[..., None]) + 4 * fine[..., None]
    dirt = np.clip(periodic_noise(rng, (h, w), 2.0) - 0.8, 0, None)[..., None]
    img = img * (1 - 0.25 * dirt) + np.array([50, 70, 90], np.float32) * 0.25 * dirt
    return img


def _top_texture(rng, colour, W, L) -> np.ndarray:
    w, h = int(W * PX_PER_M), int(L * PX_PER_M)   # texture x = UGV x, texture up = UGV +y
    img = _paint(rng, w, h, colour)
    dark = tuple(float(c) * 0.45 for c in colour)
    m = int(0.012 * PX_PER_M)
    cv2.rectangle(img, (m, m), (w - 1 - m, h - 1 - m), dark, 1, cv2.LINE_AA)
    # Lid seams: front lid (near the top of the texture = front) and a middle seam.
    def y_of(yr):  # UGV y (m) -> texture row
        return int(round((L / 2 - yr) * PX_PER_M))
    for yr in (L / 2 - 0.17, -0.03):
        cv2.line(img, (m, y_of(yr)), (w - 1 - m, y_of(yr)), dark, 2, cv2.LINE_AA)
    # Front lid slightly different shade.
    img[m + 1:y_of(L / 2 - 0.17) - 1, m + 1:w - 1 - m] *= 1.07
    # Bolts at lid corners.
    for yr in (L / 2 - 0.03, L / 2 - 0.15, -0.01, -0.05, -L / 2 + 0.03):
        for xr in (-W / 2 + 0.03, W / 2 - 0.03):
            c = (int((xr + W / 2) * PX_PER_M), y_of(yr))
            cv2.circle(img, c, 3, tuple(float(v) * 0.6 for v in colour), -1, cv2.LINE_AA)
            cv2.circle(img, (c[0] - 1, c[1] - 1), 1, tuple(min(255.0, float(v) * 1.5 + 30)
                                                          for v in colour), -1, cv2.LINE_AA)
    # Vent slots on the front lid, starboard side.
    for i in range(5):
        x0 = int((W / 2 - 0.13) * PX_PER_M) + i * 9
        cv2.rectangle(img, (x0, y_of(L / 2 - 0.05)), (x0 + 4, y_of(L / 2 - 0.12)),
                      (25, 25, 25), -1, cv2.LINE_AA)
    # A warning label on the rear port quarter.
    lx, ly = int(0.05 * PX_PER_M), y_of(-L / 2 + 0.09)
    cv2.rectangle(img, (lx, ly - 18), (lx + 34, ly), (30, 200, 230), -1, cv2.LINE_AA)
    cv2.rectangle(img, (lx + 3, ly - 15), (lx + 31, ly - 3), (20, 20, 20), 1, cv2.LINE_AA)
    # Edge wear: lighter rim.
    rim = np.zeros((h, w), np.float32)
    cv2.rectangle(rim, (0, 0), (w - 1, h - 1), 1.0, 3)
    img = img * (1 + 0.15 * rim[..., None])
    return np.clip(img, 0, 255).astype(np.uint8)


def _front_texture(rng, colour, W, Hd) -> np.ndarray:
    w, h = int(W * PX_PER_M), int(Hd * PX_PER_M)
    img = _paint(rng, w, h, tuple(float(c) * 0.8 for c in colour))
    # Black bumper band at the bottom, grille slots in the middle.
    cv2.rectangle(img, (0, h - 12), (w - 1, h - 1), (28, 28, 30), -1)
    for i in range(9):
        x0 = w // 2 - 45 + i * 10
        cv2.rectangle(img, (x0, 8), (x0 + 5, h - 18), (20, 20, 22), -1, cv2.LINE_AA)
    return np.clip(img, 0, 255).astype(np.uint8)


def _rear_texture(rng, colour, W, Hd) -> np.ndarray:
    w, h = int(W * PX_PER_M), int(Hd * PX_PER_M)
    img = _paint(rng, w, h, colour)
    # Connector panel with round plugs, a tow eye below.
    cv2.rectangle(img, (w // 2 - 40, 6), (w // 2 + 40, h - 10), (45, 45, 48), -1, cv2.LINE_AA)
    for i in range(3):
        cv2.circle(img, (w // 2 - 24 + 24 * i, h // 2 - 2), 7, (90, 95, 100), -1, cv2.LINE_AA)
        cv2.circle(img, (w // 2 - 24 + 24 * i, h // 2 - 2), 3, (20, 20, 20), -1, cv2.LINE_AA)
    cv2.rectangle(img, (0, h - 6), (w - 1, h - 1), (30, 30, 30), -1)
    return np.clip(img, 0, 255).astype(np.uint8)


def _side_texture(rng, colour, L, Hd) -> np.ndarray:
    w, h = int(L * PX_PER_M), int(Hd * PX_PER_M)
    img = _paint(rng, w, h, tuple(float(c) * 0.92 for c in colour))
    cv2.line(img, (0, h - 4), (w - 1, h - 4), tuple(float(c) * 0.5 for c in colour), 2)
    # Recessed side handle and a small ID plate.
    cv2.rectangle(img, (w // 2 - 35, 12), (w // 2 + 35, 26), (25, 25, 25), -1, cv2.LINE_AA)
    cv2.rectangle(img, (40, 10), (80, 28), (200, 200, 200), -1, cv2.LINE_AA)
    return np.clip(img, 0, 255).astype(np.uint8)


def track_profile(L: float, H: float, deck_bottom: float) -> np.ndarray:
    """Convex y-z outline of a track (counter-clockwise, y right, z up), metres."""
    zb, zt = -H / 2, deck_bottom
    lf = L / 2 + 0.015
    a = L / 2 - 0.075
    return np.array([[-a, zb], [a, zb], [lf - 0.012, zb + 0.05], [lf, zb + 0.085],
                     [lf - 0.02, zt], [-lf + 0.02, zt], [-lf, zb + 0.085],
                     [-lf + 0.012, zb + 0.05]])


def _track_band(profile: np.ndarray, base: float, band: tuple, band_px: int, lug: tuple,
                lug_spacing_px: float):
    """A track-side texture over the profile's (y, z) bounding box (m): a ``base`` grey canvas
    with the rubber band drawn along the profile and tread lugs every ``lug_spacing_px``.
    Returns the canvas (float32) and the (y, z) m -> (col, row) px mapping."""
    ymin, zmin = profile.min(axis=0)
    ymax, zmax = profile.max(axis=0)
    w, h = int((ymax - ymin) * PX_PER_M), int((zmax - zmin) * PX_PER_M)
    img = np.full((h, w, 3), base, np.float32)

    def to_px(y: float, z: float) -> tuple[int, int]:
        return int(round((y - ymin) * PX_PER_M)), int(round((zmax - z) * PX_PER_M))

    poly = np.array([to_px(y, z) for y, z in profile], np.int32)
    cv2.polylines(img, [poly], True, band, band_px, cv2.LINE_AA)
    for i in range(len(poly)):
        p, q = poly[i].astype(float), poly[(i + 1) % len(poly)].astype(float)
        n = int(np.linalg.norm(q - p) / lug_spacing_px)
        for t in np.linspace(0, 1, max(n, 1), endpoint=False):
            c = p + (q - p) * t
            cv2.circle(img, (int(c[0]), int(c[1])), 2, lug, -1, cv2.LINE_AA)
    return img, to_px


def _track_texture(profile: np.ndarray) -> np.ndarray:
    """Texture over the profile's bounding box: rubber band with lugs, road wheels, sprocket."""
    img, to_px = _track_band(profile, 34, (22, 22, 24), 12, (55, 55, 58), 11)
    ymin, zmin = profile.min(axis=0)
    ymax = profile[:, 0].max()
    # Road wheels along the bottom, a sprocket at the rear (left of the texture: -y) and an idler.
    r = int(0.036 * PX_PER_M)
    zc = zmin + 0.045
    for yw in np.linspace(ymin + 0.17, ymax - 0.17, 4):
        c = to_px(yw, zc)
        cv2.circle(img, c, r, (70, 72, 76), -1, cv2.LINE_AA)
        cv2.circle(img, c, r - 6, (95, 98, 102), -1, cv2.LINE_AA)
        cv2.circle(img, c, 5, (30, 30, 32), -1, cv2.LINE_AA)
    for yw, rr, teeth in ((ymin + 0.055, 0.042, 10), (ymax - 0.055, 0.036, 0)):
        c = to_px(yw, zmin + 0.075)
        rp = int(rr * PX_PER_M)
        cv2.circle(img, c, rp, (80, 82, 88), -1, cv2.LINE_AA)
        for k in range(teeth):
            a = 2 * np.pi * k / teeth
            e = (int(c[0] + (rp + 3) * np.cos(a)), int(c[1] + (rp + 3) * np.sin(a)))
            cv2.line(img, c, e, (60, 62, 66), 3, cv2.LINE_AA)
        cv2.circle(img, c, rp // 2, (40, 40, 44), -1, cv2.LINE_AA)
    return np.clip(img, 0, 255).astype(np.uint8)


def _paper_track_texture(profile: np.ndarray, grey: float) -> np.ndarray:
    """The real UGV's track side: black rubber band with tread lugs, light road wheels in
    pairs along the bottom, a toothed drive sprocket and an idler at the ends."""
    img, to_px = _track_band(profile, 24, (14, 14, 15), 14, (48, 48, 50), 9)
    ymin, zmin = profile.min(axis=0)
    ymax = profile[:, 0].max()
    g = float(grey)
    r = int(0.027 * PX_PER_M)
    zc = zmin + 0.032
    centres = np.linspace(ymin + 0.13, ymax - 0.13, 4)
    for yb in centres:                  # bogies: two wheels each
        for dy in (-0.031, 0.031):
            c = to_px(yb + dy, zc)
            cv2.circle(img, c, r, (g, g, g * 1.02), -1, cv2.LINE_AA)
            cv2.circle(img, c, r, (g * 0.45,) * 3, 2, cv2.LINE_AA)
            cv2.circle(img, c, r // 3, (g * 0.6,) * 3, -1, cv2.LINE_AA)
    for yw, rr, teeth in ((ymin + 0.05, 0.04, 12), (ymax - 0.05, 0.036, 0)):
        c = to_px(yw, zmin + 0.07)
        rp = int(rr * PX_PER_M)
        cv2.circle(img, c, rp, (g * 0.5,) * 3, -1, cv2.LINE_AA)
        for k in range(teeth):
            a = 2 * np.pi * k / teeth
            e = (int(c[0] + (rp + 3) * np.cos(a)), int(c[1] + (rp + 3) * np.sin(a)))
            cv2.line(img, c, e, (g * 0.35,) * 3, 3, cv2.LINE_AA)
        cv2.circle(img, c, rp // 2, (g * 0.75,) * 3, -1, cv2.LINE_AA)
    return np.clip(img, 0, 255).astype(np.uint8)


def _diagonal_tape(img: np.ndarray, x0: int, y0: int, x1: int, y1: int, period: int,
                   colours: tuple[tuple[float, float, float], tuple[float, float, float]],
                   angle_sign: int) -> None:
    """Fill the rectangle [x0, x1) x [y0, y1) of ``img`` with diagonal stripes of two colours
    (reflective warning tape), ``period`` px per stripe pair."""
    if x1 <= x0 or y1 <= y0:
        return
    yy, xx = np.mgrid[y0:y1, x0:x1]
    phase = ((xx + angle_sign * yy) % period) < period / 2
    img[y0:y1, x0:x1][phase] = colours[0]
    img[y0:y1, x0:x1][~phase] = colours[1]


def _target_disc(img: np.ndarray, c: tuple[int, int], r: int, rng: np.random.Generator) -> None:
    """A white circular marker with black rings and a centre mark (the real UGV's top discs)."""
    white = tuple(float(v) for v in rng.uniform(215, 250, 3))
    cv2.circle(img, c, r, white, -1, cv2.LINE_AA)
    ink = (20.0, 20.0, 20.0)
    cv2.circle(img, c, max(int(r * 0.55), 2), ink, max(r // 8, 1), cv2.LINE_AA)
    if rng.random() < 0.6:
        accent = [(40.0, 40.0, 200.0), (160.0, 80.0, 30.0), ink][int(rng.integers(3))]
        cv2.circle(img, c, max(int(r * 0.3), 2), accent, -1, cv2.LINE_AA)
    if rng.random() < 0.5:
        cv2.line(img, (c[0] - r, c[1]), (c[0] + r, c[1]), ink, 1, cv2.LINE_AA)
        cv2.line(img, (c[0], c[1] - r), (c[0], c[1] + r), ink, 1, cv2.LINE_AA)


def _tape_colours(rng: np.random.Generator, family: str):
    if family == "paper":
        return (30.0, 30.0, float(rng.uniform(190, 235))), tuple(
            float(v) for v in rng.uniform(205, 245, 3))
    pairs = [((30, 30, 220), (235, 235, 235)), ((20, 20, 20), (40, 210, 240)),
             ((235, 235, 235), (30, 30, 30)), ((30, 160, 240), (40, 40, 40))]
    a, b = pairs[int(rng.integers(len(pairs)))]
    return tuple(float(v) for v in a), tuple(float(v) for v in b)


def _family_top_texture(rng: np.random.Generator, family: str, colour, W: float, L: float
                        ) -> np.ndarray:
    """Top face of the paper / random / bright families (texture x = UGV x, up = front)."""
    w, h = int(W * PX_PER_M), int(L * PX_PER_M)
    img = _paint(rng, w, h, colour)
    if family == "random" and rng.random() < PHOTO_SKIN_SHARE:
        img = _photo_skin(rng, w, h, colour)

    def row(yr: float) -> int:   # UGV y (m) -> texture row
        return int(round((L / 2 - yr) * PX_PER_M))

    def col(xr: float) -> int:   # UGV x (m) -> texture column
        return int(round((xr + W / 2) * PX_PER_M))

    tape = family == "paper" or (family == "random" and rng.random() < 0.6)
    tw = 0
    if tape:
        colours = _tape_colours(rng, family)
        # The paper's UGV: wide tape (~5-7 cm) in big diagonal blocks (~10-15 cm a pair).
        wide = family == "paper"
        tw = int(rng.uniform(*((0.045, 0.07) if wide else (0.03, 0.05))) * PX_PER_M)
        period = int(rng.uniform(*((0.12, 0.2) if wide else (0.04, 0.08))) * PX_PER_M)
        full = rng.random() < (0.3 if wide else 0.5)
        seg = int(rng.uniform(0.15, 0.3) * PX_PER_M)
        for x0 in (0, w - tw):            # along both long edges
            sign = 1 if x0 == 0 else -1
            if full:
                _diagonal_tape(img, x0, 0, x0 + tw, h, period, colours, sign)
            else:                         # corner pieces, as on the paper's UGV
                _diagonal_tape(img, x0, 0, x0 + tw, seg, period, colours, sign)
                _diagonal_tape(img, x0, h - seg, x0 + tw, h, period, colours, -sign)
        if not wide and rng.random() < 0.3:   # and the short edges (not on the paper's)
            for y0 in (0, h - tw):
                _diagonal_tape(img, tw, y0, w - tw, y0 + tw, period, colours, 1)
    if family in ("paper", "random") and (family == "paper" or rng.random() < 0.5):
        # Two large white target discs side by side (the paper's: ~1/3 of the width each).
        r_m = rng.uniform(0.05, 0.075) if family == "paper" else rng.uniform(0.04, 0.065)
        r = int(r_m * PX_PER_M)
        xd = min(rng.uniform(0.08, 0.13), W / 2 - tw / PX_PER_M - r_m - 0.005)
        yd = rng.uniform(-0.15, 0.03)    # discs in the rear half, payload at the front
        for xs in (-xd, xd):
            _target_disc(img, (col(xs), row(yd)), r, rng)
    if family == "bright":
        stripe = (235.0, 235.0, 235.0) if rng.random() < 0.7 else (25.0, 25.0, 25.0)
        sw = int(rng.uniform(0.04, 0.09) * PX_PER_M)
        gap = int(rng.uniform(0.01, 0.03) * PX_PER_M)
        for xc in (w // 2 - gap - sw, w // 2 + gap):
            cv2.rectangle(img, (xc, 0), (xc + sw, h - 1), stripe, -1)
        cv2.circle(img, (col(0.0), row(-0.15)), int(0.07 * PX_PER_M), stripe, -1, cv2.LINE_AA)
    if family == "camo":
        _camouflage(rng, img, colour)
    if family == "random" and rng.random() < RANDOM_BAND_SHARE:
        _long_bands(rng, img)
    if family == "random":
        for _ in range(int(rng.integers(0, 7))):
            c = tuple(float(v) for v in rng.uniform(0, 255, 3))
            p = (int(rng.uniform(0, w)), int(rng.uniform(0, h)))
            if rng.random() < 0.5:
                q = (p[0] + int(rng.uniform(10, 80)), p[1] + int(rng.uniform(5, 60)))
                cv2.rectangle(img, p, q, c, -1, cv2.LINE_AA)
            else:
                cv2.circle(img, p, int(rng.uniform(5, 30)), c, -1, cv2.LINE_AA)
    # Mud and dust: a few soft light blotches.
    if rng.random() < 0.4:
        dust = np.clip(periodic_noise(rng, (h, w), 2.0) - 0.6, 0, None)[..., None]
        img = img * (1 - 0.5 * dust) + np.array([120, 135, 150], np.float32) * 0.5 * dust
    if family != "paper":  # a painted front edge keeps the front apart from the rear
        cv2.rectangle(img, (0, 0), (w - 1, int(0.02 * PX_PER_M)),
                      tuple(float(c) * 0.5 for c in colour), -1)
    return np.clip(img, 0, 255).astype(np.uint8)


def _camouflage(rng: np.random.Generator, img: np.ndarray, body) -> None:
    """Paint 2-3 layers of soft-edged camouflage blotches over ``img`` (float BGR, in place):
    each layer one of :data:`CAMO_COLOURS` other than the nearest to ``body``, where a smooth
    tileable noise field (spectral exponent 3-4) lies above a threshold; on the top face the
    blotches measure from a few cm to about 25 cm (median ~3 cm, 90th percentile ~24 cm)."""
    h, w = img.shape[:2]
    near = int(np.argmin([np.abs(np.subtract(c, body)).sum() for c in CAMO_COLOURS]))
    others = [c for k, c in enumerate(CAMO_COLOURS) if k != near]
    for k in rng.permutation(len(others))[:int(rng.integers(2, 4))]:
        field = periodic_noise(rng, (h, w), float(rng.uniform(3.0, 4.0)))
        mask = np.clip((field - rng.uniform(0.2, 0.7)) * 4.0, 0.0, 1.0)[..., None]
        img[:] = img * (1.0 - mask) + np.asarray(others[int(k)], np.float32) * mask


#: Share of "random" family tops painted with long bands (racing stripes, a contrasting centre
#: panel, cross bands): edges inside the top that run its whole length or width and meet its
#: outline, which an outline-following detector must learn not to take for the UGV's edges.
RANDOM_BAND_SHARE = 0.35


def _long_bands(rng: np.random.Generator, img: np.ndarray) -> None:
    """Paint 1-3 bands across the whole top texture ``img`` (in place): mostly along the UGV
    (texture columns, full height), else across it (rows, full width); 2-10 cm wide, one
    colour (white, black or any) for all, a pair mirrored about the centre line half the time.
    Texture rows run front (0) to rear, as in :func:`_family_top_texture`."""
    h, w = img.shape[:2]
    along = rng.random() < 0.75
    span = w if along else h
    colour = ((235.0, 235.0, 235.0), (25.0, 25.0, 25.0),
              tuple(float(v) for v in rng.uniform(0, 255, 3)))[int(rng.integers(3))]
    width = int(rng.uniform(0.02, 0.10) * PX_PER_M)
    if rng.random() < 0.5:   # a mirrored pair about the centre line, as racing stripes
        gap = int(rng.uniform(0.005, 0.06) * PX_PER_M)
        starts = [span // 2 - gap - width, span // 2 + gap]
    else:
        starts = [int(rng.uniform(0, span - width)) for _ in range(int(rng.integers(1, 4)))]
    for a in starts:
        a = int(np.clip(a, 0, span - 1))
        if along:
            cv2.rectangle(img, (a, 0), (a + width, h - 1), colour, -1)
        else:
            cv2.rectangle(img, (0, a), (w - 1, a + width), colour, -1)


#: Share of "random" family UGVs whose top and sides are a photograph (tinted by the body
#: colour) instead of paint: texture that says nothing, so that only the shape tells a UGV.
PHOTO_SKIN_SHARE = 0.4


def _photo_skin(rng: np.random.Generator, w: int, h: int, colour) -> np.ndarray:
    """A random crop of one of the shipped photographs (:mod:`hil.render.photos`) resized to
    ``w`` x ``h`` texture pixels and blended with ``colour`` (BGR); float32."""
    name = sorted(PHOTOS)[int(rng.integers(len(PHOTOS)))]
    src = photo(name)
    sh, sw = src.shape[:2]
    scale = rng.uniform(0.2, 0.8)
    cw = max(8, min(sw, int(sw * scale)))
    ch = max(8, min(sh, int(cw * h / max(w, 1))))
    x0, y0 = int(rng.integers(0, sw - cw + 1)), int(rng.integers(0, sh - ch + 1))
    crop = cv2.resize(src[y0:y0 + ch, x0:x0 + cw], (w, h), interpolation=cv2.INTER_AREA)
    a = rng.uniform(0.5, 1.0)
    return crop.astype(np.float32) * a + np.asarray(colour, np.float32) * (1.0 - a)


def _family_side_texture(rng: np.random.Generator, family: str, colour, length: float,
                         Hd: float) -> np.ndarray:
    w, h = int(length * PX_PER_M), int(Hd * PX_PER_M)
    img = _paint(rng, w, h, tuple(float(c) * 0.9 for c in colour))
    if family == "random" and rng.random() < PHOTO_SKIN_SHARE:
        img = _photo_skin(rng, w, h, tuple(float(c) * 0.9 for c in colour))
    if family == "camo":
        _camouflage(rng, img, colour)
    if family == "random" and rng.random() < 0.6:   # the paper's UGV has no tape on its sides
        colours = _tape_colours(rng, family)
        tw = max(int(rng.uniform(0.015, 0.03) * PX_PER_M), 3)
        _diagonal_tape(img, 0, 0, w, tw, int(0.06 * PX_PER_M), colours, 1)
    return np.clip(img, 0, 255).astype(np.uint8)


@dataclass(frozen=True)
class PaperLayout:
    """Where things sit on the top plate of one "paper" UGV (the authors' real crawler, from
    the UGVKP frames), metres in F^R (x starboard, y forward).

    Measured on the four UGVKP frames in tests/data/real_ugv rectified to the top plate: red-and-
    white reflective tape along both long edges (red ends, a short red block in the middle,
    white between; each side its own stretch, rarely the full length), two large white target
    discs side by side a little AHEAD of the middle (they overlap the tape's inner edge), a
    black sensor with a dark red top between them, a dark screen panel in the front quarter
    (port of the centre), at the rear edge a red stop button between two round black knobs, a
    hinge line with two latches behind the discs, a black box on the rear starboard corner (k3)
    and a small flat one on the front starboard corner (k4), and a thin top plate with a
    chamfered edge over a black hull (its front face flush with the plate) on two black tracks
    with light road wheels.
    """

    tape_w: float
    tape_block: float
    tape_slant: float                                  # block edge offset across the tape, m
    tape_span: tuple[tuple[float, float], tuple[float, float]]   # (y0, y1) port, starboard
    tape_mid: float                                    # the middle red block's length, m
    disc_r: float
    disc_x: float
    disc_y: float
    sensor: tuple[float, float, float, float]          # x, y, half size, height
    sensor_top: tuple[float, float]                    # half size, height
    panel: tuple[float, float, float, float]           # x, y, half width, half depth
    button: tuple[float, float, float]                 # x, y, half size
    knobs: tuple[tuple[float, float, float, float], ...]   # x, y, half size, height
    rear_box: tuple[float, float, float, float, float]     # x0, x1, y0, y1, height
    front_box: tuple[float, float, float, float, float]    # x0, x1, y0, y1, height
    bevel: float
    deck_h: float
    track_w: float
    wheel_grey: float


@lru_cache(maxsize=64)
def paper_layout(index: int, W: float = 0.48, L: float = 0.72) -> PaperLayout:
    """The deterministic top-plate layout of "paper" livery ``index``."""
    rng = np.random.default_rng([int(index), 0x9A9E])
    tape_w = float(rng.uniform(0.05, 0.07))
    spans = []
    for _ in range(2):
        if rng.random() < 0.2:
            spans.append((-L / 2, L / 2))
        else:
            spans.append((float(-L / 2 + rng.uniform(0.0, 0.14)),
                          float(L / 2 - rng.uniform(0.0, 0.2))))
    disc_r = float(rng.uniform(0.082, 0.095))
    disc_x = float(W / 2 - tape_w - disc_r + rng.uniform(0.005, 0.03))
    disc_y = float(rng.uniform(0.0, 0.06))   # a little ahead of the middle (real frames)
    s_half = float(rng.uniform(0.025, 0.036))
    sensor = (float(rng.uniform(-0.02, 0.02)), float(disc_y + rng.uniform(-0.02, 0.02)), s_half,
              float(rng.uniform(0.03, 0.05)))
    sensor_top = (float(s_half * rng.uniform(0.6, 0.85)), float(rng.uniform(0.015, 0.035)))
    panel = (float(rng.uniform(-0.08, 0.0)), float(L / 2 - rng.uniform(0.1, 0.14)),
             float(rng.uniform(0.06, 0.085)), float(rng.uniform(0.035, 0.05)))
    button = (float(rng.uniform(-0.04, 0.03)), float(-L / 2 + rng.uniform(0.03, 0.06)),
              float(rng.uniform(0.012, 0.018)))
    # Two round black knobs flanking the stop button in a row along the rear edge, and two
    # small latches on the hinge line of the rear lid behind the discs.
    knobs = []
    for side in (-1, 1):
        kh = float(rng.uniform(0.018, 0.028))
        knobs.append((float(button[0] + side * rng.uniform(0.065, 0.095)),
                      float(button[1] + rng.uniform(-0.012, 0.012)), kh,
                      float(rng.uniform(0.01, 0.02))))
    hinge_y = disc_y - disc_r - 0.012
    for lx in (-0.06, 0.06):
        knobs.append((float(lx + rng.uniform(-0.02, 0.02)), float(hinge_y - 0.008),
                      float(rng.uniform(0.008, 0.012)), float(rng.uniform(0.008, 0.015))))
    # Black box at the rear starboard corner (k3) and a small flat one at the front starboard
    # corner (k4); the starboard tape runs between them.
    rsx, rsy = float(rng.uniform(0.07, 0.1)), float(rng.uniform(0.05, 0.075))
    rear_box = (W / 2 - 0.008 - rsx, W / 2 - 0.008, -L / 2 + 0.008, -L / 2 + 0.008 + rsy,
                float(rng.uniform(0.03, 0.05)))
    fsx, fsy = float(rng.uniform(0.06, 0.09)), float(rng.uniform(0.035, 0.055))
    fx1 = W / 2 - float(rng.uniform(0.008, tape_w))
    front_box = (fx1 - fsx, fx1, L / 2 - 0.01 - fsy, L / 2 - 0.01,
                 float(rng.uniform(0.012, 0.022)))
    (p0, p1), (s0, s1) = spans
    spans[1] = (max(s0, rear_box[3] + 0.005), min(s1, front_box[2] - 0.005))
    return PaperLayout(
        tape_w=tape_w, tape_block=float(rng.uniform(0.065, 0.1)),
        tape_mid=float(rng.uniform(0.025, 0.06)),
        tape_slant=float(rng.uniform(-0.008, 0.008)), tape_span=(spans[0], spans[1]),
        disc_r=disc_r, disc_x=disc_x, disc_y=disc_y, sensor=sensor, sensor_top=sensor_top,
        panel=panel, button=button, knobs=tuple(knobs), rear_box=rear_box,
        front_box=front_box, bevel=float(rng.uniform(0.008, 0.016)),
        deck_h=float(rng.uniform(0.07, 0.09)), track_w=float(rng.uniform(0.07, 0.09)),
        wheel_grey=float(rng.uniform(120, 190)))


def _end_red_tape(img: np.ndarray, c0: int, c1: int, r0: int, r1: int, end: int, mid: int,
                  slant: int, colours) -> None:
    """The real UGV's tape on columns [c0, c1), rows [r0, r1): a red block of ``end`` px at
    each end, a short red block of ``mid`` px in the middle and white between (R W R W R)."""
    if c1 <= c0 or r1 <= r0:
        return
    rr, cc = np.mgrid[r0:r1, c0:c1].astype(np.float32)
    n = r1 - r0
    t = rr - r0 + slant * ((cc - c0) / max(c1 - c0, 1) - 0.5)
    e = min(end, n // 4)
    red = (t < e) | (t >= n - e) | (np.abs(t - n / 2) < mid / 2)
    roi = img[r0:r1, c0:c1]
    roi[red] = colours[0]
    roi[~red] = colours[1]


def _paper_disc(img: np.ndarray, c: tuple[int, int], r: int, rng: np.random.Generator) -> None:
    """The real UGV's target disc: white, a thin grey ring near the rim, grey laurel arcs and
    a small blue-and-red emblem in the middle."""
    white = tuple(float(v) for v in rng.uniform(225, 252) * np.ones(3) + rng.normal(0, 3, 3))
    cv2.circle(img, c, r, white, -1, cv2.LINE_AA)
    grey = tuple(float(v) * 0.82 for v in white)
    cv2.circle(img, c, int(r * 0.88), grey, max(r // 20, 1), cv2.LINE_AA)
    for side in (-1, 1):   # laurel arcs
        cv2.ellipse(img, c, (int(r * 0.55), int(r * 0.55)), 90 - side * 90, -55, 55,
                    tuple(float(v) * 0.85 for v in white), max(r // 12, 1), cv2.LINE_AA)
    cv2.ellipse(img, c, (int(r * 0.3), int(r * 0.22)), 0, 0, 360, (170.0, 110.0, 60.0), -1,
                cv2.LINE_AA)
    cv2.ellipse(img, c, (int(r * 0.3), int(r * 0.08)), 0, 0, 360, (60.0, 50.0, 190.0), -1,
                cv2.LINE_AA)


def _paper_top_texture(rng: np.random.Generator, lay: PaperLayout, colour, W: float, L: float
                       ) -> np.ndarray:
    """Top plate of the paper family (texture x = UGV x, up = front)."""
    w, h = int(W * PX_PER_M), int(L * PX_PER_M)
    img = _paint(rng, w, h, colour)

    def row(yr: float) -> int:
        return int(round((L / 2 - yr) * PX_PER_M))

    def col(xr: float) -> int:
        return int(round((xr + W / 2) * PX_PER_M))

    lighter = tuple(min(255.0, float(c) * 1.35 + 6) for c in colour)
    darker = tuple(float(c) * 0.55 for c in colour)
    # Raised rear panel outline and the hinge line behind the discs.
    ry = lay.disc_y - lay.disc_r - 0.012
    cv2.rectangle(img, (col(-0.14), row(ry)), (col(0.1), row(-L / 2 + 0.025)), lighter, 1,
                  cv2.LINE_AA)
    cv2.line(img, (col(-W / 2 + lay.tape_w + 0.01), row(ry)),
             (col(W / 2 - lay.tape_w - 0.01), row(ry)), darker, 2, cv2.LINE_AA)
    # Front screen panel: dark glass in a lighter frame.
    px, py, phw, phd = lay.panel
    cv2.rectangle(img, (col(px - phw), row(py + phd)), (col(px + phw), row(py - phd)), lighter,
                  -1, cv2.LINE_AA)
    m = 0.012
    cv2.rectangle(img, (col(px - phw + m), row(py + phd - m)),
                  (col(px + phw - m), row(py - phd + m)), (22.0, 24.0, 24.0), -1, cv2.LINE_AA)
    # Tape along both long edges.
    red = (float(rng.uniform(30, 60)), float(rng.uniform(30, 60)), float(rng.uniform(185, 235)))
    white = tuple(float(v) for v in rng.uniform(215, 245) * np.ones(3) + rng.normal(0, 4, 3))
    tw = int(round(lay.tape_w * PX_PER_M))
    blk = int(round(lay.tape_block * PX_PER_M))
    sl = int(round(lay.tape_slant * PX_PER_M))
    for (y0, y1), c0 in zip(lay.tape_span, (0, w - tw), strict=True):
        _end_red_tape(img, c0, c0 + tw, row(y1), row(y0), blk, int(round(lay.tape_mid * PX_PER_M)),
                      sl if c0 == 0 else -sl, (red, white))
    # The two discs, over the tape's inner edge.
    r = int(round(lay.disc_r * PX_PER_M))
    for xs in (-lay.disc_x, lay.disc_x):
        _paper_disc(img, (col(xs), row(lay.disc_y)), r, rng)
    if rng.random() < 0.5:   # dust
        dust = np.clip(periodic_noise(rng, (h, w), 2.0) - 0.6, 0, None)[..., None]
        img = img * (1 - 0.4 * dust) + np.array([120, 135, 150], np.float32) * 0.4 * dust
    return np.clip(img, 0, 255).astype(np.uint8)


#: Top plate colours (BGR) of the paper's UGV: dark olive grey, dark grey, grey-green.
PAPER_PLATE = ((52, 60, 55), (46, 50, 50), (58, 66, 62), (40, 46, 43), (62, 64, 64))


#: Body colours (BGR) of the paper's UGV: black, dark grey, dark olive grey.
PAPER_BODY = ((28, 28, 30), (42, 44, 46), (52, 60, 58), (36, 44, 40), (60, 62, 64))
#: Camouflage colours (BGR) of the "camo" family: olive drab, khaki, dark green, brown, sand,
#: slate grey; the body takes one, the blotches two or three others.
CAMO_COLOURS = ((45, 90, 85), (110, 150, 170), (40, 70, 45), (40, 65, 100), (140, 175, 195),
                (95, 100, 95))
#: Saturated body colours (BGR) of the "bright" family: yellow, red, blue, orange, lime.
BRIGHT_BODY = ((20, 200, 240), (30, 30, 200), (190, 90, 20), (20, 120, 240), (40, 200, 120))


def _family_colour(rng: np.random.Generator, family: str) -> tuple[float, float, float]:
    if family == "paper":
        base = np.asarray(PAPER_BODY[int(rng.integers(len(PAPER_BODY)))], float)
        return tuple(float(c) for c in np.clip(base * rng.uniform(0.8, 1.3), 10, 255))
    if family == "camo":
        base = np.asarray(CAMO_COLOURS[int(rng.integers(len(CAMO_COLOURS)))], float)
        return tuple(float(c) for c in np.clip(base * rng.uniform(0.8, 1.15)
                                              + rng.normal(0, 5, 3), 10, 250))
    if family == "bright":
        base = np.asarray(BRIGHT_BODY[int(rng.integers(len(BRIGHT_BODY)))], float)
        return tuple(float(c) for c in np.clip(base * rng.uniform(0.8, 1.1)
                                              + rng.normal(0, 8, 3), 10, 250))
    hsv = np.uint8([[[rng.integers(0, 180), rng.integers(0, 256), rng.integers(20, 240)]]])
    return tuple(float(c) for c in cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR)[0, 0])


@lru_cache(maxsize=32)
def livery(index: int, W: float = 0.48, L: float = 0.72, deck_h: float = 0.085) -> Livery:
    """Deterministic livery ``index`` (see :func:`livery_index`; in the classic family the
    colour cycles through LIVERY_COLOURS)."""
    rng = np.random.default_rng([int(index), 0x06A7])
    family = family_of(index)
    if family == "paper":
        base = np.asarray(PAPER_PLATE[int(rng.integers(len(PAPER_PLATE)))], float)
        colour = tuple(float(c) for c in np.clip(base * rng.uniform(0.95, 1.45)
                                                + rng.normal(0, 3, 3), 10, 255))
        black = tuple(float(v) for v in rng.uniform(22, 34) * np.ones(3))
        tex = {"top": _paper_top_texture(rng, paper_layout(index, W, L), colour, W, L),
               "front": np.clip(_paint(rng, int(W * PX_PER_M), int(deck_h * PX_PER_M), black),
                                0, 255).astype(np.uint8),
               "rear": np.clip(_paint(rng, int(W * PX_PER_M), int(deck_h * PX_PER_M), black),
                               0, 255).astype(np.uint8),
               "side": np.clip(_paint(rng, int(L * PX_PER_M), int(deck_h * PX_PER_M), black),
                               0, 255).astype(np.uint8)}
        return Livery(index=int(index), body=colour, textures=tex)
    if family != "classic":
        colour = _family_colour(rng, family)
        tex = {"top": _family_top_texture(rng, family, colour, W, L),
               "front": _family_side_texture(rng, family, colour, W, deck_h),
               "rear": _family_side_texture(rng, family, colour, W, deck_h),
               "side": _family_side_texture(rng, family, colour, L, deck_h)}
        return Livery(index=int(index), body=colour, textures=tex)
    colour = tuple(float(c) for c in np.clip(
        np.asarray(LIVERY_COLOURS[index % len(LIVERY_COLOURS)], float) * rng.uniform(0.85, 1.15)
        + rng.normal(0, 6, 3), 10, 245))
    tex = {"top": _top_texture(rng, colour, W, L), "front": _front_texture(rng, colour, W, deck_h),
           "rear": _rear_texture(rng, colour, W, deck_h),
           "side": _side_texture(rng, colour, L, deck_h)}
    return Livery(index=int(index), body=colour, textures=tex)


@dataclass(frozen=True)
class CrawlerShape:
    """Per-livery geometry variation (m): deck thickness, track width, sensor head, hatch,
    mast and antenna. The semantics stay fixed: sensor head and headlights at the front (+Y),
    hatch, mast and antenna at the rear."""

    deck_h: float
    track_w: float
    head_half_w: float
    head_depth: float
    head_h: float
    head_dx: float
    hatch_half_w: float
    hatch_len: float
    handle: bool
    mast_side: int
    mast_h: float
    beacon: bool
    antenna_side: int
    antenna_len: float          # 0: no antenna
    hatch: bool = True
    mast: bool = True
    #: the sensor head at the front (the paper family has its sensor among the payloads)
    head: bool = True
    #: small boxes on the top: (x0, x1, y0, y1, height) m in F^R and a BGR colour
    payloads: tuple[tuple[tuple[float, ...], tuple[float, float, float]], ...] = ()


def _payloads(rng: np.random.Generator, W: float = 0.48, L: float = 0.72,
              halves: np.random.Generator | None = None
              ) -> tuple[tuple[tuple[float, ...], tuple[float, float, float]], ...]:
    """1-4 small boxes of random colours on the top of a generic (non-classic, non-paper) UGV,
    ((x0, x1, y0, y1, height) m in F^R, BGR), on its front half. With ``halves`` (the random
    family since renderer 19) each box lands on the front or the rear half at even odds, drawn
    from that generator so that ``rng``'s draws stay those of renderer 18: a coloured box is
    then no cue to which end is the front (the classic UGV's orange beacon stands at its rear).
    The paper family's boxes are :func:`_paper_payloads`."""
    out = []
    for _ in range(int(rng.integers(1, 5))):
        sx, sy = rng.uniform(0.03, 0.12), rng.uniform(0.03, 0.09)
        x = rng.uniform(-W / 2 + 0.05 + sx / 2, W / 2 - 0.05 - sx / 2)
        y = rng.uniform(0.02, L / 2 - 0.04 - sy / 2)
        if halves is not None and halves.random() < 0.5:
            y = -y
        hgt = rng.uniform(0.015, 0.07)
        c = tuple(float(v) for v in rng.uniform(15, 230, 3))
        out.append(((x - sx / 2, x + sx / 2, y - sy / 2, y + sy / 2, hgt), c))
    return tuple(out)


def _paper_payloads(lay: PaperLayout):
    """The paper UGV's small things on the top: the black sensor with its dark red top, the red
    stop button and the knobs ((x0, x1, y0, y1, height[, base above the top]), BGR)."""
    x, y, a, hgt = lay.sensor
    b, htop = lay.sensor_top
    out = [((x - a, x + a, y - a, y + a, hgt), (24.0, 24.0, 26.0)),
           ((x - b, x + b, y - b, y + b, htop, hgt), (45.0, 48.0, 120.0))]
    bx, by, bh = lay.button
    out.append(((bx - bh, bx + bh, by - bh, by + bh, 0.018), (35.0, 35.0, 205.0)))
    for kx, ky, kh, kz in lay.knobs:
        out.append(((kx - kh, kx + kh, ky - kh, ky + kh, kz), (22.0, 22.0, 24.0)))
    out.append((lay.rear_box, (20.0, 20.0, 22.0)))
    out.append((lay.front_box, (40.0, 46.0, 44.0)))
    return tuple(out)


@lru_cache(maxsize=64)
def crawler_shape(livery_index: int) -> CrawlerShape:
    """Deterministic shape variant of livery ``livery_index``; index 0 is the nominal shape."""
    family = family_of(livery_index)
    if family == "paper":
        lay = paper_layout(livery_index)
        return CrawlerShape(
            deck_h=lay.deck_h, track_w=lay.track_w, head_half_w=0.0, head_depth=0.0, head_h=0.0,
            head_dx=0.0, hatch_half_w=0.0, hatch_len=0.0, handle=False, mast_side=1, mast_h=0.0,
            beacon=False, antenna_side=1, antenna_len=0.0, hatch=False, mast=False, head=False,
            payloads=_paper_payloads(lay))
    if family != "classic":
        rng = np.random.default_rng([int(livery_index), 0x5A9F])
        side = 1 if rng.random() < 0.5 else -1
        tall = family != "paper"
        return CrawlerShape(
            deck_h=float(rng.uniform(0.06, 0.1)), track_w=float(rng.uniform(0.06, 0.09)),
            head_half_w=float(rng.uniform(0.03, 0.1)), head_depth=float(rng.uniform(0.03, 0.08)),
            head_h=float(rng.uniform(0.02, 0.07)), head_dx=float(rng.uniform(-0.1, 0.1)),
            hatch_half_w=float(rng.uniform(0.1, 0.15)), hatch_len=float(rng.uniform(0.15, 0.22)),
            handle=bool(tall and rng.random() < 0.3), mast_side=side,
            mast_h=float(rng.uniform(0.1, 0.3)), beacon=bool(rng.random() < 0.5),
            antenna_side=-side,
            antenna_len=float(rng.uniform(0.2, 0.5)) if rng.random() < (0.1 if not tall else 0.4)
            else 0.0,
            hatch=bool(tall and rng.random() < 0.4), mast=bool(tall and rng.random() < 0.4),
            payloads=_payloads(rng, halves=np.random.default_rng(
                [int(livery_index), 0x5AA1]) if family == "random" else None))
    if livery_index == 0:
        return CrawlerShape(0.085, 0.074, 0.09, 0.08, 0.065, 0.0, 0.13, 0.2, True, 1, 0.2, True,
                            -1, 0.42)
    rng = np.random.default_rng([int(livery_index), 0x5A9E])
    side = 1 if rng.random() < 0.5 else -1
    return CrawlerShape(
        deck_h=float(rng.uniform(0.07, 0.1)), track_w=float(rng.uniform(0.06, 0.085)),
        head_half_w=float(rng.uniform(0.07, 0.11)), head_depth=float(rng.uniform(0.06, 0.1)),
        head_h=float(rng.uniform(0.045, 0.08)), head_dx=float(rng.uniform(-0.04, 0.04)),
        hatch_half_w=float(rng.uniform(0.1, 0.15)), hatch_len=float(rng.uniform(0.15, 0.22)),
        handle=bool(rng.random() < 0.8), mast_side=side, mast_h=float(rng.uniform(0.14, 0.26)),
        beacon=bool(rng.random() < 0.8), antenna_side=-side if rng.random() < 0.7 else side,
        antenna_len=float(rng.uniform(0.3, 0.5)))


@lru_cache(maxsize=64)
def crawler_parts(W: float, L: float, H: float, livery_index: int, lights_on: bool
                  ) -> tuple[Part, ...]:
    """The crawler's parts in F^R, in draw order classes (``Part.layer``)."""
    lv = livery(livery_index, W, L)
    sh = crawler_shape(livery_index)
    h2 = H / 2
    deck_h = sh.deck_h
    deck_bottom = h2 - deck_h
    white = (255.0, 255.0, 255.0)
    parts: list[Part] = []
    tw = sh.track_w
    paper = family_of(livery_index) == "paper"
    # Lower hull between the tracks (only its ends show).
    if paper:   # the real UGV's hull: a tall front face flush with the plate, the rear set back
        hull = box(-W / 2 + tw + 0.006, W / 2 - tw - 0.006, -L / 2 + 0.04, L / 2, -h2 + 0.03,
                   deck_bottom, (30, 30, 32), skip=("top", "left", "right"), tag="hull")
    else:
        hull = box(-W / 2 + tw + 0.006, W / 2 - tw - 0.006, -L / 2 + 0.04, L / 2 - 0.04,
                   -h2 + 0.045, deck_bottom, (40, 42, 44), skip=("top", "left", "right"),
                   tag="hull")
    parts.append(Part(tuple(hull), "hull", layer=0))
    # Tracks.
    prof = track_profile(L, H, deck_bottom)
    ttex = _paper_track_texture(prof, paper_layout(livery_index).wheel_grey) if paper \
        else _track_texture(prof)
    for sign in (-1, 1):
        x_in, x_out = W / 2 - 0.004 - tw, W / 2 - 0.004
        x0, x1 = (x_in, x_out) if sign > 0 else (-x_out, -x_in)
        faces = extrude_x(prof, x0, x1, (22, 22, 24) if paper else (36, 36, 38),
                          side_color=white, side_texture=ttex,
                          texture_side="+x" if sign > 0 else "-x", tag=f"track{sign:+d}")
        inner = ".side-x" if sign > 0 else ".side+x"
        faces = [f for f in faces if not f.tag.endswith(inner)]
        parts.append(Part(tuple(faces), f"track{sign:+d}", layer=1))
    # Deck with textured faces, and coplanar decals (lamps) after their host face.
    t = lv.textures
    if paper:
        bevel = paper_layout(livery_index).bevel
        parts.append(Part(tuple(bevelled_deck(W, L, deck_bottom, h2, bevel, t)), "deck",
                          layer=2))
        return _top_details(parts, sh, W, L, h2, lv, lights_on)
    deck = box(-W / 2, W / 2, -L / 2, L / 2, deck_bottom, h2, white, skip=("bottom",),
               textures={"top": t["top"], "front": t["front"], "rear": t["rear"],
                         "right": t["side"], "left": t["side"]}, tag="deck")
    eps = 0.002
    head = (235, 250, 255) if lights_on else (150, 165, 170)
    tail = (40, 40, 235) if lights_on else (40, 40, 130)
    zl0, zl1 = deck_bottom + 0.025, deck_bottom + 0.057
    for xc in (-W / 2 + 0.07, W / 2 - 0.07):
        a, b = xc - 0.035, xc + 0.035
        deck.append(quad([b, L / 2 + eps, zl0], [a, L / 2 + eps, zl0], [a, L / 2 + eps, zl1],
                         [b, L / 2 + eps, zl1], head, emissive=lights_on, tag="headlight"))
        deck.append(quad([a, -L / 2 - eps, zl0], [b, -L / 2 - eps, zl0], [b, -L / 2 - eps, zl1],
                         [a, -L / 2 - eps, zl1], tail, emissive=lights_on, tag="taillight"))
    parts.append(Part(tuple(deck), "deck", layer=2))
    return _top_details(parts, sh, W, L, h2, lv, lights_on)


def bevelled_deck(W: float, L: float, z0: float, z1: float, bevel: float,
                  textures: dict[str, np.ndarray]) -> list:
    """A deck whose top face spans exactly [-W/2, W/2] x [-L/2, L/2] at z1 (its corners are the
    keypoints) and whose edges are chamfered: four sloped faces go ``bevel`` out and down to
    vertical sides that reach z0. Faces tagged "deck.top", "deck.bevel_*", "deck.<side>"."""
    b = float(bevel)
    zb = z1 - b
    x0, x1, y0, y1 = -W / 2, W / 2, -L / 2, L / 2
    X0, X1, Y0, Y1 = x0 - b, x1 + b, y0 - b, y1 + b
    white = (255.0, 255.0, 255.0)
    top = textures["top"]
    faces = [Face(np.array([[x0, y0, z1], [x1, y0, z1], [x1, y1, z1], [x0, y1, z1]], float),
                  white, texture=top,
                  tex_quad=np.array([[x0, y1, z1], [x1, y1, z1], [x1, y0, z1], [x0, y0, z1]],
                                    float), tag="deck.top")]
    edge = (16.0, 16.0, 18.0)
    faces += [
        quad([x1, y1, z1], [x0, y1, z1], [X0, Y1, zb], [X1, Y1, zb], edge, tag="deck.bevel_front"),
        quad([x0, y0, z1], [x1, y0, z1], [X1, Y0, zb], [X0, Y0, zb], edge, tag="deck.bevel_rear"),
        quad([x1, y0, z1], [x1, y1, z1], [X1, Y1, zb], [X1, Y0, zb], edge, tag="deck.bevel_right"),
        quad([x0, y1, z1], [x0, y0, z1], [X0, Y0, zb], [X0, Y1, zb], edge, tag="deck.bevel_left"),
    ]
    faces += [f for f in box(X0, X1, Y0, Y1, z0, zb, white, skip=("top", "bottom"),
                             textures={"front": textures["front"], "rear": textures["rear"],
                                       "right": textures["side"], "left": textures["side"]},
                             tag="deck")]
    return faces


def _top_details(parts: list, sh: CrawlerShape, W: float, L: float, h2: float, lv: Livery,
                 lights_on: bool) -> tuple[Part, ...]:
    white = (255.0, 255.0, 255.0)
    dark = (48, 50, 52)
    body = lv.body
    # Rear hatch (flat, lies on the deck: drawn before the tall details).
    hw, hl = sh.hatch_half_w, sh.hatch_len
    if sh.hatch:
        hatch = box(-hw, hw, -L / 2 + 0.05, -L / 2 + 0.05 + hl, h2, h2 + 0.012,
                    tuple(float(c) * 0.85 for c in body), skip=("bottom",), tag="hatch")
        parts.append(Part(tuple(hatch), "hatch", layer=3))
    for dims, colour in sh.payloads:
        x0, x1, y0, y1, hgt = dims[:5]
        base = h2 + (dims[5] if len(dims) > 5 else 0.0)
        payload = box(x0, x1, y0, y1, base, base + hgt, colour, skip=("bottom",), tag="payload")
        parts.append(Part(tuple(payload), "payload", layer=4 if len(dims) <= 5 else 5))
    # Details on top, sorted by distance at draw time.
    lens_tex = np.full((40, 90, 3), 45, np.uint8)
    cv2.circle(lens_tex, (45, 20), 14, (15, 15, 15), -1, cv2.LINE_AA)
    cv2.circle(lens_tex, (45, 20), 14, (120, 120, 120), 2, cv2.LINE_AA)
    cv2.circle(lens_tex, (40, 15), 3, (210, 210, 210), -1, cv2.LINE_AA)
    cv2.circle(lens_tex, (75, 20), 4, (40, 200, 40) if lights_on else (30, 60, 30), -1)
    if sh.head:
        dx = sh.head_dx
        sensor = box(dx - sh.head_half_w, dx + sh.head_half_w, L / 2 - 0.03 - sh.head_depth,
                     L / 2 - 0.03, h2, h2 + sh.head_h, dark, textures={"front": lens_tex},
                     colors={"front": white}, skip=("bottom",), tag="sensor")
        parts.append(Part(tuple(sensor), "sensor", layer=4))
    if sh.handle:
        yh = -L / 2 + 0.05 + hl * 0.5
        for xp in (-0.065, 0.065):
            post = box(xp - 0.01, xp + 0.01, yh - 0.01, yh + 0.01, h2 + 0.012, h2 + 0.05,
                       (30, 30, 30), skip=("bottom",), tag="handle_post")
            parts.append(Part(tuple(post), "handle_post", layer=4))
        bar = box(-0.075, 0.075, yh - 0.011, yh + 0.011, h2 + 0.05, h2 + 0.066, (30, 30, 30),
                  skip=("bottom",), tag="handle")
        parts.append(Part(tuple(bar), "handle", layer=4))
    if not sh.mast:
        return tuple(parts)
    mx, my = sh.mast_side * (W / 2 - 0.07), -L / 2 + 0.06
    mast = box(mx - 0.018, mx + 0.018, my - 0.018, my + 0.018, h2, h2 + sh.mast_h, dark,
               skip=("bottom",), tag="mast")
    parts.append(Part(tuple(mast), "mast", layer=4))
    if sh.beacon:
        beacon = box(mx - 0.022, mx + 0.022, my - 0.022, my + 0.022, h2 + sh.mast_h,
                     h2 + sh.mast_h + 0.035, (20, 140, 240), skip=("bottom",), tag="beacon")
        parts.append(Part(tuple(beacon), "beacon", layer=5))
    return tuple(parts)


def antenna_segment(W: float, L: float, H: float, livery_index: int = 0) -> np.ndarray | None:
    """The whip antenna at a rear corner as a (2, 3) segment in F^R (m), or None (no antenna)."""
    sh = crawler_shape(livery_index)
    if sh.antenna_len <= 0:
        return None
    x, y = sh.antenna_side * (W / 2 - 0.05), -L / 2 + 0.04
    return np.array([[x, y, H / 2], [x, y, H / 2 + sh.antenna_len]])
