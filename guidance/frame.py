"""The hanging frame, the docked and staging poses, the rails and the entry corridor, in F^W.

The frame lies at the world origin: ``length`` along world Y (y in [-length/2, +length/2]) and
``width`` along X, with its rails at ``x = +-width/2``. The UGV approaches from +Y (the camera sits
behind the frame at negative y looking along +Y).

Docked pose: the UGV's centre on the frame's centre, ``(0, 0)``, facing

- ``entry = "reverse"`` (default): yaw = 0, facing +Y; it backs onto the frame from +Y;
- ``entry = "forward"``: yaw = pi, facing -Y; it drives onto the frame nose first from +Y.

The staging pose is ``(0, staging_distance)`` with the docked yaw: aligned with the frame axis.

The entry corridor spans ``y`` from the frame's far end ``-length/2`` to the corridor mouth
``length/2 + corridor_length``. Its half width is the rail half width ``width/2`` over the frame and
widens linearly from the frame's entry edge ``y = length/2`` to ``width/2 + mouth_widening`` at the
mouth. Rule: once the UGV is in the corridor (its centre or a corner inside it), every footprint
corner whose y lies inside the corridor's span must have ``|x| <= half_width(y)``; a corner
outside is a *rail violation* (the footprint lies across a rail). A UGV wholly beside the frame is
not in the corridor and violates nothing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from guidance.kinematics import forward_axis, starboard_axis, wrap_angle

ENTRIES = ("reverse", "forward")


@dataclass(frozen=True)
class FrameGeometry:
    """Frame, UGV footprint and corridor dimensions (m); ``entry`` is "reverse" or "forward"."""

    frame_length: float = 0.90
    frame_width: float = 0.65
    ugv_length: float = 0.72
    ugv_width: float = 0.48
    staging_distance: float = 1.2
    entry: str = "reverse"
    corridor_length: float = 0.30
    mouth_widening: float = 0.15

    def __post_init__(self) -> None:
        for name in ("frame_length", "frame_width", "ugv_length", "ugv_width", "staging_distance",
                     "corridor_length"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"FrameGeometry.{name} must be a finite value > 0 m, got {value}")
        if not (math.isfinite(self.mouth_widening) and self.mouth_widening >= 0):
            raise ValueError(f"FrameGeometry.mouth_widening must be >= 0 m, got "
                             f"{self.mouth_widening}")
        if self.ugv_width >= self.frame_width:
            raise ValueError(f"FrameGeometry.ugv_width ({self.ugv_width}) must be < frame_width "
                             f"({self.frame_width})")
        if self.entry not in ENTRIES:
            raise ValueError(f"FrameGeometry.entry must be one of {ENTRIES}, got {self.entry!r}")
        if self.staging_distance <= self.frame_length / 2:
            raise ValueError(f"FrameGeometry.staging_distance ({self.staging_distance}) must lie "
                             f"beyond the frame's edge ({self.frame_length / 2})")

    # ----------------------------------------------------------------- poses
    @property
    def rail_x(self) -> float:
        """|x| of the rails, m."""
        return self.frame_width / 2

    @property
    def entry_edge_y(self) -> float:
        """y of the frame's entry edge (the UGV climbs on here), m."""
        return self.frame_length / 2

    @property
    def mouth_y(self) -> float:
        """y of the corridor mouth, m."""
        return self.frame_length / 2 + self.corridor_length

    @property
    def dock_yaw(self) -> float:
        """Docked yaw, rad: 0 when reversing in (facing +Y), pi when entering forward."""
        return 0.0 if self.entry == "reverse" else math.pi

    @property
    def entry_direction(self) -> int:
        """Body drive direction of the final straight-in: -1 reversing, +1 forward."""
        return -1 if self.entry == "reverse" else 1

    def dock_pose(self) -> np.ndarray:
        """Docked pose ``(x, y, yaw)``: the frame's centre with the docked yaw."""
        return np.array([0.0, 0.0, self.dock_yaw])

    def staging_pose(self) -> np.ndarray:
        """Staging pose ``(0, staging_distance, dock_yaw)``, aligned with the frame axis."""
        return np.array([0.0, self.staging_distance, self.dock_yaw])

    # ------------------------------------------------------------- footprint
    def corners(self, x: Any, y: Any, yaw: Any) -> tuple[list[Any], list[Any]]:
        """World (x, y) of the 4 footprint corners (k1..k4 order), generic (float/numpy/CasADi).

        Body corners: (-W/2, +L/2), (-W/2, -L/2), (+W/2, -L/2), (+W/2, +L/2).
        """
        fx, fy = forward_axis(yaw)
        sx, sy = starboard_axis(yaw)
        hw, hl = self.ugv_width / 2, self.ugv_length / 2
        xs, ys = [], []
        for bx, by in ((-hw, hl), (-hw, -hl), (hw, -hl), (hw, hl)):
            xs.append(x + bx * sx + by * fx)
            ys.append(y + bx * sy + by * fy)
        return xs, ys

    def corner_array(self, x: float, y: float, yaw: float) -> np.ndarray:
        """Footprint corners as a (4, 2) numpy array, m."""
        xs, ys = self.corners(float(x), float(y), float(yaw))
        return np.column_stack([np.asarray(xs, dtype=float), np.asarray(ys, dtype=float)])

    # -------------------------------------------------------------- corridor
    def half_width(self, y: Any) -> Any:
        """Corridor half width (m) at world ``y`` inside the corridor span (numpy)."""
        y = np.asarray(y, dtype=float)
        rise = np.clip(y - self.entry_edge_y, 0.0, self.corridor_length)
        out = self.rail_x + self.mouth_widening * rise / self.corridor_length
        return float(out) if out.ndim == 0 else out

    def in_corridor_span(self, y: Any) -> Any:
        """Whether world ``y`` lies inside the corridor's span [-length/2, mouth_y]."""
        y = np.asarray(y, dtype=float)
        out = (y >= -self.frame_length / 2) & (y <= self.mouth_y)
        return bool(out) if out.ndim == 0 else out

    def in_corridor(self, x: Any, y: Any) -> Any:
        """Whether world point(s) (x, y) lie inside the corridor (span and half width)."""
        return self.in_corridor_span(y) & (np.abs(np.asarray(x, dtype=float)) <= self.half_width(y))

    def rail_margins(self, x: float, y: float, yaw: float) -> np.ndarray:
        """Per corner: ``half_width(y_c) - |x_c|`` (m), negative = that corner lies across a rail.

        The rule applies once the UGV is *in* the corridor, i.e. its centre or any corner lies
        inside it; a corner outside the corridor's span, and every corner of a UGV wholly beside
        or beyond the corridor, gets +inf.
        """
        c = self.corner_array(x, y, yaw)
        span = self.in_corridor_span(c[:, 1])
        margin = self.half_width(c[:, 1]) - np.abs(c[:, 0])
        engaged = bool(self.in_corridor(x, y)) or bool(np.any(span & (margin >= 0)))
        if not engaged:
            return np.full(4, np.inf)
        return np.where(span, margin, np.inf)

    def rail_violation(self, x: float, y: float, yaw: float, tol: float = 0.0) -> bool:
        """Whether a footprint corner inside the corridor lies more than ``tol`` m across a rail."""
        return bool(np.min(self.rail_margins(x, y, yaw)) < -tol)

    # ---------------------------------------------------------------- docked
    def dock_errors(self, x: float, y: float, yaw: float) -> tuple[float, float, float]:
        """(lateral m, longitudinal m, yaw rad) of a pose relative to the docked pose."""
        return float(x), float(y), float(wrap_angle(yaw - self.dock_yaw))

    def is_docked(self, x: float, y: float, yaw: float, lateral_tol: float = 0.03,
                  longitudinal_tol: float = 0.05, yaw_tol: float = math.radians(2.0)) -> bool:
        """Whether the pose is within the docking tolerances (m, m, rad) of the docked pose."""
        ex, ey, eyaw = self.dock_errors(x, y, yaw)
        return abs(ex) <= lateral_tol and abs(ey) <= longitudinal_tol and abs(eyaw) <= yaw_tol
