"""Reference paths onto the frame: current pose -> staging pose -> straight onto the frame.

A :class:`ReferencePath` is a time-parameterised sequence of world poses ``(x, y, yaw)`` (yaw
unwrapped, continuous) with the body forward speed ``v`` (m/s, negative reversing) and the yaw rate
``omega`` (rad/s) the vehicle must have to follow it; it is what the MPC tracks and what plots show.

:func:`plan_path` chooses among a few candidate manoeuvres (conventions in
:mod:`guidance.kinematics`):

1. optionally turn in place at the start so the drive direction points at the staging pose;
2. a cubic Hermite curve, driven forward or in reverse, that arrives at the staging pose moving
   along the frame axis (towards the frame, or from the frame's side with a cusp);
3. a turn in place at the staging pose when the arrival heading is not the docked heading (e.g. a
   forward approach followed by a reversing entry);
4. the straight line from the staging pose onto the docked pose.

The candidate with the smallest cost (track travel: path length, reversing penalty, turn-in-place
track travel, cusps) whose footprint never crosses a rail inside the corridor wins. A pose already
near the frame axis and aligned gets the straight line onto the frame directly.

Speeds along the path: a generalised arc length ``sigma`` counts track travel (``|ds| + B/2
|dyaw|``), so one speed cap bounds the outer track's speed on curves and turns in place alike; the
profile accelerates and brakes at ``accel`` and stops at cusps, turns and the end.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from guidance.frame import FrameGeometry
from guidance.kinematics import forward_axis, wrap_angle

# Planner geometry (F^W: the frame axis is world Y, staging at y = staging_y). Units in the names'
# comments; the shaping and speed parameters a user tunes are in PathParams.
#: An aligned pose within this distance (m) of the docked pose holds there (nothing to drive).
DOCK_HOLD_RADIUS = 0.02
#: The straight-in shortcut applies from this far (m) inside the frame's entry edge ...
SHORTCUT_INSIDE_EDGE = 0.3
#: ... up to this far (m) beyond the staging pose (along +Y).
SHORTCUT_BEYOND_STAGING = 0.05
#: A pose less than this (m) beyond the staging pose and more than VIA_LATERAL (m) off the frame
#: axis (beside or below staging) first drives straight away from the frame ...
VIA_BELOW_STAGING = 0.5
VIA_LATERAL = 0.3
#: ... to this far (m) beyond the staging pose.
VIA_BEYOND_STAGING = 0.6
#: Arriving at staging from the frame's side (+Y motion) is tried only from more than this (m)
#: below the staging pose.
ARRIVE_FROM_BELOW = 0.05
#: A start within this distance (m) of the staging point is at it: no approach curve.
AT_STAGING_RADIUS = 0.03
#: Pieces shorter than this (m, or rad for turns in place) are left out.
MIN_PIECE = 1e-3
#: Cost (m of track travel) added per footprint sample across a rail: a candidate that crosses
#: a rail loses to any that does not.
RAIL_CROSSING_COST = 100.0
#: Footprint samples per piece in the rail test (plus its last point).
RAIL_SAMPLES_PER_PIECE = 40
#: Duration (s) of a hold path (a pose held in place).
HOLD_DURATION_S = 1e-3
#: Hermite curves are sampled at chord / ds times this (the curve is longer than its chord) ...
HERMITE_OVERSAMPLING = 2.0
#: ... and at least this many points.
HERMITE_MIN_POINTS = 8


@dataclass(frozen=True)
class PathParams:
    """Path shaping and speed profile.

    cruise_speed: track-travel speed cap on the approach, m/s. final_speed: cap on the straight-in,
    m/s. accel: along-path acceleration/braking, m/s^2. turn_rate: turn-in-place yaw rate, rad/s.
    gauge: effective track gauge for track-travel accounting, m. ds: sampling step, m. dyaw:
    turn-in-place sampling step, rad. tangent_scales: Hermite tangent lengths over the chord to
    try. align_tol: largest angle (rad) between the drive direction and the chord to skip the
    initial turn. reverse_penalty: extra cost per metre reversed on the approach. cusp_penalty:
    cost of a cusp, m. shortcut_lateral / shortcut_yaw: a pose this close to the frame axis (m,
    rad) and in front of the staging pose takes the straight line in. replan_distance /
    replan_yaw: distance (m) or heading error (rad) from the path that triggers a re-plan.
    """

    cruise_speed: float = 0.5
    final_speed: float = 0.3
    accel: float = 0.3
    turn_rate: float = 1.0
    gauge: float = 0.40
    ds: float = 0.02
    dyaw: float = 0.04
    tangent_scales: tuple[float, ...] = (1.0, 0.6, 1.6)
    align_tol: float = math.radians(45.0)
    reverse_penalty: float = 0.5
    cusp_penalty: float = 0.5
    shortcut_lateral: float = 0.08
    shortcut_yaw: float = math.radians(10.0)
    replan_distance: float = 0.25
    replan_yaw: float = math.radians(35.0)

    def __post_init__(self) -> None:
        for name in ("cruise_speed", "final_speed", "accel", "turn_rate", "gauge", "ds", "dyaw",
                     "align_tol", "replan_distance", "replan_yaw"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"PathParams.{name} must be a finite value > 0, got {value}")
        if not self.tangent_scales or min(self.tangent_scales) <= 0:
            raise ValueError(f"PathParams.tangent_scales must be non-empty and > 0, "
                             f"got {self.tangent_scales}")


@dataclass(frozen=True)
class ReferencePath:
    """Time-parameterised reference, arrays of equal length K (t s, x m, y m, yaw rad, v m/s,
    omega rad/s, direction: +1 forward, -1 reverse, 0 turning in place).

    ``v``/``omega`` of point i hold over [t_i, t_{i+1}); the last point has zero speed.
    ``staging_index``: the index of the staging pose (-1 when the path skips it). ``piece``: per
    point, the index of the manoeuvre piece it belongs to (turn, drive leg, ...); a point shared by
    two pieces (the end of one, the start of the next) belongs to the earlier one. ``at_dock``:
    the path holds the docked pose (planned from there): there is nothing to drive or retry.
    ``label`` names the manoeuvre for logs and plots only.
    """

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    yaw: np.ndarray
    v: np.ndarray
    omega: np.ndarray
    direction: np.ndarray
    staging_index: int = -1
    label: str = ""
    piece: np.ndarray | None = None
    at_dock: bool = False
    _cache: dict = field(default_factory=dict, repr=False, compare=False)

    @property
    def duration(self) -> float:
        """Time to the end of the path, s."""
        return float(self.t[-1])

    @property
    def length(self) -> float:
        """Driven length (turns in place count zero), m."""
        return float(np.sum(np.hypot(np.diff(self.x), np.diff(self.y))))

    def direction_at(self, t: float) -> int:
        """Drive direction (+1, -1, 0 turning in place) of the segment in force at progress
        ``t`` (s); the last point's (0) from the end on."""
        i = int(np.searchsorted(self.t, t, side="right") - 1)
        return int(self.direction[min(i, len(self.t) - 1)])

    def as_array(self) -> np.ndarray:
        """(K, 6) array: t, x, y, yaw, v, omega (for plots and logs)."""
        return np.column_stack([self.t, self.x, self.y, self.yaw, self.v, self.omega])

    def sample(self, times: np.ndarray) -> np.ndarray:
        """Reference at the given times (s, clamped to the path): (len(times), 5) array of
        x, y, yaw, v, omega (pose linearly interpolated, speeds of the segment)."""
        times = np.clip(np.asarray(times, dtype=float), 0.0, self.t[-1])
        x = np.interp(times, self.t, self.x)
        y = np.interp(times, self.t, self.y)
        yaw = np.interp(times, self.t, self.yaw)
        idx = np.clip(np.searchsorted(self.t, times, side="right") - 1, 0, len(self.t) - 1)
        at_end = times >= self.t[-1]
        v = np.where(at_end, 0.0, self.v[idx])
        omega = np.where(at_end, 0.0, self.omega[idx])
        return np.column_stack([x, y, yaw, v, omega])

    def project(self, x: float, y: float, yaw: float, t_hint: float, back: float = 0.5,
                ahead: float = 2.5, yaw_weight: float = 0.3) -> tuple[float, float, float]:
        """Progress time (s) of the path point nearest to the pose, searched in
        [t_hint - back, t_hint + ahead]; returns (t, distance m, heading error rad).

        Distance metric: squared position distance plus ``(yaw_weight * yaw error)^2``, so turns in
        place (one position, many headings) project by heading.
        """
        lo = np.searchsorted(self.t, t_hint - back, side="left")
        hi = np.searchsorted(self.t, t_hint + ahead, side="right")
        lo = int(min(lo, len(self.t) - 1))
        hi = int(max(hi, lo + 1))
        dx = self.x[lo:hi] - x
        dy = self.y[lo:hi] - y
        dyaw = wrap_angle(self.yaw[lo:hi] - yaw)
        cost = dx * dx + dy * dy + (yaw_weight * dyaw) ** 2
        i = int(np.argmin(cost))
        return float(self.t[lo + i]), float(math.hypot(dx[i], dy[i])), float(abs(dyaw[i]))


