"""Domain randomisation for transfer (Tobin et al. 2017; Tremblay et al. 2018).

A domain-randomised frame draws, besides the scene of :func:`hil.render.sampling.random_scene`,
three *domain axes* that the transfer protocol can hold out of training:

- ``appearance``: the UGV's appearance family (:data:`hil.render.crawler.APPEARANCE_FAMILIES`);
- ``ground``: the ground kind (:data:`hil.render.textures.GROUND_KINDS`, "photo" = a real
  photograph);
- ``mount``: the camera mount family (:data:`MOUNT_FAMILIES`): "carrier" is the configured mount
  (with its tolerance jitter), the others are hand-held or tripod cameras of random height,
  pitch, roll, field of view and barrel distortion, anywhere around the UGV.

:class:`DomainFilter` says which values an axis may take (``--hold-out`` / ``--only`` of
``ugv-recovery render``). Every draw comes from the frame's own generator, so a frame's look is a
pure function of (seed, frame index). World frame F^W, metres, radians, pixels.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from estimators.camera import CameraModel
from hil.render.crawler import APPEARANCE_FAMILIES, livery_index
from hil.render.textures import GROUND_KINDS
from recovery.geometry import (
    Scene,
    ground_z,
    invert_transform,
    make_transform,
    rot_x,
    rot_z,
    transform_points,
)


@dataclass(frozen=True)
class MountFamily:
    """A family of camera mounts: height above the ground (m), pitch below the horizon and
    roll about the optical axis (degrees), horizontal field of view (degrees) and the barrel
    strength (share by which the image corner's radius shrinks, 0 = pinhole)."""

    height_m: tuple[float, float]
    pitch_deg: tuple[float, float]
    roll_deg: float
    hfov_deg: tuple[float, float] = (50.0, 120.0)
    barrel: tuple[float, float] = (0.0, 0.28)


#: Mount families; "carrier" (None) is the configured mount with its jitter.
MOUNT_FAMILIES: dict[str, MountFamily | None] = {
    "carrier": None,
    "handheld": MountFamily((0.5, 1.6), (10.0, 45.0), 15.0),
    "low": MountFamily((0.3, 0.5), (5.0, 25.0), 15.0),
    "high": MountFamily((1.6, 2.0), (25.0, 50.0), 15.0),
}
#: Relative weights of the values of each axis (before a filter removes some).
WEIGHTS = {
    "appearance": {"classic": 0.25, "paper": 0.35, "random": 0.3, "bright": 0.1, "camo": 0.1},
    "ground": dict.fromkeys(GROUND_KINDS, 1.0) | {"photo": 2.0},
    "mount": {"carrier": 0.25, "handheld": 0.45, "low": 0.15, "high": 0.15},
}
AXES = tuple(WEIGHTS)
#: Holding these out of training is the transfer protocol's default (MODELS.md).
PROTOCOL_HOLD_OUT = {"appearance": ("bright", "camo"), "ground": ("mud",), "mount": ("low",)}
#: Photographs above the horizon in this share of the frames (when the horizon shows).
BACKDROP_SHARE = 0.6
#: UGV centre distance from the camera (m) for free mounts.
DISTANCE_M = (0.7, 9.0)
#: The "paper" appearance (the authors' real UGV) is seen as in their UGVKP photographs: mostly
#: from a hand-held camera, the whole UGV in view 1.8-6 m away, a 70-110 deg lens.
PAPER_MOUNT_WEIGHTS = {"carrier": 0.15, "handheld": 0.7, "low": 0.05, "high": 0.1}
PAPER_DISTANCE_M = (1.8, 6.0)
#: ... seen from 18-50 deg above (the elevation of the UGV centre from the camera; the UGVKP
#: frames are near 30 deg)
PAPER_ELEVATION_DEG = (18.0, 50.0)
PAPER_HFOV_DEG = (70.0, 110.0)
#: ... with every corner at least this share of the image size inside the image.
PAPER_MARGIN = 0.03
#: ... and facing the camera in this share of the frames besides the uniform headings (3 of
#: the 4 UGVKP frames in tests/data/real_ugv are seen from within 30 deg of the UGV's front)
PAPER_FRONT_SHARE = 0.5
#: A front view: the camera within this many degrees of straight ahead of the UGV.
FRONT_VIEW_DEG = 45.0
#: ... without the occluded samples' blocking object and the photographic backdrops (the
#: UGVKP frames show neither).


class DomainError(ValueError):
    """A domain filter that names an unknown axis or value, or leaves an axis empty."""


@dataclass(frozen=True)
class DomainFilter:
    """Values each axis may take: ``only`` keeps just those listed, ``hold_out`` removes those
    listed (``{axis: (value, ...)}``)."""

    only: dict[str, tuple[str, ...]] = field(default_factory=dict)
    hold_out: dict[str, tuple[str, ...]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for which, d in (("only", self.only), ("hold-out", self.hold_out)):
            for axis, values in d.items():
                if axis not in WEIGHTS:
                    raise DomainError(f"--{which}: unknown domain axis {axis!r} "
                                      f"(known: {', '.join(AXES)})")
                bad = [v for v in values if v not in WEIGHTS[axis]]
                if bad:
                    raise DomainError(f"--{which}: unknown {axis} {bad} "
                                      f"(known: {', '.join(WEIGHTS[axis])})")
        for axis in AXES:
            if not self.allowed(axis):
                raise DomainError(f"the domain filter leaves no {axis} to draw")

    def allowed(self, axis: str) -> tuple[str, ...]:
        """The values ``axis`` may take, in :data:`WEIGHTS` order."""
        keep = self.only.get(axis)
        drop = set(self.hold_out.get(axis, ()))
        return tuple(v for v in WEIGHTS[axis] if (keep is None or v in keep) and v not in drop)

    def manifest(self) -> dict:
        return {"only": {k: list(v) for k, v in sorted(self.only.items())},
                "hold_out": {k: list(v) for k, v in sorted(self.hold_out.items())}}


def parse_domain_list(text: str, option: str) -> dict[str, tuple[str, ...]]:
    """``"appearance:bright,ground:mud"`` -> {"appearance": ("bright",), "ground": ("mud",)}."""
    out: dict[str, list[str]] = {}
    for item in text.split(","):
        item = item.strip()
        if not item:
            continue
        axis, sep, value = item.partition(":")
        if not sep or not axis or not value:
            raise DomainError(f"{option} item {item!r}: expected AXIS:VALUE, e.g. "
                              "appearance:bright")
        out.setdefault(axis.strip(), []).append(value.strip())
    return {k: tuple(v) for k, v in out.items()}


def _choose(rng: np.random.Generator, axis: str, filt: DomainFilter,
            weights: dict[str, float] | None = None) -> str:
    values = filt.allowed(axis)
    table = weights or WEIGHTS[axis]
    w = np.array([table[v] for v in values], float)
    if not w.sum() > 0:
        w = np.array([WEIGHTS[axis][v] for v in values], float)
    return str(values[int(rng.choice(len(values), p=w / w.sum()))])


@dataclass(frozen=True)
class Domain:
    """The domain of one frame: the three axis values and, for a free mount, its camera."""

    appearance: str
    ground: str
    mount: str
    camera: CameraModel | None = None
    T_world_cam: np.ndarray | None = None
    #: how a free mount places the UGVs (:func:`place_in_view`): corners needed in view,
    #: distance range (m), margin (share of the image size)
    need: int = 3
    distance_m: tuple[float, float] = DISTANCE_M
    margin: float = 0.0
    elevation_deg: tuple[float, float] | None = None
    #: share of the placements that face the camera (:func:`place_in_view`)
    front_share: float = 0.0
    #: an object between the camera and the UGV in the occluded samples
    occluders: bool = True
    #: photographs above the horizon in some frames
    backdrops: bool = True

    def record(self) -> dict:
        return {"appearance": self.appearance, "ground": self.ground, "mount": self.mount}


def random_lens(rng: np.random.Generator, family: MountFamily, width: int, height: int
                ) -> CameraModel:
    """A random camera of ``width`` x ``height`` px: focal length from the horizontal field of
    view, principal point within 3 % of the centre, and radial barrel distortion (k1 < 0)
    that stays monotonic over the image."""
    hfov = math.radians(rng.uniform(*family.hfov_deg))
    fx = (width / 2) / math.tan(hfov / 2)
    fy = fx * rng.uniform(0.98, 1.02)
    cx = width / 2 + rng.uniform(-0.03, 0.03) * width
    cy = height / 2 + rng.uniform(-0.03, 0.03) * height
    # Barrel k1 < 0 that shrinks the image corner's radius by ``strength``: with r_d the
    # corner's distorted (image) radius and r_u = r_d / (1 - strength) its undistorted one,
    # r_u (1 + k1 r_u^2) = r_d; monotonic up to r_u while 3 * strength < 1.
    r_d2 = (max(cx, width - cx) / fx) ** 2 + (max(cy, height - cy) / fy) ** 2
    strength = rng.uniform(*family.barrel) if rng.random() < 0.8 else 0.0
    k1 = -strength * (1.0 - strength) ** 2 / r_d2
    K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    return CameraModel(K=K, distortion=np.array([k1, 0.0, 0.0, 0.0, 0.0]), width=width,
                       height=height)


def free_camera_pose(rng: np.random.Generator, family: MountFamily, ground_z: float
                     ) -> np.ndarray:
    """``T_world_cam`` of a free camera: somewhere behind and beside the hanging frame, looking
    roughly along +Y (so the frame shows in some frames), at the family's height, pitch, roll."""
    x = rng.uniform(-3.0, 3.0)
    y = rng.uniform(-5.0, -0.5)
    z = ground_z + rng.uniform(*family.height_m)
    yaw = rng.uniform(-math.radians(70), math.radians(70))
    pitch = math.radians(rng.uniform(*family.pitch_deg))
    roll = math.radians(rng.uniform(-family.roll_deg, family.roll_deg))
    base = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
    R = rot_z(yaw) @ rot_x(-pitch) @ base @ rot_z(roll)
    return make_transform(R, (x, y, z))


def place_in_view(rng: np.random.Generator, scene: Scene, camera: CameraModel,
                  T_world_cam: np.ndarray, need: int = 3, tries: int = 40,
                  distance_m: tuple[float, float] = DISTANCE_M, margin: float = 0.0,
                  elevation_deg: tuple[float, float] | None = None, front_share: float = 0.0
                  ) -> tuple[float, float, float] | None:
    """A UGV pose (x, y, yaw) on the ground whose centre is ``distance_m`` (0.7-9 m) from the
    camera and with at least ``need`` corners in the image, ``margin`` (a share of the image
    size) inside its border and, when ``elevation_deg`` is given, seen from that many degrees
    above the ground (the elevation of its centre from the camera); None when none was found
    in ``tries`` draws. The heading is uniform, except that in ``front_share`` of the draws the
    UGV faces the camera: the camera's azimuth seen from the UGV (0 = straight ahead) within
    +-:data:`FRONT_VIEW_DEG`."""
    T_cam_world = invert_transform(T_world_cam)
    C = T_world_cam[:3, 3]
    for _ in range(tries):
        u = rng.uniform(0.08, 0.92) * camera.width
        v = rng.uniform(0.2, 0.97) * camera.height
        ray = T_world_cam[:3, :3] @ camera.unproject([[u, v]])[0]
        if ray[2] > -1e-3:
            continue
        z_centre = scene.ugv_pose(0.0, 99.0, 0.0)[2, 3]   # on the ground, off the frame
        t = (z_centre - C[2]) / ray[2]
        x, y = C[0] + t * ray[0], C[1] + t * ray[1]
        horizontal = math.hypot(x - C[0], y - C[1])
        if not distance_m[0] <= horizontal <= distance_m[1]:
            continue
        if elevation_deg is not None and not (
                elevation_deg[0] <= math.degrees(math.atan2(C[2] - z_centre, horizontal))
                <= elevation_deg[1]):
            continue
        yaw = rng.uniform(-math.pi, math.pi)
        if front_share > 0 and rng.random() < front_share:
            # the camera's azimuth in F^R is its world bearing from the UGV (clockwise from
            # +Y) plus the heading: choose the heading that puts it at the drawn azimuth
            azimuth = math.radians(rng.uniform(-FRONT_VIEW_DEG, FRONT_VIEW_DEG))
            yaw = azimuth - math.atan2(C[0] - x, C[1] - y)
        T = scene.ugv_pose(x, y, yaw)
        px, front = camera.project(transform_points(T_cam_world @ T, scene.corners_ugv))
        inside = front & camera.in_image(px)
        if margin > 0:
            mx, my = margin * camera.width, margin * camera.height
            inside &= ((px[:, 0] >= mx) & (px[:, 0] <= camera.width - mx)
                       & (px[:, 1] >= my) & (px[:, 1] <= camera.height - my))
        if int(np.count_nonzero(inside)) >= need:
            return float(x), float(y), float(yaw)
    return None


def sample_domain(rng: np.random.Generator, scene: Scene, filt: DomainFilter) -> Domain:
    """The domain of one frame (axis values; for a free mount also its camera and pose)."""
    appearance = _choose(rng, "appearance", filt)
    ground = _choose(rng, "ground", filt)
    paper = appearance == "paper"
    mount = _choose(rng, "mount", filt, PAPER_MOUNT_WEIGHTS if paper else None)
    family = MOUNT_FAMILIES[mount]
    if family is None:
        return Domain(appearance, ground, mount, occluders=not paper, backdrops=not paper)
    place = {}
    if paper:
        family = dataclasses.replace(family, hfov_deg=PAPER_HFOV_DEG)
        place = {"need": 4, "distance_m": PAPER_DISTANCE_M, "margin": PAPER_MARGIN,
                 "elevation_deg": PAPER_ELEVATION_DEG, "front_share": PAPER_FRONT_SHARE,
                 "occluders": False, "backdrops": False}
    cam = random_lens(rng, family, scene.camera.width, scene.camera.height)
    Twc = free_camera_pose(rng, family, ground_z(scene.ugv, scene.frame))
    return Domain(appearance, ground, mount, camera=cam, T_world_cam=Twc, **place)


def liveries_for(rng: np.random.Generator, appearance: str, n: int) -> tuple[int, ...]:
    """``n`` livery indices of the appearance family (classic: its 24 painted liveries)."""
    span = 24 if appearance == "classic" else 1000
    return tuple(livery_index(appearance, int(k)) for k in rng.integers(0, span, max(n, 1)))


__all__ = ["APPEARANCE_FAMILIES", "AXES", "Domain", "DomainError", "DomainFilter",
           "MOUNT_FAMILIES", "MountFamily", "PROTOCOL_HOLD_OUT", "free_camera_pose",
           "liveries_for", "parse_domain_list", "place_in_view", "random_lens", "sample_domain"]
