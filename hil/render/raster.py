"""Rasterising convex faces onto the ideal canvas: camera transform, near-plane clipping,
back-face culling, flat shading and perspective-correct texture mapping of quads."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from hil.render.canvas import IdealCanvas
from hil.render.mesh import Part

NEAR = 0.05          # near plane, m in front of the camera
SHIFT = 4            # fixed-point bits of polygon vertices (1/16 px)
_SCALE = float(1 << SHIFT)


def clip_near(poly: np.ndarray, near: float = NEAR) -> np.ndarray:
    """Sutherland-Hodgman clip of a convex polygon (n, 3) in F^C to z >= near."""
    z = poly[:, 2]
    if np.all(z >= near):
        return poly
    if np.all(z < near):
        return poly[:0]
    out = []
    n = len(poly)
    for i in range(n):
        a, b = poly[i], poly[(i + 1) % n]
        ina, inb = a[2] >= near, b[2] >= near
        if ina:
            out.append(a)
        if ina != inb:
            t = (near - a[2]) / (b[2] - a[2])
            out.append(a + t * (b - a))
    return np.array(out) if out else poly[:0]


def to_fixed(px: np.ndarray) -> np.ndarray:
    """Pixels (n, 2) as int32 fixed point for ``shift=SHIFT``, clamped to a safe range."""
    return np.round(np.clip(px, -1e5, 1e5) * _SCALE).astype(np.int32)


def fill_poly(img: np.ndarray, px: np.ndarray, colour, aa: bool = True) -> None:
    """Fill a convex polygon given in float pixels."""
    cv2.fillConvexPoly(img, to_fixed(px), colour, cv2.LINE_AA if aa else cv2.LINE_8, SHIFT)


def draw_textured(img: np.ndarray, poly_px: np.ndarray, quad_px: np.ndarray, texture: np.ndarray,
                  gain: np.ndarray) -> bool:
    """Map ``texture`` onto ``quad_px`` (tl, tr, br, bl canvas pixels), shaded by per-channel
    ``gain``, inside the convex ``poly_px``. Returns False if the polygon misses the canvas."""
    h, w = img.shape[:2]
    x0 = max(int(np.floor(poly_px[:, 0].min())) - 1, 0)
    y0 = max(int(np.floor(poly_px[:, 1].min())) - 1, 0)
    x1 = min(int(np.ceil(poly_px[:, 0].max())) + 2, w)
    y1 = min(int(np.ceil(poly_px[:, 1].max())) + 2, h)
    if x1 <= x0 or y1 <= y0:
        return False
    th, tw = texture.shape[:2]
    src = np.array([[-0.5, -0.5], [tw - 0.5, -0.5], [tw - 0.5, th - 0.5], [-0.5, th - 0.5]],
                   np.float32)
    dst = (quad_px - (x0, y0)).astype(np.float32)
    H = cv2.getPerspectiveTransform(src, dst)
    rw, rh = x1 - x0, y1 - y0
    warped = cv2.warpPerspective(texture, H, (rw, rh), flags=cv2.INTER_LINEAR,
                                 borderMode=cv2.BORDER_REPLICATE)
    mask = np.zeros((rh, rw), np.uint8)
    cv2.fillConvexPoly(mask, to_fixed(poly_px - (x0, y0)), 255, cv2.LINE_AA, SHIFT)
    roi = img[y0:y1, x0:x1]
    shaded = warped.astype(np.float32) * gain.astype(np.float32)
    alpha = mask.astype(np.float32) * (1.0 / 255.0)
    out = roi.astype(np.float32)
    out += (shaded - out) * alpha[..., None]
    np.clip(out, 0, 255, out=out)
    roi[...] = out.astype(np.uint8)
    return True


@dataclass
class DrawnFace:
    """A face drawn on the canvas: its polygon (canvas px) and owner part name."""

    polygon: np.ndarray
    part: str
    tag: str


@dataclass(frozen=True)
class CompiledObject:
    """All faces of an object's parts stacked, for one transform per object and frame."""

    parts: tuple[Part, ...]
    faces: tuple  # tuple[Face, ...] in part order
    verts: np.ndarray          # (N, 3)
    starts: np.ndarray         # (F + 1,)
    normals: np.ndarray        # (F, 3)
    colours: np.ndarray        # (F, 3)
    emissive: np.ndarray       # (F,)
    part_faces: tuple[tuple[int, int], ...]
    part_centroids: np.ndarray  # (P, 3)
    layers: np.ndarray          # (P,)