# ------------------------------------------------------------------ pieces
@dataclass
class _Piece:
    x: np.ndarray
    y: np.ndarray
    yaw: np.ndarray
    direction: int  # +1 forward, -1 reverse, 0 turn in place
    cap: float      # track-travel speed cap, m/s


def _yaw_for_motion(tx: np.ndarray, ty: np.ndarray, direction: int) -> np.ndarray:
    """Heading whose drive direction ``direction * forward(yaw)`` is along (tx, ty)."""
    # forward(yaw) = (-sin yaw, cos yaw) = (tx, ty) * direction  ->  yaw = atan2(-tx, ty) * ...
    return np.arctan2(-direction * tx, direction * ty)


def _turn(x: float, y: float, yaw0: float, yaw1: float, params: PathParams) -> _Piece | None:
    delta = wrap_angle(yaw1 - yaw0)
    if abs(delta) < MIN_PIECE:
        return None
    n = max(2, int(math.ceil(abs(delta) / params.dyaw)) + 1)
    yaws = yaw0 + np.linspace(0.0, delta, n)
    return _Piece(np.full(n, x), np.full(n, y), yaws, 0, params.turn_rate * params.gauge / 2)


def _line(p0: np.ndarray, p1: np.ndarray, direction: int, cap: float,
          params: PathParams) -> _Piece | None:
    d = np.asarray(p1, float) - np.asarray(p0, float)
    length = float(np.hypot(d[0], d[1]))
    if length < MIN_PIECE:
        return None
    n = max(2, int(math.ceil(length / params.ds)) + 1)
    s = np.linspace(0.0, 1.0, n)
    yaw = float(_yaw_for_motion(np.array(d[0]), np.array(d[1]), direction))
    return _Piece(p0[0] + s * d[0], p0[1] + s * d[1], np.full(n, yaw), direction, cap)


