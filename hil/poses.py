"""Pose sampler following the paper's capture protocol.

A dataset is a list of :class:`FrameSample`: continuous drives from far to near towards the camera
(and some departures), from various directions, forwards and in reverse; random placements with
random yaw over the whole view (about 0.5 to 8 m in front of the frame with the defaults); frames
with the UGV partly out of view; frames flagged for an occluder; two-UGV frames; negatives
with no UGV; and (kind "dock", off by default) the UGV on or just in front of the hanging
frame, lined up with it as in the last metres of a recovery. World frame F^W, metres, radians
(yaw = 0 faces world +Y).

Deterministic: ``sample_frames(n, seed, scene)`` returns the same list for the same arguments.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from recovery.geometry import Scene, transform_points

#: Share of frames per kind (drives fill the rest).
DEFAULT_MIX = {"random": 0.30, "edge": 0.09, "negative": 0.08, "multi": 0.03}
#: Share of UGV frames that get an occluding distractor.
OCCLUDED_SHARE = 0.14
#: Frames per drive: [low, high).
DRIVE_FRAMES = (6, 21)
#: Nearest and farthest UGV centre, metres along world Y in front of the camera mount.
Y_RANGE = (-0.2, 8.8)
#: Kinds a mix may name (drives fill the rest).
MIX_KINDS = ("random", "edge", "negative", "multi", "dock")
#: "dock" frames: centre along world Y (m), lateral and heading spread (m, rad), and the share
#: facing the camera (yaw = pi; the rest back onto the frame, yaw about 0, as the entry does).
DOCK_Y = (-0.1, 1.8)
DOCK_X_SIGMA, DOCK_YAW_SIGMA, DOCK_FACING_SHARE = 0.10, 0.15, 0.2


@dataclass(frozen=True)
class UgvPlacement:
    """A UGV on the ground at (x, y) m, heading ``yaw`` rad, moving at (vx, vy) m/s."""

    x: float
    y: float
    yaw: float
    vx: float = 0.0
    vy: float = 0.0


@dataclass(frozen=True)
class FrameSample:
    """One frame to render: its UGVs (empty = negative), how it was sampled, and the group
    (frames of one drive share a group, so that a split never cuts a drive)."""

    index: int
    kind: str
    group: int
    ugvs: tuple[UgvPlacement, ...]
    occluded: bool = False


def _wrap(a: float) -> float:
    return float(-((-a + math.pi) % (2 * math.pi)) + math.pi)


class ViewChecker:
    """Where a UGV centre at (x, y) projects, to place UGVs in, at the edge of, or out of view."""

    def __init__(self, scene: Scene) -> None:
        self.scene = scene

    def corners_in_view(self, x: float, y: float, yaw: float) -> int:
        """How many of the 4 top corners project inside the image."""
        px, front = self.scene.project_corners(self.scene.ugv_pose(x, y, yaw))
        return int(np.count_nonzero(self.scene.camera.in_image(px) & front))

    def centre_px(self, x: float, y: float) -> np.ndarray | None:
        pc = transform_points(self.scene.T_cam_world, np.array([[x, y, -0.05]]))
        if pc[0, 2] <= 0.1:
            return None
        px, _ = self.scene.camera.project(pc)
        return px[0]


def _random_xy(rng: np.random.Generator, view: ViewChecker, yaw: float, need: int,
               max_in: int = 4, tries: int = 200) -> tuple[float, float] | None:
    """A ground position whose corner count in view is within [need, max_in]."""
    for _ in range(tries):
        # Uniform in distance-ish: denser near the frame, as in recovery footage.
        y = Y_RANGE[0] + (Y_RANGE[1] - Y_RANGE[0]) * rng.random() ** 1.4
        half = 0.55 * (y + 2.0) + 0.5
        x = rng.uniform(-half, half)
        n = view.corners_in_view(x, y, yaw)
        if need <= n <= max_in:
            return float(x), float(y)
    return None


def _dock_placement(rng: np.random.Generator, view: ViewChecker, tries: int = 50
                    ) -> UgvPlacement | None:
    """The UGV on or just in front of the frame, roughly lined up with it, >= 2 corners seen."""
    for _ in range(tries):
        y = DOCK_Y[0] + (DOCK_Y[1] - DOCK_Y[0]) * rng.random() ** 1.5
        x = rng.normal(0.0, DOCK_X_SIGMA)
        yaw = rng.normal(0.0, DOCK_YAW_SIGMA) + (math.pi if rng.random() < DOCK_FACING_SHARE
                                                 else 0.0)
        if view.corners_in_view(x, y, yaw) >= 2:
            return UgvPlacement(float(x), float(y), _wrap(yaw))
    return None


def _drive(rng: np.random.Generator, view: ViewChecker, start_index: int, group: int,
           n_frames: int) -> list[FrameSample]:
    """Frames along one continuous drive (Bezier path) from far to near, or near to far."""
    far_y = rng.uniform(4.5, 8.6)
    far_x = rng.uniform(-0.5, 0.5) * (0.55 * (far_y + 2.0))
    near_y = rng.uniform(-0.1, 1.6)
    near_x = rng.uniform(-0.6, 0.6)
    p0 = np.array([far_x, far_y])
    p3 = np.array([near_x, near_y])
    ctrl = rng.normal(0, 1.2, (2, 2))
    p1 = p0 + (p3 - p0) * 0.33 + ctrl[0]
    p2 = p0 + (p3 - p0) * 0.66 + ctrl[1]
    reverse = rng.random() < 0.4       # backing onto the frame (entry = reverse)
    departing = rng.random() < 0.15    # driving away from the camera
    speed = rng.uniform(0.3, 0.7)
    ts = np.linspace(0, 1, 400)
    pts = ((1 - ts) ** 3)[:, None] * p0 + (3 * (1 - ts) ** 2 * ts)[:, None] * p1 + \
        (3 * (1 - ts) * ts ** 2)[:, None] * p2 + (ts ** 3)[:, None] * p3
    if departing:
        pts = pts[::-1]
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    s = np.concatenate([[0], np.cumsum(seg)])
    picks = np.sort(rng.uniform(0, s[-1], n_frames))
    out = []
    for k, sk in enumerate(picks):
        i = int(np.clip(np.searchsorted(s, sk), 1, len(pts) - 1))
        d = pts[i] - pts[i - 1]
        heading = math.atan2(d[1], d[0])        # direction of travel from +X
        yaw = heading - math.pi / 2             # yaw = 0 faces +Y
        if reverse:
            yaw += math.pi
        yaw = _wrap(yaw + rng.normal(0, 0.05))
        v = speed * d / max(np.linalg.norm(d), 1e-9)
        x, y = float(pts[i][0]), float(pts[i][1])
        kind = "drive"
        occluded = rng.random() < OCCLUDED_SHARE
        out.append(FrameSample(start_index + k, kind, group,
                               (UgvPlacement(x, y, yaw, float(v[0]), float(v[1])),), occluded))
    return out


def check_mix(mix: dict[str, float]) -> dict[str, float]:
    """A copy of ``mix`` (frame kind -> share of frames), or ValueError naming what is wrong:
    kinds from :data:`MIX_KINDS`, shares >= 0 summing to <= 1 (drives fill the rest)."""
    mix = {str(k): float(v) for k, v in mix.items()}
    unknown = sorted(set(mix) - set(MIX_KINDS))
    if unknown:
        raise ValueError(f"unknown frame kinds {unknown} in mix (known: {', '.join(MIX_KINDS)})")
    if min(mix.values(), default=0.0) < 0:
        raise ValueError(f"mix shares must be >= 0, got {mix}")
    if sum(mix.values()) > 1.0 + 1e-9:
        raise ValueError(f"mix shares sum to {sum(mix.values()):.3f} > 1 (drives fill the rest)")
    return mix


def sample_frames(n: int, seed: int, scene: Scene, mix: dict[str, float] | None = None
                  ) -> list[FrameSample]:
    """``n`` frames: drives, random placements, edge (partly out of view), multi, negatives."""
    if n < 0:
        raise ValueError(f"n must be >= 0, got {n}")
    mix = check_mix(DEFAULT_MIX if mix is None else mix)
    rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, 0x9053])
    view = ViewChecker(scene)
    frames: list[FrameSample] = []
    group = 0
    kinds = list(mix) + ["drive"]
    # Shares are of frames: a drive event yields DRIVE_FRAMES frames on average, the rest one.
    drive_len = (DRIVE_FRAMES[0] + DRIVE_FRAMES[1] - 1) / 2
    probs = np.array(list(mix.values()) + [max(0.0, 1.0 - sum(mix.values())) / drive_len])
    probs = probs / probs.sum()
    while len(frames) < n:
        kind = kinds[int(rng.choice(len(kinds), p=probs))]
        i = len(frames)
        if kind == "drive":
            m = int(min(rng.integers(*DRIVE_FRAMES), n - i))
            frames.extend(_drive(rng, view, i, group, m))
        elif kind == "negative":
            frames.append(FrameSample(i, "negative", group, ()))
        elif kind == "dock":
            placement = _dock_placement(rng, view)
            if placement is None:
                continue
            frames.append(FrameSample(i, "dock", group, (placement,),
                                      bool(rng.random() < OCCLUDED_SHARE)))
        elif kind == "edge":
            yaw = float(rng.uniform(-math.pi, math.pi))
            xy = _random_xy(rng, view, yaw, need=1, max_in=3)
            if xy is None:
                continue
            frames.append(FrameSample(i, "edge", group, (UgvPlacement(*xy, yaw),),
                                      bool(rng.random() < OCCLUDED_SHARE)))
        else:
            count = 2 if kind == "multi" else 1
            ugvs: list[UgvPlacement] = []
            for _ in range(count):
                for _ in range(50):
                    yaw = float(rng.uniform(-math.pi, math.pi))
                    xy = _random_xy(rng, view, yaw, need=4)
                    if xy is None:
                        break
                    if all(math.hypot(xy[0] - u.x, xy[1] - u.y) > 1.0 for u in ugvs):
                        ugvs.append(UgvPlacement(*xy, yaw))
                        break
            if len(ugvs) < count:
                continue
            frames.append(FrameSample(i, kind, group, tuple(ugvs),
                                      bool(rng.random() < OCCLUDED_SHARE)))
        group += 1
    return frames[:n]