def compile_object(parts: tuple[Part, ...]) -> CompiledObject:
    faces = tuple(f for p in parts for f in p.faces)
    verts = np.concatenate([f.verts for f in faces])
    sizes = [len(f.verts) for f in faces]
    starts = np.cumsum([0] + sizes)
    v0, v1, v2 = verts[starts[:-1]], verts[starts[:-1] + 1], verts[starts[:-1] + 2]
    normals = np.cross(v1 - v0, v2 - v0)
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-300)
    ranges = []
    centroids = []
    k = 0
    for p in parts:
        ranges.append((k, k + len(p.faces)))
        centroids.append(verts[starts[k]:starts[k + len(p.faces)]].mean(axis=0))
        k += len(p.faces)
    return CompiledObject(
        parts=parts, faces=faces, verts=verts, starts=starts, normals=normals,
        colours=np.array([f.color for f in faces], dtype=np.float64),
        emissive=np.array([f.emissive for f in faces], dtype=bool), part_faces=tuple(ranges),
        part_centroids=np.array(centroids), layers=np.array([p.layer for p in parts]))


def draw_object(img: np.ndarray, canvas: IdealCanvas, co: CompiledObject, T_cam_obj: np.ndarray,
                R_world_obj: np.ndarray, sun: np.ndarray, ambient: float, diffuse: float,
                norm: float, light_colour: np.ndarray, tint: np.ndarray,
                drawn: list[DrawnFace] | None = None) -> None:
    """Draw an object: parts by (layer, far to near), faces in order, back faces culled.

    Face gain = (ambient + diffuse * max(0, n . sun)) / norm (``norm`` makes lit ground 1).
    """
    R, t = T_cam_obj[:3, :3], T_cam_obj[:3, 3]
    vc = co.verts @ R.T + t
    starts = co.starts
    facing = np.einsum("ij,ij->i", co.normals @ R.T, vc[starts[:-1]]) < -1e-9
    if not facing.any():
        return
    lam = np.clip((co.normals @ R_world_obj.T) @ sun, 0.0, None)
    gains = np.minimum((ambient + diffuse * lam) / norm, 1.6)
    colours = co.colours * (gains[:, None] * (light_colour * tint))
    colours[co.emissive] = co.colours[co.emissive] * tint
    np.minimum(colours, 255.0, out=colours)
    all_front = bool(np.all(vc[:, 2] >= NEAR))
    if all_front:
        px_all = canvas.project(vc)
        fx_all = to_fixed(px_all)
    depth = np.linalg.norm(co.part_centroids @ R.T + t, axis=1)
    order = np.lexsort((-depth, co.layers))
    faces = co.faces
    names = [p.name for p in co.parts]
    for pi in order:
        f0, f1 = co.part_faces[pi]
        for fi in range(f0, f1):
            if not facing[fi]:
                continue
            face = faces[fi]
            a, b = starts[fi], starts[fi + 1]
            if all_front:
                px = px_all[a:b]
                fixed = fx_all[a:b]
            else:
                poly_c = clip_near(vc[a:b])
                if len(poly_c) < 3:
                    continue
                px = canvas.project(poly_c)
                fixed = to_fixed(px)
            colour = colours[fi]
            done = False
            if face.texture is not None and face.tex_quad is not None:
                tq = face.tex_quad @ R.T + t
                if np.all(tq[:, 2] > NEAR):
                    done = draw_textured(img, px, canvas.project(tq), face.texture,
                                         colour / 255.0)
            if not done:
                cv2.fillConvexPoly(img, fixed, (float(colour[0]), float(colour[1]),
                                                float(colour[2])), cv2.LINE_AA, SHIFT)
            if drawn is not None:
                drawn.append(DrawnFace(px, names[pi], face.tag))
