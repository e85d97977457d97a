"""The scene renderer: the carrier camera's view of crawler UGVs on textured ground.

Pipeline per frame (all on the undistorted ideal canvas, then one distortion remap):
ground texture through the ground-plane homography (tile wrapped, coarse colour map, far-field
low-pass) -> painted markings -> cast shadows (objects' own, along the light, and large random
ones) -> hanging frame -> distractors and UGVs far to near (painter's algorithm, back faces
culled, textured and flat-shaded faces) -> motion blur of moving UGVs -> lens distortion ->
photometric chain.

Ground truth (:class:`UgvTruth`): the corners are ``CameraModel.project`` of the UGV's corner
model under ``T_cam_world @ T_world_ugv``, exactly what the renderer draws (the remap is built
from the same camera model). Visibility per corner: 0 outside the image (or behind the camera),
1 inside but covered by an object drawn in front of the UGV (a distractor or another UGV) or
when the UGV's top face is turned away from the camera, 2 visible. The UGV's own thin details
(mast, antenna, handle) do not make a corner occluded.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import cv2
import numpy as np
from numpy.typing import ArrayLike

from hil.render.canvas import IdealCanvas
from hil.render.crawler import antenna_segment, crawler_parts
from hil.render.mesh import Part
from hil.render.objects import distractor_parts, hanging_frame_parts
from hil.render.photometric import PhotometricChain, line_kernel
from hil.render.photos import photo
from hil.render.raster import (
    NEAR,
    SHIFT,
    CompiledObject,
    DrawnFace,
    clip_near,
    compile_object,
    draw_object,
    fill_poly,
    to_fixed,
)
from hil.render.spec import SceneSpec
from hil.render.textures import TILE, ground_texture
from recovery.geometry import Scene, ground_z, planar_pose, transform_points


@dataclass(frozen=True)
class UgvTruth:
    """Ground truth of one rendered UGV.

    ``corners_px`` (4, 2) true projected pixels of k1..k4 in the output image (even outside it;
    NaN rows for corners behind the camera), ``visibility`` (4,) COCO flags 0/1/2.
    """

    T_world_ugv: np.ndarray
    T_cam_ugv: np.ndarray
    corners_px: np.ndarray
    visibility: np.ndarray


@dataclass(frozen=True)
class RenderedFrame:
    """A rendered BGR uint8 image and its ground truth."""

    image: np.ndarray = field(repr=False)
    T_cam_world: np.ndarray
    ugvs: tuple[UgvTruth, ...]
    spec: SceneSpec
    #: faces drawn, in draw order: (object name, face tag, polygon in *ideal canvas* pixels);
    #: object names are "frame", "ugv<k>", "distractor<i>:<kind>"
    faces: tuple[tuple[str, str, np.ndarray], ...] = field(default=(), repr=False)


@dataclass
class _Object:
    name: str
    compiled: CompiledObject
    T_world_obj: np.ndarray
    tint: np.ndarray
    is_ugv: bool = False
    ugv_index: int = -1
    antenna: np.ndarray | None = None
    drawn: list[DrawnFace] = field(default_factory=list)


#: Ground seen only farther than this (m) is sampled nearest-neighbour (then low-passed).
NEAREST_FROM_M = 5.0
#: Ground gain at the darkest point of the contact shadow under an object.
AO_DARK = 0.5


def backdrop_image(name: str, seed: int, size: tuple[int, int]) -> np.ndarray:
    """What is seen above the horizon: a random crop of the photograph ``name``
    (:mod:`hil.render.photos`), tinted and resized to ``size`` = (width, height) px."""
    rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, 0xBD])
    img = photo(name)
    h, w = img.shape[:2]
    cw = int(w * rng.uniform(0.4, 1.0))
    ch = max(int(cw * size[1] / max(size[0], 1)), 8)
    ch = min(ch, h)
    x0 = int(rng.integers(0, w - cw + 1))
    y0 = int(rng.integers(0, h - ch + 1))
    crop = img[y0:y0 + ch, x0:x0 + cw].astype(np.float32) * rng.uniform(0.7, 1.2, 3)
    return cv2.resize(np.clip(crop, 0, 255).astype(np.uint8), size,
                      interpolation=cv2.INTER_LINEAR)


@dataclass(frozen=True)
class _FarMaps:
    """Row bands (row0, row1, float32 weights) of the far-field blur, haze and sky blends."""

    blur: tuple[int, int, np.ndarray] | None
    haze: tuple[int, int, np.ndarray] | None
    sky: tuple[int, int, np.ndarray] | None = None
    nearest_rows: int = 0
    blur_full_rows: int = 0


def _band(coarse: np.ndarray, step: int, wc: int, hc: int) -> tuple[int, int, np.ndarray] | None:
    """Full-resolution weights over the canvas rows where a coarse-grid map (node j at pixel
    j * step) is non-zero: (row0, row1, float32 weights of shape (row1 - row0, wc))."""
    rows = np.nonzero(coarse.max(axis=1) > 1e-3)[0]
    if len(rows) == 0:
        return None
    g0, g1 = max(int(rows[0]) - 1, 0), min(int(rows[-1]) + 2, coarse.shape[0])
    sub = coarse[g0:g1].astype(np.float32)
    big = cv2.resize(sub, (sub.shape[1] * step, sub.shape[0] * step),
                     interpolation=cv2.INTER_LINEAR)
    r0 = g0 * step
    r1 = min((g1 - 1) * step + 1, hc)
    w = np.ascontiguousarray(big[:r1 - r0, :wc])
    return r0, r1, w


class Renderer:
    """Renders frames for one :class:`~recovery.geometry.Scene` (camera model and UGV size).

    ``render`` is deterministic: the same poses, spec and ``T_cam_world`` give the same bytes.
    Not thread-safe (caches); use one instance per process.
    """

    def __init__(self, scene: Scene) -> None:
        self.scene = scene
        self.canvas = IdealCanvas.for_camera(scene.camera)
        self.ground_z = ground_z(scene.ugv, scene.frame)
        self.photometric = PhotometricChain(scene.camera.width, scene.camera.height)
        self._compiled: dict[int, tuple[tuple[Part, ...], CompiledObject]] = {}
        self._far_cache: dict[bytes, _FarMaps] = {}
        f = scene.frame
        self._frame = compile_object(hanging_frame_parts(f.length, f.width, f.height))

    # ------------------------------------------------------------------ helpers
    def _compile(self, parts: tuple[Part, ...]) -> CompiledObject:
        """Compiled object for a (cached, so long-lived) parts tuple."""
        hit = self._compiled.get(id(parts))
        if hit is not None and hit[0] is parts:
            return hit[1]
        co = compile_object(parts)
        if len(self._compiled) > 4096:
            self._compiled.clear()
        self._compiled[id(parts)] = (parts, co)
        return co

    def _fill_ground_polys(self, img: np.ndarray, T_cam_world: np.ndarray,
                           polys: Sequence[np.ndarray], colours: Sequence) -> None:
        """Fill convex ground polygons (world x, y at the ground height), batched."""
        if not polys:
            return
        sizes = [len(p) for p in polys]
        pts = np.concatenate([np.asarray(p, float).reshape(-1, 2) for p in polys])
        pc = transform_points(T_cam_world, np.column_stack([pts, np.full(len(pts),
                                                                         self.ground_z)]))
        if np.all(pc[:, 2] >= NEAR):
            fixed = to_fixed(self.canvas.project(pc))
            a = 0
            for n, col in zip(sizes, colours, strict=True):
                cv2.fillConvexPoly(img, fixed[a:a + n], col, cv2.LINE_AA, SHIFT)
                a += n
            return
        a = 0
        for n, col in zip(sizes, colours, strict=True):
            pcc = clip_near(pc[a:a + n])
            a += n
            if len(pcc) >= 3:
                fill_poly(img, self.canvas.project(pcc), col)

    def _far_maps(self, T_cam_world: np.ndarray) -> _FarMaps:
        """Distance-dependent blend weights on the canvas for this camera pose (cached).

        Computed on a coarse grid (every ``step`` px) and resized, only over the rows they touch.
        """
        key = T_cam_world.tobytes()
        hit = self._far_cache.get(key)
        if hit is not None:
            return hit
        wc, hc = self.canvas.size
        step = 8
        us, vs = np.meshgrid(np.arange(0, wc + step, step, dtype=np.float64),
                             np.arange(0, hc + step, step, dtype=np.float64))
        Kinv = np.linalg.inv(self.canvas.K)
        R_wc = T_cam_world[:3, :3].T
        C = -R_wc @ T_cam_world[:3, 3]
        rays = np.stack([us, vs, np.ones_like(us)], axis=-1) @ (R_wc @ Kinv).T
        dz = rays[..., 2]
        height = C[2] - self.ground_z
        with np.errstate(divide="ignore", invalid="ignore"):
            dist = np.where(dz < -1e-6, height * np.linalg.norm(rays, axis=-1) / -dz, 1e4)
        blur_c = np.clip((dist - 4.0) * (1.0 / 8.0), 0.0, 1.0)
        sky_c = (dz >= -2e-3).astype(np.float64)
        haze_c = np.maximum(np.clip((dist - 12.0) * (1.0 / 60.0), 0.0, 0.45), sky_c)
        # Rows above this one see only ground farther than NEAREST_FROM_M: sampled nearest.
        far_rows = np.nonzero(dist.min(axis=1) >= NEAREST_FROM_M)[0]
        split = 0
        if len(far_rows) and far_rows[0] == 0:
            run = np.nonzero(np.diff(far_rows) != 1)[0]
            last = far_rows[run[0]] if len(run) else far_rows[-1]
            split = int(min(max(last - 1, 0) * step, hc))
        blur = _band(blur_c, step, wc, hc)
        full = 0
        if blur is not None:
            r0, r1, w = blur
            done = np.nonzero(w.min(axis=1) < 0.999)[0]
            full = int(done[0]) if len(done) else r1 - r0
        maps = _FarMaps(blur=blur, haze=_band(haze_c, step, wc, hc),
                        sky=_band(sky_c, step, wc, hc), nearest_rows=split,
                        blur_full_rows=full)
        if len(self._far_cache) > 8:
            self._far_cache.clear()
        self._far_cache[key] = maps
        return maps

    # ------------------------------------------------------------------ ground
    def _ground(self, spec: SceneSpec, T_cam_world: np.ndarray, shadow_mask: np.ndarray | None,
                shadow_box: tuple[int, int, int, int] | None, shadow_gain: float) -> np.ndarray:
        wc, hc = self.canvas.size
        R, t = T_cam_world[:3, :3], T_cam_world[:3, 3]
        H = self.canvas.K @ np.column_stack([R[:, 0], R[:, 1], R[:, 2] * self.ground_z + t])
        Hinv = np.linalg.inv(H)
        tex = ground_texture(spec.kind, spec.variant)
        c, s = np.cos(spec.tex_rotation), np.sin(spec.tex_rotation)

        def tex_map(px_per_m: float) -> np.ndarray:
            ox, oy = spec.tex_offset
            return np.array([[px_per_m * c, -px_per_m * s, ox * px_per_m],
                             [px_per_m * s, px_per_m * c, oy * px_per_m], [0.0, 0.0, 1.0]])

        M = tex_map(TILE / (tex.metres * spec.tex_scale)) @ Hinv
        far = self._far_maps(T_cam_world)
        split = far.nearest_rows
        ground = np.empty((hc, wc, 3), np.uint8)
        for r0, r1, interp in ((0, split, cv2.INTER_NEAREST), (split, hc, cv2.INTER_LINEAR)):
            if r1 > r0:
                shift = np.array([[1.0, 0, 0], [0, 1.0, r0], [0, 0, 1.0]])
                cv2.warpPerspective(tex.detail, M @ shift, (wc, r1 - r0), dst=ground[r0:r1],
                                    flags=interp | cv2.WARP_INVERSE_MAP,
                                    borderMode=cv2.BORDER_WRAP)
        self._fill_ground_polys(ground, T_cam_world, [mk.polygon for mk in spec.markings],
                                [tuple(float(v) for v in mk.colour) for mk in spec.markings])
        if far.blur is not None:
            r0, r1, w = far.blur
            band = ground[r0:r1]
            blurred = cv2.blur(band, (3, 3))
            full = far.blur_full_rows        # rows r0 .. r0 + full have weight 1: no blend
            band[:full] = blurred[:full]
            band[full:] = cv2.blendLinear(band[full:], blurred[full:], 1.0 - w[full:], w[full:])
        # Coarse colour map (with tint and light colour) at quarter resolution, as a uint8 gain.
        q = 4
        S = np.array([[q, 0, (q - 1) / 2], [0, q, (q - 1) / 2], [0, 0, 1.0]])
        mn = tex.macro.shape[0]
        Mm = tex_map(mn / (tex.macro_metres * spec.tex_scale)) @ Hinv @ S
        macro = cv2.warpPerspective(tex.macro, Mm, (wc // q + 1, hc // q + 1),
                                    flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                                    borderMode=cv2.BORDER_WRAP)
        gain_rgb = np.asarray(spec.ground_tint, np.float32) * np.asarray(spec.light.colour,
                                                                          np.float32)
        macro = np.clip(macro * (gain_rgb * 128.0), 0, 255).astype(np.uint8)
        macro = cv2.resize(macro, (wc, hc), interpolation=cv2.INTER_LINEAR)
        ground = cv2.multiply(ground, macro, scale=1.0 / 128.0)
        if shadow_mask is not None and shadow_box is not None:
            x0, y0, x1, y1 = shadow_box
            roi = ground[y0:y1, x0:x1]
            m = shadow_mask[y0:y1, x0:x1]
            dark = cv2.convertScaleAbs(roi, alpha=shadow_gain)
            roi[...] = cv2.blendLinear(roi, dark, 1.0 - m, m)
        if far.haze is not None:
            r0, r1, w = far.haze
            band = ground[r0:r1]
            indoor = spec.kind in ("concrete", "sports_hall")
            col = (np.array([120, 125, 130], np.float32) if indoor
                   else np.array([225, 205, 185], np.float32)) * gain_rgb
            fog = np.empty_like(band)
            fog[...] = np.clip(col, 0, 255).astype(np.uint8)
            band[...] = cv2.blendLinear(band, fog, 1.0 - w, w)
        if spec.backdrop and far.sky is not None:
            r0, r1, w = far.sky
            band = ground[r0:r1]
            scenery = backdrop_image(spec.backdrop, spec.backdrop_seed, (wc, r1 - r0))
            band[...] = cv2.blendLinear(band, scenery, 1.0 - w, w)
        return ground

    # ------------------------------------------------------------------ objects
    def _objects(self, poses: Sequence[np.ndarray], spec: SceneSpec) -> list[_Object]:
        u = self.scene.ugv
        objs: list[_Object] = []
        tint = np.asarray(spec.ugv_tint, float)
        for k, T in enumerate(poses):
            lv = spec.liveries[k % len(spec.liveries)] if spec.liveries else 0
            parts = crawler_parts(u.width, u.length, u.height, int(lv), bool(spec.lights_on))
            objs.append(_Object(f"ugv{k}", self._compile(parts), T, tint, is_ugv=True,
                                ugv_index=k,
                                antenna=antenna_segment(u.width, u.length, u.height, int(lv))))
        for i, d in enumerate(spec.distractors):
            T = planar_pose(d.x, d.y, d.yaw, self.ground_z)
            objs.append(_Object(f"distractor{i}:{d.kind}",
                                self._compile(distractor_parts(d)), T,
                                np.ones(3)))
        return objs

    def _shadows(self, objs: list[_Object], spec: SceneSpec, T_cam_world: np.ndarray,
                 sun: np.ndarray, shadow_gain: float
                 ) -> tuple[np.ndarray | None, tuple[int, int, int, int] | None]:
        """Shadow mask (float32 0..1 on the canvas, 1 = ground gain ``AO_DARK``) and its bounding
        box, or (None, None). Sun shadows reach ``shadow_gain`` (ambient only); contact shadows
        under the objects reach ``AO_DARK`` whatever the light."""
        wc, hc = self.canvas.size
        mask = np.zeros((hc, wc), np.uint8)
        gz = self.ground_z
        dark = min(shadow_gain, AO_DARK)
        sun_val = 255 if shadow_gain <= dark else int(round(255 * (1 - shadow_gain) / (1 - dark)))
        # Contact shadow (ambient occlusion) under each object: nested footprints, darker inside.
        ao_polys, ao_vals = [], []
        for ob in objs:
            pw = transform_points(ob.T_world_obj, ob.compiled.verts)
            low = pw[pw[:, 2] < gz + 0.15, :2]
            if len(low) < 3:
                continue
            hull = cv2.convexHull(low.astype(np.float32)).reshape(-1, 2).astype(float)
            c = hull.mean(axis=0)
            for grow, val in ((0.16, 80), (0.09, 150), (0.03, 220)):
                d = hull - c
                r = np.linalg.norm(d, axis=1, keepdims=True)
                ao_polys.append(c + d * (1.0 + grow / np.maximum(r, 1e-6)))
                ao_vals.append(val)
        self._fill_ground_polys(mask, T_cam_world, ao_polys, ao_vals)
        ao = mask
        mask = np.zeros((hc, wc), np.uint8)
        polys = [np.asarray(p, float) for p in spec.shadows]
        if sun[2] > 0.05:
            for ob in objs:
                co = ob.compiled
                pw = transform_points(ob.T_world_obj, co.verts)
                sh = pw[:, :2] - sun[None, :2] * ((pw[:, 2] - gz) / sun[2])[:, None]
                for f0, f1 in co.part_faces:
                    part_pts = sh[co.starts[f0]:co.starts[f1]]
                    polys.append(cv2.convexHull(part_pts.astype(np.float32)).reshape(-1, 2))
        self._fill_ground_polys(mask, T_cam_world, polys, [sun_val] * len(polys))
        if sun[2] > 0.05:
            for ob in objs:
                if ob.antenna is not None:
                    a = transform_points(ob.T_world_obj, ob.antenna)
                    sh = a[:, :2] - sun[None, :2] * ((a[:, 2] - gz) / sun[2])[:, None]
                    pc = transform_points(T_cam_world, np.column_stack([sh, [gz, gz]]))
                    if np.all(pc[:, 2] > NEAR):
                        p = self.canvas.project(pc)
                        cv2.line(mask, tuple(int(v) for v in np.round(p[0] * 16)),
                                 tuple(int(v) for v in np.round(p[1] * 16)), sun_val, 1,
                                 cv2.LINE_AA, 4)
        mask = cv2.max(mask, ao)
        pts = cv2.findNonZero(mask)
        if pts is None:
            return None, None
        soft = spec.light.shadow_softness_px
        x, y, w, h = cv2.boundingRect(pts)
        pad = int(3 * soft) + 2
        box = (max(x - pad, 0), max(y - pad, 0), min(x + w + pad, wc), min(y + h + pad, hc))
        x0, y0, x1, y1 = box
        out = np.zeros((hc, wc), np.float32)
        roi = mask[y0:y1, x0:x1].astype(np.float32) * (1.0 / 255.0)
        out[y0:y1, x0:x1] = cv2.GaussianBlur(roi, (0, 0), max(soft, 1.0))
        return out, box

    def _draw_object(self, img: np.ndarray, ob: _Object, T_cam_world: np.ndarray,
                     sun: np.ndarray, spec: SceneSpec, norm: float) -> None:
        T_cam_obj = T_cam_world @ ob.T_world_obj
        draw_object(img, self.canvas, ob.compiled, T_cam_obj, ob.T_world_obj[:3, :3], sun,
                    spec.light.ambient, spec.light.diffuse, norm,
                    np.asarray(spec.light.colour, float), ob.tint, ob.drawn)
        if ob.antenna is not None:
            pc = transform_points(T_cam_obj, ob.antenna)
            if np.all(pc[:, 2] > NEAR):
                p = self.canvas.project(pc)
                thick = 2 if pc[0, 2] < 2.5 else 1
                cv2.line(img, tuple(int(v) for v in np.round(p[0] * 16)),
                         tuple(int(v) for v in np.round(p[1] * 16)), (35, 35, 35), thick,
                         cv2.LINE_AA, 4)

    def _reflections(self, img: np.ndarray, objs: Sequence[_Object], T_cam_world: np.ndarray,
                     sun: np.ndarray, spec: SceneSpec, norm: float) -> None:
        """The mirror images of ``objs`` (far to near) in a glossy floor, blended into ``img``.

        Each object is drawn reflected in the ground plane (z = ground height, world frame) onto
        a copy of the ground, lit as the object itself is (a mirror shows its sides and
        underside); the copy is blurred by ``spec.gloss_blur_px`` and mixed in with strength
        ``spec.floor_gloss`` where a reflection landed. Called before the objects are drawn, so
        they cover their own reflections; the ground truth is not affected.
        """
        mirror = np.diag([1.0, 1.0, -1.0, 1.0])
        mirror[2, 3] = 2.0 * self.ground_z
        layer = img.copy()
        for ob in objs:
            draw_object(layer, self.canvas, ob.compiled, T_cam_world @ mirror @ ob.T_world_obj,
                        ob.T_world_obj[:3, :3], sun, spec.light.ambient, spec.light.diffuse,
                        norm, np.asarray(spec.light.colour, float), ob.tint, None)
        landed = np.any(layer != img, axis=2).astype(np.float32)
        if not landed.any():
            return
        if spec.gloss_blur_px > 0:
            layer = cv2.GaussianBlur(layer, (0, 0), spec.gloss_blur_px)
            landed = cv2.GaussianBlur(landed, (0, 0), spec.gloss_blur_px)
        a = (min(float(spec.floor_gloss), 1.0) * landed)[..., None]
        out = img.astype(np.float32)
        out += (layer.astype(np.float32) - out) * a
        img[...] = np.clip(out, 0, 255).astype(np.uint8)

    def _motion_blur(self, img: np.ndarray, ob: _Object, T_cam_world: np.ndarray,
                     velocity: np.ndarray, exposure_s: float) -> None:
        if exposure_s <= 0 or not ob.drawn:
            return
        c0 = ob.T_world_obj[:3, 3]
        pts = transform_points(T_cam_world, np.stack([c0, c0 + velocity * exposure_s]))
        if np.any(pts[:, 2] <= NEAR):
            return
        p = self.canvas.project(pts)
        d = p[1] - p[0]
        length = float(np.hypot(*d))
        if length < 1.0:
            return
        h, w = img.shape[:2]
        allp = np.concatenate([f.polygon for f in ob.drawn])
        pad = int(np.ceil(length)) + 2
        x0 = max(int(allp[:, 0].min()) - pad, 0)
        y0 = max(int(allp[:, 1].min()) - pad, 0)
        x1 = min(int(allp[:, 0].max()) + pad + 1, w)
        y1 = min(int(allp[:, 1].max()) + pad + 1, h)
        if x1 - x0 < 2 or y1 - y0 < 2:
            return
        roi = img[y0:y1, x0:x1]
        mask = np.zeros(roi.shape[:2], np.float32)
        for f in ob.drawn:
            fill_poly(mask, f.polygon - (x0, y0), 1.0)
        k = line_kernel(length, float(np.arctan2(d[1], d[0])))
        blurred = cv2.filter2D(roi, -1, k, borderType=cv2.BORDER_REPLICATE).astype(np.float32)
        mb = cv2.filter2D(mask, -1, k, borderType=cv2.BORDER_CONSTANT)
        a = np.maximum(mb, mask)[..., None]
        out = roi.astype(np.float32)
        out += (blurred - out) * a
        roi[...] = np.clip(out, 0, 255).astype(np.uint8)

    # ------------------------------------------------------------------ API
    def render(self, poses: Sequence[ArrayLike], spec: SceneSpec, *,
               velocities: Sequence[ArrayLike] | None = None,
               T_cam_world: ArrayLike | None = None) -> RenderedFrame:
        """Render UGVs at ``poses`` (``T_world_ugv`` 4x4 each; may be empty for a negative).

        ``velocities`` (m/s, world, one (3,) per pose) blur moving UGVs over
        ``spec.photometric.exposure_s``; ``T_cam_world`` overrides the scene's camera pose.
        """
        Tcw = self.scene.T_cam_world if T_cam_world is None else np.asarray(T_cam_world, float)
        if Tcw.shape != (4, 4):
            raise ValueError(f"T_cam_world must be 4x4, got {Tcw.shape}")
        poses = [np.asarray(T, dtype=float) for T in poses]
        for i, T in enumerate(poses):
            if T.shape != (4, 4) or not np.all(np.isfinite(T)):
                raise ValueError(f"pose {i} must be a finite 4x4 T_world_ugv")
        if velocities is not None and len(velocities) != len(poses):
            raise ValueError(f"{len(velocities)} velocities for {len(poses)} poses")
        lt = spec.light
        sun = np.array([np.cos(lt.elevation) * np.cos(lt.azimuth),
                        np.cos(lt.elevation) * np.sin(lt.azimuth), np.sin(lt.elevation)])
        light_gain = lt.ambient + lt.diffuse * max(sun[2], 0.0)
        norm = light_gain   # lit ground = gain 1
        objs = self._objects(poses, spec)
        shadow_gain = lt.ambient / norm
        shadow, box = self._shadows(objs, spec, Tcw, sun, shadow_gain)
        img = self._ground(spec, Tcw, shadow, box, min(shadow_gain, AO_DARK))
        frame_obj = _Object("frame", self._frame,
                            planar_pose(0.0, 0.0, 0.0, self.ground_z), np.ones(3))
        C = -Tcw[:3, :3].T @ Tcw[:3, 3]
        order = sorted(range(len(objs)),
                       key=lambda i: -float(np.hypot(*(objs[i].T_world_obj[:2, 3] - C[:2]))))
        if spec.floor_gloss > 0:
            self._reflections(img, ([frame_obj] if spec.show_frame else [])
                              + [objs[i] for i in order], Tcw, sun, spec, norm)
        if spec.show_frame:
            self._draw_object(img, frame_obj, Tcw, sun, spec, norm)
        for i in order:
            ob = objs[i]
            self._draw_object(img, ob, Tcw, sun, spec, norm)
            if ob.is_ugv and velocities is not None:
                self._motion_blur(img, ob, Tcw, np.asarray(velocities[ob.ugv_index], float),
                                  spec.photometric.exposure_s)
        truths = self._truth(objs, order, Tcw)
        faces = [("frame", f.tag, f.polygon) for f in frame_obj.drawn] if spec.show_frame else []
        for i in order:
            faces += [(objs[i].name, f.tag, f.polygon) for f in objs[i].drawn]
        out = self.canvas.distort(img)
        rng = np.random.default_rng([int(spec.seed) & 0xFFFFFFFF, 0xF0E])
        out = self.photometric.apply(out, spec.photometric, rng)
        return RenderedFrame(image=out, T_cam_world=Tcw, ugvs=truths, spec=spec,
                             faces=tuple(faces))

    def _truth(self, objs: list[_Object], order: list[int], Tcw: np.ndarray
               ) -> tuple[UgvTruth, ...]:
        cam = self.scene.camera
        corners = self.scene.corners_ugv
        truths: dict[int, UgvTruth] = {}
        rank = {i: r for r, i in enumerate(order)}
        for i, ob in enumerate(objs):
            if not ob.is_ugv:
                continue
            T_cam_ugv = Tcw @ ob.T_world_obj
            pc = transform_points(T_cam_ugv, corners)
            px, in_front = cam.project(pc)
            inside = cam.in_image(px) & in_front
            vis = np.where(inside, 2, 0).astype(np.int64)
            # Top face turned away from the camera: the corners are hidden by the body.
            top_n = T_cam_ugv[:3, 2]
            if float(top_n @ pc.mean(axis=0)) >= 0:
                vis[inside] = 1
            ideal = np.full((4, 2), np.nan)
            ideal[in_front] = self.canvas.project(pc[in_front])
            later = [objs[j] for j in order if rank[j] > rank[i]]
            for c in np.nonzero(vis == 2)[0]:
                p = (float(ideal[c, 0]), float(ideal[c, 1]))
                for other in later:
                    if any(cv2.pointPolygonTest(f.polygon.astype(np.float32).reshape(-1, 1, 2), p,
                                                True) >= -0.5 for f in other.drawn):
                        vis[c] = 1
                        break
            truths[ob.ugv_index] = UgvTruth(T_world_ugv=ob.T_world_obj.copy(), T_cam_ugv=T_cam_ugv,
                                            corners_px=px, visibility=vis)
        return tuple(truths[k] for k in sorted(truths))
