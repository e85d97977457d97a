"""Static objects of the scene in their own frames (metres, Z up, origin on the ground at the
object's footprint centre): the hanging frame and the distractors."""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from hil.render.mesh import Part, box, cylinder_z, frustum_z

#: Distractor kinds: cardboard box / crate, traffic cone, pole (people-sized post), person,
#: barrel, and a block painted like a crawler (a hard negative).
DISTRACTOR_KINDS = ("box", "cone", "pole", "person", "barrel", "block")


@dataclass(frozen=True)
class Distractor:
    """One distractor standing on the ground at world (x, y), heading ``yaw`` rad.

    ``size`` (sx, sy, sz) m is the footprint and height; ``colour``/``colour2`` BGR 0..255.
    """

    kind: str
    x: float
    y: float
    yaw: float
    size: tuple[float, float, float]
    colour: tuple[float, float, float]
    colour2: tuple[float, float, float] = (200.0, 200.0, 200.0)

    def __post_init__(self) -> None:
        if self.kind not in DISTRACTOR_KINDS:
            raise ValueError(f"unknown distractor kind {self.kind!r}; expected {DISTRACTOR_KINDS}")
        if min(self.size) <= 0:
            raise ValueError(f"distractor size must be > 0, got {self.size}")


@lru_cache(maxsize=256)
def distractor_parts(d: Distractor) -> tuple[Part, ...]:
    """Parts of a distractor in its own frame (z = 0 on the ground)."""
    sx, sy, sz = d.size
    c, c2 = d.colour, d.colour2
    if d.kind in ("box", "block"):
        colors = {"top": tuple(min(255.0, v * 1.05) for v in c)}
        faces = box(-sx / 2, sx / 2, -sy / 2, sy / 2, 0.0, sz, c, colors=colors, skip=("bottom",),
                    tag=d.kind)
        parts = [Part(tuple(faces), d.kind)]
        if d.kind == "box":   # a strip of tape over the lid
            tape = box(-sx / 2 - 0.002, sx / 2 + 0.002, -0.03, 0.03, sz - 0.002, sz + 0.002, c2,
                       skip=("bottom",), tag="tape")
            parts.append(Part(tuple(tape), "tape", layer=1))
        return tuple(parts)
    if d.kind == "cone":
        r = sx / 2
        base = box(-r * 1.2, r * 1.2, -r * 1.2, r * 1.2, 0.0, 0.03, (30, 30, 30),
                   skip=("bottom",), tag="cone_base")
        low = frustum_z(0, 0, r, r * 0.62, 0.03, sz * 0.45, c, tag="cone_low")
        band = frustum_z(0, 0, r * 0.62, r * 0.38, sz * 0.45, sz * 0.72, c2, tag="cone_band")
        tip = frustum_z(0, 0, r * 0.38, 0.0, sz * 0.72, sz, c, tag="cone_tip")
        return (Part(tuple(base), "base"), Part(tuple(low), "low", layer=1),
                Part(tuple(band), "band", layer=2), Part(tuple(tip), "tip", layer=3))
    if d.kind == "pole":
        r = sx / 2
        return (Part(tuple(cylinder_z(0, 0, r, 0.0, sz, c, sides=10, tag="pole")), "pole"),)
    if d.kind == "barrel":
        r = sx / 2
        return (Part(tuple(cylinder_z(0, 0, r, 0.0, sz, c, sides=14, top_color=c2,
                                      tag="barrel")), "barrel"),)
    # person: legs, torso, head (faceted cylinders stacked).
    r = sx / 2
    legs = cylinder_z(0, 0, r * 0.8, 0.0, sz * 0.47, c2, sides=10, tag="legs")
    torso = cylinder_z(0, 0, r, sz * 0.47, sz * 0.82, c, sides=10, tag="torso")
    head = cylinder_z(0, 0, r * 0.45, sz * 0.84, sz, (80, 120, 170), sides=8, tag="head")
    return (Part(tuple(legs), "legs"), Part(tuple(torso), "torso", layer=1),
            Part(tuple(head), "head", layer=2))


def hanging_frame_parts(length: float, width: float, height: float,
                        colour=(70, 75, 80)) -> tuple[Part, ...]:
    """The hanging frame: a platform ``width`` (x) x ``length`` (y) x ``height`` m with side rails
    and lifting lugs, z = 0 at the ground."""
    deck = box(-width / 2, width / 2, -length / 2, length / 2, 0.0, height * 0.8,
               tuple(v * 0.8 for v in colour), skip=("bottom",), tag="frame_deck")
    parts = [Part(tuple(deck), "frame_deck")]
    rw = 0.035
    for sx in (-1, 1):
        x0 = sx * width / 2
        rail = box(min(x0, x0 - sx * rw), max(x0, x0 - sx * rw), -length / 2, length / 2, 0.0,
                   height, colour, skip=("bottom",), tag="frame_rail")
        parts.append(Part(tuple(rail), "frame_rail", layer=1))
        for sy in (-1, 1):
            lx, ly = x0 - sx * rw / 2, sy * (length / 2 - 0.05)
            lug = box(lx - 0.02, lx + 0.02, ly - 0.02, ly + 0.02, height, height + 0.06,
                      (40, 150, 200), skip=("bottom",), tag="frame_lug")
            parts.append(Part(tuple(lug), "frame_lug", layer=2))
    return tuple(parts)


def footprint_radius(d: Distractor) -> float:
    """Radius (m) of a circle around the distractor's footprint."""
    return float(np.hypot(d.size[0], d.size[1]) / 2)
