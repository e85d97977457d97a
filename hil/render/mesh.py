"""Flat-shaded polygon meshes: faces with albedo, optional texture, and the builders for boxes,
extruded profiles and cylinders. Coordinates in the owning object's frame, metres.

Faces are convex planar polygons wound counter-clockwise seen from outside, so the outward normal
is ``(v1 - v0) x (v2 - v0)``; a face is drawn only when its outside faces the camera.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Face:
    """One convex planar polygon.

    ``texture`` (uint8 BGR) is mapped onto ``tex_quad`` (4 points in the face's plane, matching the
    texture's top-left, top-right, bottom-right, bottom-left corners); ``color`` (BGR, 0..255)
    is then a per-channel gain of 1/255 units, i.e. white = keep the texture.
    ``emissive`` faces ignore the lighting (lamps). ``tag`` names the face for tests.
    """

    verts: np.ndarray
    color: tuple[float, float, float]
    texture: np.ndarray | None = field(default=None, repr=False)
    tex_quad: np.ndarray | None = field(default=None, repr=False)
    emissive: bool = False
    tag: str = ""

    @property
    def normal(self) -> np.ndarray:
        v = self.verts
        n = np.cross(v[1] - v[0], v[2] - v[0])
        norm = np.linalg.norm(n)
        return n / norm if norm > 0 else n


def quad(p0, p1, p2, p3, color, **kw) -> Face:
    """A face from 4 corners, counter-clockwise seen from outside."""
    return Face(np.array([p0, p1, p2, p3], dtype=np.float64), tuple(color), **kw)


def box(x0: float, x1: float, y0: float, y1: float, z0: float, z1: float, color,
        colors: dict[str, tuple] | None = None, textures: dict[str, np.ndarray] | None = None,
        skip: tuple[str, ...] = (), tag: str = "") -> list[Face]:
    """Axis-aligned box faces named top/bottom/front(+y)/rear(-y)/right(+x)/left(-x).

    Texture corners: for side faces, top-left is the upper corner on the left when seen from
    outside; for the top, top-left is (x0, y1) (front-left, +y up in the texture).
    """
    colors = colors or {}
    textures = textures or {}
    c = [[x0, y0, z0], [x1, y0, z0], [x1, y1, z0], [x0, y1, z0],
         [x0, y0, z1], [x1, y0, z1], [x1, y1, z1], [x0, y1, z1]]
    c = np.array(c, dtype=np.float64)
    # (name, ccw indices from outside, texture order tl, tr, br, bl)
    spec = {
        "top": ([4, 5, 6, 7], [7, 6, 5, 4]),
        "bottom": ([0, 3, 2, 1], [0, 1, 2, 3]),
        "front": ([2, 3, 7, 6], [6, 7, 3, 2]),
        "rear": ([0, 1, 5, 4], [4, 5, 1, 0]),
        "right": ([1, 2, 6, 5], [5, 6, 2, 1]),
        "left": ([0, 4, 7, 3], [7, 4, 0, 3]),
    }
    faces = []
    for name, (idx, tex_idx) in spec.items():
        if name in skip:
            continue
        tex = textures.get(name)
        faces.append(Face(c[idx], tuple(colors.get(name, color)), texture=tex,
                          tex_quad=c[tex_idx] if tex is not None else None,
                          tag=f"{tag}.{name}" if tag else name))
    return faces


def extrude_x(profile_yz: np.ndarray, x0: float, x1: float, color, side_color=None,
              side_texture: np.ndarray | None = None, texture_side: str = "+x",
              tag: str = "") -> list[Face]:
    """Prism of a convex y-z profile (counter-clockwise seen from +x) between x0 < x1.

    The side face at ``texture_side`` gets ``side_texture`` over the profile's bounding rectangle.
    """
    p = np.asarray(profile_yz, dtype=np.float64)
    n = len(p)
    plus = np.column_stack([np.full(n, x1), p])
    minus = np.column_stack([np.full(n, x0), p])[::-1]
    ymin, zmin = p.min(axis=0)
    ymax, zmax = p.max(axis=0)
    faces = []
    for sign, verts, x in (("+x", plus, x1), ("-x", minus, x0)):
        tex = side_texture if sign == texture_side else None
        tq = None
        if tex is not None:
            # Seen from +x the viewer's right is +y; seen from -x it is -y.
            if sign == "+x":
                tq = np.array([[x, ymin, zmax], [x, ymax, zmax], [x, ymax, zmin], [x, ymin, zmin]])
            else:
                tq = np.array([[x, ymax, zmax], [x, ymin, zmax], [x, ymin, zmin], [x, ymax, zmin]])
        faces.append(Face(verts, tuple(side_color or color), texture=tex, tex_quad=tq,
                          tag=f"{tag}.side{sign}"))
    for i in range(n):
        a, b = p[i], p[(i + 1) % n]
        faces.append(Face(np.array([[x0, *a], [x0, *b], [x1, *b], [x1, *a]]), tuple(color),
                          tag=f"{tag}.strip{i}"))
    return faces


def cylinder_z(cx: float, cy: float, radius: float, z0: float, z1: float, color, sides: int = 12,
               top_color=None, tag: str = "") -> list[Face]:
    """Upright faceted cylinder (a ``sides``-gon prism) from z0 to z1."""
    a = np.linspace(0, 2 * np.pi, sides, endpoint=False)
    ring = np.column_stack([cx + radius * np.cos(a), cy + radius * np.sin(a)])
    faces = [Face(np.column_stack([ring, np.full(sides, z1)]), tuple(top_color or color),
                  tag=f"{tag}.top")]
    for i in range(sides):
        p, q = ring[i], ring[(i + 1) % sides]
        faces.append(Face(np.array([[*p, z0], [*q, z0], [*q, z1], [*p, z1]]), tuple(color),
                          tag=f"{tag}.side{i}"))
    return faces


def frustum_z(cx: float, cy: float, r0: float, r1: float, z0: float, z1: float, color,
              sides: int = 12, tag: str = "") -> list[Face]:
    """Upright faceted truncated cone, radius r0 at z0 and r1 at z1 (r1 may be ~0: a cone)."""
    a = np.linspace(0, 2 * np.pi, sides, endpoint=False)
    c, s = np.cos(a), np.sin(a)
    lo = np.column_stack([cx + r0 * c, cy + r0 * s, np.full(sides, z0)])
    hi = np.column_stack([cx + r1 * c, cy + r1 * s, np.full(sides, z1)])
    faces = []
    if r1 > 1e-4:
        faces.append(Face(hi.copy(), tuple(color), tag=f"{tag}.top"))
    for i in range(sides):
        j = (i + 1) % sides
        if r1 > 1e-4:
            faces.append(Face(np.array([lo[i], lo[j], hi[j], hi[i]]), tuple(color),
                              tag=f"{tag}.side{i}"))
        else:
            faces.append(Face(np.array([lo[i], lo[j], hi[i]]), tuple(color), tag=f"{tag}.side{i}"))
    return faces


@dataclass(frozen=True)
class Part:
    """A convex group of faces drawn together (back faces culled, no sorting needed inside)."""

    faces: tuple[Face, ...]
    name: str = ""
    #: draw order class inside the object: lower first (body before details on top)
    layer: int = 0
    #: does it count as an occluder of the object's own corners
    occludes_own: bool = False

    def centroid(self) -> np.ndarray:
        return np.mean(np.concatenate([f.verts for f in self.faces]), axis=0)

    def points(self) -> np.ndarray:
        return np.concatenate([f.verts for f in self.faces])
