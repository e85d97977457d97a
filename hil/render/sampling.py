"""Random scene specs: ground kind and texture placement, light, markings, cast shadows,
distractors (some placed to occlude the UGV), livery and the photometric chain.

``random_scene(rng, ...)`` draws everything from the given generator, so a frame's seed fixes
its look. World frame F^W, metres, radians.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np

from hil.render.objects import DISTRACTOR_KINDS, Distractor
from hil.render.spec import Light, Marking, Photometric, SceneSpec
from hil.render.textures import GROUND_KINDS, SCENE_KINDS

TEXTURE_VARIANTS = 6
LIVERIES = 24
INDOOR = ("concrete", "sports_hall")
#: share of indoor frames with a glossy floor (the UGVKP indoor photos show the UGV mirrored in
#: a polished floor), its strength and blur (px) ranges
GLOSSY_INDOOR_SHARE = 0.6
GLOSS_STRENGTH = (0.12, 0.5)
GLOSS_BLUR_PX = (0.5, 3.0)


def _t(v) -> tuple[float, ...]:
    return tuple(float(x) for x in v)


def _stripe(p: np.ndarray, q: np.ndarray, width: float) -> tuple[tuple[float, float], ...]:
    d = q - p
    n = np.array([-d[1], d[0]]) / max(np.linalg.norm(d), 1e-9) * width / 2
    return tuple(tuple(float(c) for c in v) for v in (p - n, q - n, q + n, p + n))


def _markings(rng: np.random.Generator, kind: str) -> tuple[Marking, ...]:
    out: list[Marking] = []
    white = np.array([225, 228, 230]) * rng.uniform(0.75, 1.0)
    yellow = np.array([40, 190, 225]) * rng.uniform(0.75, 1.0)
    ang = rng.uniform(-math.pi, math.pi) if rng.random() < 0.5 else rng.normal(math.pi / 2, 0.3)
    d = np.array([math.cos(ang), math.sin(ang)])
    nrm = np.array([-d[1], d[0]])
    origin = np.array([rng.uniform(-3, 3), rng.uniform(0, 8)])
    if kind == "asphalt" and rng.random() < 0.75:
        col = white if rng.random() < 0.7 else yellow
        for lane in range(int(rng.integers(1, 3))):
            o = origin + nrm * lane * rng.uniform(2.8, 3.6)
            dashed = rng.random() < 0.6
            for k in range(-6, 7):
                if dashed:
                    p = o + d * (k * 4.5)
                    out.append(Marking(_stripe(p, p + d * 2.0, 0.12), _t(col)))
                elif k == 0:
                    out.append(Marking(_stripe(o - d * 30, o + d * 30, 0.12), _t(col)))
        if rng.random() < 0.3:   # crossing
            for k in range(8):
                p = origin + nrm * (k * 0.9) - d * 1.5
                out.append(Marking(_stripe(p, p + d * 3.0, 0.45), _t(white)))
    elif kind in ("mud", "grass") and rng.random() < 0.5:
        # Tyre / track ruts: pairs of darker sinuous bands (short straight segments).
        col = (np.array([28, 40, 52]) if kind == "mud" else np.array([30, 70, 50])) * \
            rng.uniform(0.8, 1.3)
        gauge = rng.uniform(1.2, 1.8)
        amp, wl, ph = rng.uniform(0.2, 1.5), rng.uniform(8, 20), rng.uniform(0, 2 * math.pi)
        for side in (-0.5, 0.5):
            ts = np.linspace(-25, 25, 41)
            pts = [origin + d * t + nrm * (side * gauge + amp * math.sin(2 * math.pi * t / wl + ph))
                   for t in ts]
            w = rng.uniform(0.15, 0.3)
            for p, q in zip(pts[:-1], pts[1:], strict=True):
                out.append(Marking(_stripe(p, q, w), _t(col)))
    elif kind == "concrete":
        if rng.random() < 0.7:   # parking bays
            col = white if rng.random() < 0.5 else yellow
            for k in range(-5, 6):
                p = origin + nrm * (k * rng.uniform(2.4, 2.7))
                out.append(Marking(_stripe(p, p + d * 5.0, 0.1), _t(col)))
            out.append(Marking(_stripe(origin - nrm * 15, origin + nrm * 15, 0.1), _t(col)))
        joint = np.array([80, 82, 85]) * rng.uniform(0.8, 1.2)
        step = rng.uniform(3.0, 6.0)
        for k in range(-5, 6):
            p = origin + nrm * (k * step)
            out.append(Marking(_stripe(p - d * 30, p + d * 30, 0.012), _t(joint)))
            q = origin + d * (k * step)
            out.append(Marking(_stripe(q - nrm * 30, q + nrm * 30, 0.012), _t(joint)))
    elif kind == "sports_hall":
        palette = [white, yellow, np.array([60, 60, 200]), np.array([200, 120, 40]),
                   np.array([60, 160, 60])]
        for _ in range(int(rng.integers(2, 7))):
            col = palette[int(rng.integers(len(palette)))]
            o = origin + nrm * rng.uniform(-6, 6)
            dd = d if rng.random() < 0.6 else nrm
            out.append(Marking(_stripe(o - dd * 30, o + dd * 30, 0.05), _t(col)))
        if rng.random() < 0.5:   # an arc (free-throw circle) as short segments
            c = origin + rng.normal(0, 2, 2)
            r = rng.uniform(1.5, 3.0)
            col = palette[int(rng.integers(len(palette)))]
            a = np.linspace(0, 2 * math.pi, 41)
            for i in range(40):
                p = c + r * np.array([math.cos(a[i]), math.sin(a[i])])
                q = c + r * np.array([math.cos(a[i + 1]), math.sin(a[i + 1])])
                out.append(Marking(_stripe(p, q, 0.05), _t(col)))
    return tuple(out)


def _light(rng: np.random.Generator, kind: str) -> Light:
    temp = rng.uniform(-1, 1)   # warm (<0) .. cool (>0)
    colour = (1.0 + 0.08 * temp, 1.0, 1.0 - 0.08 * temp)
    if kind in INDOOR:
        return Light(azimuth=float(rng.uniform(-math.pi, math.pi)),
                     elevation=float(rng.uniform(math.radians(55), math.radians(88))),
                     ambient=float(rng.uniform(0.55, 0.85)), diffuse=float(rng.uniform(0.15, 0.45)),
                     colour=colour, shadow_softness_px=float(rng.uniform(1.5, 5.0)))
    if rng.random() < 0.25:   # overcast
        return Light(azimuth=float(rng.uniform(-math.pi, math.pi)),
                     elevation=float(rng.uniform(math.radians(50), math.radians(85))),
                     ambient=float(rng.uniform(0.7, 0.9)), diffuse=float(rng.uniform(0.08, 0.2)),
                     colour=colour, shadow_softness_px=float(rng.uniform(4, 8)))
    return Light(azimuth=float(rng.uniform(-math.pi, math.pi)),
                 elevation=float(rng.uniform(math.radians(15), math.radians(78))),
                 ambient=float(rng.uniform(0.3, 0.55)), diffuse=float(rng.uniform(0.5, 0.95)),
                 colour=colour, shadow_softness_px=float(rng.uniform(0.5, 1.8)))


def _cast_shadows(rng: np.random.Generator, kind: str) -> tuple:
    if kind in INDOOR or rng.random() > 0.3:
        return ()
    polys = []
    for _ in range(int(rng.integers(1, 4))):
        c = np.array([rng.uniform(-4, 4), rng.uniform(-0.5, 9)])
        if rng.random() < 0.5:   # building edge: a large quad
            a = rng.uniform(0, math.pi)
            d = np.array([math.cos(a), math.sin(a)])
            n = np.array([-d[1], d[0]])
            w = rng.uniform(2, 10)
            pts = [c - d * 20, c + d * 20, c + d * 20 + n * w, c - d * 20 + n * w]
        else:                    # pole / tree trunk: a long thin quad, or a blob
            a = rng.uniform(0, math.pi)
            d = np.array([math.cos(a), math.sin(a)])
            n = np.array([-d[1], d[0]])
            if rng.random() < 0.5:
                w, ln = rng.uniform(0.08, 0.4), rng.uniform(2, 8)
                pts = [c - n * w / 2, c + d * ln - n * w / 2, c + d * ln + n * w / 2, c + n * w / 2]
            else:
                r = rng.uniform(0.4, 1.5)
                k = int(rng.integers(6, 10))
                ang = np.sort(rng.uniform(0, 2 * math.pi, k))
                pts = [c + r * rng.uniform(0.7, 1.0) * np.array([math.cos(t), math.sin(t)])
                       for t in ang]
        polys.append(tuple(tuple(float(v) for v in p) for p in pts))
    return tuple(polys)


def _distractor(rng: np.random.Generator, kind: str, x: float, y: float,
                body: Sequence[float] | None = None) -> Distractor:
    yaw = float(rng.uniform(-math.pi, math.pi))
    if kind == "box":
        s = (rng.uniform(0.25, 0.8), rng.uniform(0.25, 0.8), rng.uniform(0.2, 0.7))
        col = np.array([80, 130, 175]) * rng.uniform(0.7, 1.2) if rng.random() < 0.6 else \
            rng.uniform(40, 200, 3)
        return Distractor("box", x, y, yaw, _t(s), _t(col), _t(rng.uniform(150, 230, 3)))
    if kind == "cone":
        h = rng.uniform(0.3, 0.75)
        return Distractor("cone", x, y, yaw, (h * 0.55, h * 0.55, h),
                          _t(np.array([20, 90, 240]) * rng.uniform(0.8, 1.1)), (235, 235, 235))
    if kind == "pole":
        return Distractor("pole", x, y, yaw, (rng.uniform(0.05, 0.25),) * 2 +
                          (rng.uniform(1.0, 2.2),), _t(rng.uniform(60, 210, 3)))
    if kind == "person":
        return Distractor("person", x, y, yaw, (rng.uniform(0.32, 0.45),) * 2 +
                          (rng.uniform(1.55, 1.9),), _t(rng.uniform(30, 220, 3)),
                          _t(rng.uniform(20, 120, 3)))
    if kind == "barrel":
        return Distractor("barrel", x, y, yaw, (rng.uniform(0.4, 0.6),) * 2 +
                          (rng.uniform(0.6, 0.95),), _t(rng.uniform(30, 200, 3)),
                          _t(rng.uniform(30, 200, 3)))
    col = body if body is not None else rng.uniform(30, 200, 3)
    return Distractor("block", x, y, yaw, (rng.uniform(0.35, 0.6), rng.uniform(0.5, 0.9),
                                           rng.uniform(0.15, 0.3)), _t(col))


def _photometric(rng: np.random.Generator) -> Photometric:
    u = rng.random()
    if u < 0.1:
        exposure = rng.uniform(0.35, 0.55)    # dim
    elif u < 0.2:
        exposure = rng.uniform(1.5, 2.2)      # intense
    else:
        exposure = float(np.exp(rng.normal(0, 0.18)))
    temp = rng.uniform(-1, 1)
    wb = (1.0 + 0.18 * temp, 1.0 + rng.normal(0, 0.03), 1.0 - 0.18 * temp)
    noise = rng.uniform(0.5, 5.0) * (2.0 if exposure < 0.55 else 1.0)
    return Photometric(
        exposure=float(exposure), contrast=float(rng.uniform(0.75, 1.3)),
        gamma=float(rng.uniform(0.8, 1.25)), wb=_t(wb), saturation=float(rng.uniform(0.65, 1.3)),
        vignette=float(rng.uniform(0.0, 0.5)) if rng.random() < 0.5 else 0.0,
        noise_sigma=float(noise), blur_sigma=float(rng.uniform(0.4, 1.2)) if rng.random() < 0.2
        else 0.0, jpeg_quality=int(rng.integers(35, 90)) if rng.random() < 0.4 else 0,
        exposure_s=float(1.0 / rng.uniform(30, 250)),
        shake_px=float(rng.uniform(1.0, 3.0)) if rng.random() < 0.05 else 0.0,
        shake_angle=float(rng.uniform(0, math.pi)))


def _occluder(rng: np.random.Generator, ugv: tuple[float, float], camera_xy: tuple[float, float],
              camera_height: float, body: Sequence[float], ugv_top: float = 0.23) -> Distractor:
    """A distractor on the line of sight from the camera to (near) the UGV, 0.5-1.3 m in front
    of it, tall enough to hide part of the UGV's top (``camera_height``, ``ugv_top`` are heights
    above the ground, m)."""
    ux, uy = ugv
    cx, cy = camera_xy
    dx, dy = ux - cx, uy - cy
    dist = max(math.hypot(dx, dy), 1e-6)
    back = min(rng.uniform(0.5, 1.3), 0.8 * dist)     # in front of the UGV centre, m
    t = 1.0 - back / dist
    sight = camera_height - t * (camera_height - ugv_top)   # line-of-sight height there, m
    lat = rng.uniform(-0.3, 0.3)
    ox = cx + dx * t - dy / dist * lat
    oy = cy + dy * t + dx / dist * lat
    kinds = ["box", "barrel", "person", "pole"] + (["cone"] if sight < 0.6 else [])
    if sight > 0.9:
        kinds = ["person", "pole"]
    d = _distractor(rng, str(rng.choice(kinds)), float(ox), float(oy), body)
    sx, sy, sz = d.size
    need = sight + rng.uniform(0.02, 0.3)
    if sz < need and d.kind in ("box", "barrel", "pole"):
        d = Distractor(d.kind, d.x, d.y, d.yaw, (sx, sy, float(need)), d.colour, d.colour2)
    return d


def random_scene(rng: np.random.Generator, ugv_xy: Sequence[tuple[float, float]] = (),
                 camera_xy: tuple[float, float] = (0.0, -2.0), kind: str | None = None,
                 occlude: bool = False, negative: bool = False, seed: int = 0,
                 camera_height: float = 1.6) -> SceneSpec:
    """A random :class:`SceneSpec` for UGVs at ``ugv_xy`` (world m).

    ``occlude`` puts a distractor between the camera at ``camera_xy`` (``camera_height`` m
    above the ground) and the first UGV;
    ``negative`` adds more distractors (including crawler-coloured blocks).
    """
    kind = kind or SCENE_KINDS[int(rng.integers(len(SCENE_KINDS)))]
    if kind not in GROUND_KINDS:
        raise ValueError(f"unknown scene kind {kind!r}; expected one of {GROUND_KINDS}")
    liveries = tuple(int(v) for v in rng.integers(0, LIVERIES, max(1, len(ugv_xy))))
    from hil.render.crawler import LIVERY_COLOURS  # body colours for look-alike blocks
    body = LIVERY_COLOURS[liveries[0] % len(LIVERY_COLOURS)]
    distractors: list[Distractor] = []
    n_d = int(rng.integers(2, 7)) if negative else int(rng.choice([0, 1, 1, 2, 2, 3, 4]))
    kinds = list(DISTRACTOR_KINDS)
    if kind in INDOOR:
        weights = np.array([3, 2, 2, 2, 2, 2], float)
    else:
        weights = np.array([2, 2, 2, 2, 1, 2], float)
    weights /= weights.sum()
    cx, cy = camera_xy
    for _ in range(n_d):
        for _ in range(20):
            y = rng.uniform(0.3, 9.0)
            x = rng.uniform(-1, 1) * (0.6 * (y - cy) + 0.3)
            if all(math.hypot(x - ux, y - uy) > 1.0 for ux, uy in ugv_xy) and \
                    not (abs(x) < 0.7 and abs(y) < 0.7):
                dk = kinds[int(rng.choice(len(kinds), p=weights))]
                distractors.append(_distractor(rng, dk, float(x), float(y), body))
                break
    if occlude and ugv_xy:
        distractors.append(_occluder(rng, ugv_xy[0], camera_xy, camera_height, body))
    tex_scale = float(rng.uniform(0.8, 1.25))
    spec = SceneSpec(
        kind=kind, variant=int(rng.integers(TEXTURE_VARIANTS)),
        tex_rotation=float(rng.uniform(-math.pi, math.pi)),
        tex_offset=(float(rng.uniform(0, 50)), float(rng.uniform(0, 50))), tex_scale=tex_scale,
        ground_tint=_t(1.0 + rng.normal(0, 0.06, 3)), light=_light(rng, kind),
        markings=_markings(rng, kind), shadows=_cast_shadows(rng, kind),
        distractors=tuple(distractors), show_frame=bool(rng.random() < 0.85),
        liveries=liveries, lights_on=bool(rng.random() < 0.4),
        ugv_tint=_t(1.0 + rng.normal(0, 0.05, 3)), photometric=_photometric(rng),
        seed=int(rng.integers(0, 2**31 - 1)))
    gloss, blur = _floor_gloss(kind, spec.seed)
    return dataclasses.replace(spec, floor_gloss=gloss, gloss_blur_px=blur)


def _floor_gloss(kind: str, seed: int) -> tuple[float, float]:
    """(strength, blur px) of the floor's mirror image: indoor kinds only, in
    :data:`GLOSSY_INDOOR_SHARE` of them. Drawn from a generator of its own (keyed by the
    frame's ``seed``) so that every other draw of the scene keeps its stream."""
    if kind not in INDOOR:
        return 0.0, 0.0
    g = np.random.default_rng([int(seed), 0x6105])
    if g.random() >= GLOSSY_INDOOR_SHARE:
        return 0.0, 0.0
    return float(g.uniform(*GLOSS_STRENGTH)), float(g.uniform(*GLOSS_BLUR_PX))


def jitter_camera(T_world_cam: np.ndarray, rng: np.random.Generator, pitch_deg: float = 1.5,
                  roll_deg: float = 1.0, yaw_deg: float = 1.0, shift_m: float = 0.03
                  ) -> np.ndarray:
    """A slightly perturbed ``T_world_cam`` (mount tolerance): small rotations about the camera's
    own axes and a translation of up to ``shift_m`` per axis."""
    from recovery.geometry import make_transform, rot_x, rot_y, rot_z
    R = T_world_cam[:3, :3] @ rot_x(math.radians(rng.uniform(-pitch_deg, pitch_deg))) @ \
        rot_y(math.radians(rng.uniform(-yaw_deg, yaw_deg))) @ \
        rot_z(math.radians(rng.uniform(-roll_deg, roll_deg)))
    t = T_world_cam[:3, 3] + rng.uniform(-shift_m, shift_m, 3)
    return make_transform(R, t)
