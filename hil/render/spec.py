"""What a frame shows besides the UGV poses: ground kind, light, markings, shadows, distractors
and the photometric chain. Plain frozen dataclasses, sampled by :mod:`hil.render.sampling`."""

from __future__ import annotations

from dataclasses import dataclass, field

from hil.render.objects import Distractor


@dataclass(frozen=True)
class Light:
    """Sun (or hall lights) and sky: direction, ambient/diffuse weights and colour (BGR gains).

    ``azimuth`` rad from world +X towards +Y, ``elevation`` rad above the horizon.
    ``shadow_softness_px`` blurs cast shadow edges.
    """

    azimuth: float = 0.8
    elevation: float = 0.9
    ambient: float = 0.45
    diffuse: float = 0.75
    colour: tuple[float, float, float] = (1.0, 1.0, 1.0)
    shadow_softness_px: float = 1.0


@dataclass(frozen=True)
class Photometric:
    """Camera response applied to the final image.

    ``exposure`` gain (dim < 1 < intense), ``contrast`` about mid-grey, ``gamma``, white balance
    ``wb`` (BGR gains), ``saturation``, ``vignette`` strength (0 none), ``noise_sigma`` (grey
    levels), ``blur_sigma`` px (defocus, 0 none), ``jpeg_quality`` (0 = no recompression),
    ``exposure_s`` (s, sets the motion blur of moving UGVs), ``shake_px`` (camera shake blur).
    """

    exposure: float = 1.0
    contrast: float = 1.0
    gamma: float = 1.0
    wb: tuple[float, float, float] = (1.0, 1.0, 1.0)
    saturation: float = 1.0
    vignette: float = 0.0
    noise_sigma: float = 0.0
    blur_sigma: float = 0.0
    jpeg_quality: int = 0
    exposure_s: float = 0.0
    shake_px: float = 0.0
    shake_angle: float = 0.0


@dataclass(frozen=True)
class Marking:
    """Painted ground marking: a convex polygon in world x, y (m) on the ground, BGR colour."""

    polygon: tuple[tuple[float, float], ...]
    colour: tuple[float, float, float]


@dataclass(frozen=True)
class SceneSpec:
    """Everything about a frame except the UGV poses. ``seed`` drives the sensor noise only."""

    kind: str = "asphalt"
    variant: int = 0
    tex_rotation: float = 0.0
    tex_offset: tuple[float, float] = (0.0, 0.0)
    tex_scale: float = 1.0
    ground_tint: tuple[float, float, float] = (1.0, 1.0, 1.0)
    light: Light = field(default_factory=Light)
    markings: tuple[Marking, ...] = ()
    #: large cast shadows (buildings, trees): convex polygons in world x, y on the ground
    shadows: tuple[tuple[tuple[float, float], ...], ...] = ()
    distractors: tuple[Distractor, ...] = ()
    show_frame: bool = True
    liveries: tuple[int, ...] = (0,)
    lights_on: bool = False
    ugv_tint: tuple[float, float, float] = (1.0, 1.0, 1.0)
    photometric: Photometric = field(default_factory=Photometric)
    seed: int = 0
    #: photograph seen above the horizon (a backdrop key of hil.render.photos; "" = sky haze)
    backdrop: str = ""
    backdrop_seed: int = 0
    #: glossy floor (polished hall floors, tiles): strength of the objects' mirror image in the
    #: ground, 0 = matt .. 1 = a perfect mirror, and the blur of that image (px)
    floor_gloss: float = 0.0
    gloss_blur_px: float = 0.0