def _hermite(p0: np.ndarray, t0: np.ndarray, p1: np.ndarray, t1: np.ndarray, direction: int,
             cap: float, params: PathParams, scale: float = 1.0) -> _Piece | None:
    """Cubic Hermite from p0 (unit motion tangent t0) to p1 (unit motion tangent t1)."""
    chord = float(np.hypot(*(p1 - p0)))
    if chord < MIN_PIECE:
        return None
    m0 = t0 * chord * scale
    m1 = t1 * chord * scale
    n = max(HERMITE_MIN_POINTS, int(math.ceil(HERMITE_OVERSAMPLING * chord / params.ds)) + 1)
    s = np.linspace(0.0, 1.0, n)[:, None]
    h00, h10 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s
    h01, h11 = -2 * s**3 + 3 * s**2, s**3 - s**2
    pts = h00 * p0 + h10 * m0 + h01 * p1 + h11 * m1
    d00, d10 = 6 * s**2 - 6 * s, 3 * s**2 - 4 * s + 1
    d01, d11 = -6 * s**2 + 6 * s, 3 * s**2 - 2 * s
    tan = d00 * p0 + d10 * m0 + d01 * p1 + d11 * m1
    yaw = _yaw_for_motion(tan[:, 0], tan[:, 1], direction)
    return _Piece(pts[:, 0], pts[:, 1], yaw, direction, cap)


def _assemble(pieces: list[_Piece], params: PathParams, start_speed: float, staging_piece: int,
              label: str) -> ReferencePath:
    """Concatenate pieces (shared junction points once), unwrap yaw, time-parameterise."""
    xs: list[np.ndarray] = []
    ys: list[np.ndarray] = []
    yaws: list[np.ndarray] = []
    seg_dir: list[np.ndarray] = []
    seg_cap: list[np.ndarray] = []
    piece_ids: list[np.ndarray] = []
    stops: list[int] = []
    staging_index = -1
    count = 0
    prev_key = None
    for k, pc in enumerate(pieces):
        first = 0 if not xs else 1
        if xs:
            key = (pc.direction,)
            if key != prev_key:
                stops.append(count - 1)
        xs.append(pc.x[first:])
        ys.append(pc.y[first:])
        yaws.append(pc.yaw[first:])
        nseg = len(pc.x) - 1
        seg_dir.append(np.full(nseg, pc.direction))
        seg_cap.append(np.full(nseg, pc.cap))
        piece_ids.append(np.full(len(pc.x) - first, k))
        count += len(pc.x) - first
        prev_key = (pc.direction,)
        if k == staging_piece - 1:
            staging_index = count - 1
    if staging_piece == 0:
        staging_index = 0
    x = np.concatenate(xs)
    y = np.concatenate(ys)
    yaw = np.unwrap(np.concatenate(yaws))
    direction = np.concatenate(seg_dir).astype(int)
    cap = np.concatenate(seg_cap)
    if len(x) < 2:
        return _hold_path(x[0], y[0], yaw[0], label)
    ds = np.hypot(np.diff(x), np.diff(y))
    dyaw = np.diff(yaw)
    dsigma = ds + params.gauge / 2 * np.abs(dyaw)
    keep = dsigma > 1e-9
    # point caps: min of the adjacent segment caps; stops at junctions and at the end
    vcap = np.empty(len(x))
    vcap[0] = min(cap[0], max(start_speed, 0.0))
    vcap[1:-1] = np.minimum(cap[:-1], cap[1:])
    vcap[-1] = 0.0
    for i in stops:
        vcap[i] = 0.0
    vs = vcap.copy()
    for i in range(len(x) - 1):  # forward pass
        vs[i + 1] = min(vs[i + 1], math.sqrt(vs[i] ** 2 + 2 * params.accel * dsigma[i]))
    for i in range(len(x) - 2, -1, -1):  # backward pass
        vs[i] = min(vs[i], math.sqrt(vs[i + 1] ** 2 + 2 * params.accel * dsigma[i]))
    denom = vs[:-1] + vs[1:]
    dt = np.where(keep, 2 * dsigma / np.maximum(denom, 1e-6), 0.0)
    t = np.concatenate([[0.0], np.cumsum(dt)])
    with np.errstate(invalid="ignore", divide="ignore"):
        v = np.where(dt > 0, direction * ds / np.where(dt > 0, dt, 1.0), 0.0)
        omega = np.where(dt > 0, dyaw / np.where(dt > 0, dt, 1.0), 0.0)
    # drop zero-duration duplicates so t is strictly increasing
    sel = np.concatenate([[True], dt > 1e-9])
    v_pt = np.concatenate([v, [0.0]])
    om_pt = np.concatenate([omega, [0.0]])
    dir_pt = np.concatenate([direction, [0]])
    if staging_index >= 0:
        staging_index = int(np.count_nonzero(sel[: staging_index + 1]) - 1)
    piece = np.concatenate(piece_ids)
    return ReferencePath(t[sel], x[sel], y[sel], yaw[sel], v_pt[sel], om_pt[sel], dir_pt[sel],
                         staging_index=staging_index, label=label, piece=piece[sel])


def _hold_path(x: float, y: float, yaw: float, label: str, at_dock: bool = False
               ) -> ReferencePath:
    z = np.zeros(2)
    return ReferencePath(np.array([0.0, HOLD_DURATION_S]), np.full(2, x), np.full(2, y),
                         np.full(2, yaw), z, z.copy(), np.zeros(2, dtype=int), staging_index=-1,
                         label=label, piece=np.zeros(2, dtype=int), at_dock=at_dock)


# ----------------------------------------------------------------- planner
def _violations(pieces: list[_Piece], frame: FrameGeometry, margin: float) -> int:
    count = 0
    for pc in pieces:
        step = max(1, len(pc.x) // RAIL_SAMPLES_PER_PIECE)
        for i in list(range(0, len(pc.x), step)) + [len(pc.x) - 1]:
            if np.min(frame.rail_margins(pc.x[i], pc.y[i], pc.yaw[i])) < margin:
                count += 1
    return count


def _cost(pieces: list[_Piece], params: PathParams) -> float:
    cost = 0.0
    prev_dir = None
    for pc in pieces:
        if pc.direction == 0:
            cost += params.gauge / 2 * abs(pc.yaw[-1] - pc.yaw[0])
            continue
        length = float(np.sum(np.hypot(np.diff(pc.x), np.diff(pc.y))))
        cost += length * (1 + (params.reverse_penalty if pc.direction < 0 else 0.0))
        if prev_dir is not None and prev_dir != pc.direction:
            cost += params.cusp_penalty
        prev_dir = pc.direction
    return cost



def _approach(p: np.ndarray, yaw: float, via: np.ndarray | None, s_pt: np.ndarray, d: int,
              arrive: int, scale: float, params: PathParams
              ) -> tuple[list[_Piece], float, bool] | None:
    """Pieces from pose (p, yaw) to the staging point, driven in direction ``d``, arriving with
    motion ``(0, arrive)``: optional turn in place (when the drive direction is more than
    ``align_tol`` off the first leg), optional straight leg to ``via``, then a Hermite curve."""
    pieces: list[_Piece] = []
    first_target = via if via is not None else s_pt
    chord = first_target - p
    dist = float(np.hypot(*chord))
    if dist < AT_STAGING_RADIUS:
        if d < 0 or arrive > 0 or via is not None or scale != params.tangent_scales[0]:
            return None  # at the staging point already: one candidate suffices
        return pieces, yaw, False
    chord_u = chord / dist
    fx, fy = forward_axis(yaw)
    drive = d * np.array([fx, fy])
    turned = math.acos(float(np.clip(drive @ chord_u, -1, 1))) > params.align_tol or via is not None
    yaw1 = yaw
    if turned:
        yaw1 = float(_yaw_for_motion(np.array(chord_u[0]), np.array(chord_u[1]), d))
        tp = _turn(p[0], p[1], yaw, yaw1, params)
        if tp is not None:
            pieces.append(tp)
    start = p
    if via is not None:
        leg = _line(p, via, d, params.cruise_speed, params)
        if leg is not None:
            pieces.append(leg)
        start = via
    fx, fy = forward_axis(yaw1)
    t0 = d * np.array([fx, fy])
    curve = _hermite(start, t0, s_pt, np.array([0.0, float(arrive)]), d, params.cruise_speed,
                     params, scale)
    if curve is None:
        return None
    pieces.append(curve)
    return pieces, float(curve.yaw[-1]), turned


def plan_path(x: float, y: float, yaw: float, frame: FrameGeometry, params: PathParams,
              start_speed: float = 0.0, rail_margin: float = 0.005) -> ReferencePath:
    """Plan a reference path from the world pose ``(x, y, yaw)`` onto the docked pose.

    ``start_speed``: the vehicle's current track-travel speed (m/s), so a re-plan does not demand
    an instant stop. Raises ``ValueError`` on a non-finite pose.
    """
    if not all(math.isfinite(float(v)) for v in (x, y, yaw)):
        raise ValueError(f"plan_path: pose must be finite, got ({x}, {y}, {yaw})")
    p = np.array([float(x), float(y)])
    yaw = float(yaw)
    stage = frame.staging_pose()
    s_pt = stage[:2]
    dock = frame.dock_pose()
    entry_dir = frame.entry_direction
    straight_in = _line(s_pt, dock[:2], entry_dir, params.final_speed, params)

    candidates: list[tuple[float, list[_Piece], int, str]] = []

    # onto the frame from near its axis: a gentle S-curve that ends with the docked heading
    aligned = abs(wrap_angle(yaw - frame.dock_yaw)) <= params.shortcut_yaw
    if aligned and float(np.hypot(*(p - dock[:2]))) < DOCK_HOLD_RADIUS:
        return _hold_path(dock[0], dock[1], frame.dock_yaw, "docked", at_dock=True)
    if (abs(p[0]) <= params.shortcut_lateral and aligned
            and frame.entry_edge_y - SHORTCUT_INSIDE_EDGE < p[1]
            <= s_pt[1] + SHORTCUT_BEYOND_STAGING):
        axis = np.array([0.0, -1.0])  # motion towards the frame along its axis
        line = _hermite(p, axis, dock[:2], axis, entry_dir, params.final_speed, params)
        if line is None:
            return _hold_path(dock[0], dock[1], frame.dock_yaw, "docked", at_dock=True)
        candidates.append((_cost([line], params), [line], -1, "straight-in"))

    vias: list[np.ndarray | None] = [None]
    if p[1] < s_pt[1] + VIA_BELOW_STAGING and abs(p[0]) > VIA_LATERAL:
        # beside or below the staging pose: first move straight away from the frame (+Y)
        vias.append(np.array([p[0], s_pt[1] + VIA_BEYOND_STAGING]))
    for via in vias:
        for d in (1, -1):
            for arrive in (-1, 1):  # motion along world Y when arriving at staging
                if arrive > 0 and (p[1] >= s_pt[1] - ARRIVE_FROM_BELOW or via is not None):
                    continue  # arriving from the frame's side only makes sense from below
                for scale in params.tangent_scales:
                    built = _approach(p, yaw, via, s_pt, d, arrive, scale, params)
                    if built is None:
                        continue
                    pieces, yaw_arrive, turned = built
                    tp = _turn(s_pt[0], s_pt[1], yaw_arrive, frame.dock_yaw, params)
                    if tp is not None:
                        pieces.append(tp)
                    staging_piece = len(pieces)
                    if straight_in is not None:
                        pieces.append(straight_in)
                    cost = _cost(pieces, params)
                    cost += RAIL_CROSSING_COST * _violations(pieces, frame, rail_margin)
                    label = (f"{'fwd' if d > 0 else 'rev'}{'+turn' if turned else ''}"
                             f"{'+via' if via is not None else ''}"
                             f"->staging({'-Y' if arrive < 0 else '+Y'})")
                    candidates.append((cost, pieces, staging_piece, label))
    if not candidates:
        raise ValueError("plan_path: no candidate manoeuvre (internal error)")
    cost, pieces, staging_piece, label = min(candidates, key=lambda c: c[0])
    return _assemble(pieces, params, start_speed, staging_piece, label)
