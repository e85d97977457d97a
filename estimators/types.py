"""What the trackers hand out: the estimate, running statistics, and per-update outcomes."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


class NotInitialisedError(RuntimeError):
    """The tracker has no state yet: reset() it or feed it a measurement it can start from."""


@dataclass(frozen=True)
class TrackerStats:
    """Running counts since the last reset.

    Attributes:
        updates: measurements applied (corner sets or poses).
        rejected_corners: single corners rejected by the per-corner chi-square gate.
        rejected_measurements: whole measurements rejected by their gate (or with no usable corner).
        late: measurements that arrived out of order and were re-filtered into their place.
        too_old: measurements older than the maximum age (or the smoother's window), dropped.
        consecutive_rejections: whole measurements rejected in a row, up to now.
        restarts: tracks restarted from a measurement that came more than ``max_gap_s`` after
            the last one used (see :mod:`estimators.base`).
        turned_by_motion: tracks turned half a turn round because the UGV moved against its
            track speeds (see :mod:`estimators.base`).
    """

    updates: int = 0
    rejected_corners: int = 0
    rejected_measurements: int = 0
    late: int = 0
    too_old: int = 0
    consecutive_rejections: int = 0
    restarts: int = 0
    turned_by_motion: int = 0


@dataclass(frozen=True)
class Estimate:
    """The UGV's state at time ``t`` (s) in F^W.

    Attributes:
        t: time of the estimate, s.
        x, y: centre, m. yaw: heading about world Z, rad in (-pi, pi] (0: facing +Y).
        v: forward speed, m/s. omega: yaw rate, rad/s.
        cov: 5x5 covariance of (x, y, yaw, v, omega).
        z: the centre's world z from the height rule (0 on the frame, -frame height off it), m.
        slip: (a_v, a_w) slip factors of the crawler model.
        stats: the tracker's counts at this time.
    """

    t: float
    x: float
    y: float
    yaw: float
    v: float
    omega: float
    cov: FloatArray
    z: float
    slip: tuple[float, float]
    stats: TrackerStats

    @property
    def pose_xy_yaw(self) -> FloatArray:
        """(x, y, yaw) as an array."""
        return np.array([self.x, self.y, self.yaw])

    @property
    def state5(self) -> FloatArray:
        """(x, y, yaw, v, omega) as an array."""
        return np.array([self.x, self.y, self.yaw, self.v, self.omega])

    @property
    def position_std(self) -> float:
        """sqrt of the larger eigenvalue of the position covariance, m."""
        return math.sqrt(max(float(np.linalg.eigvalsh(self.cov[:2, :2])[-1]), 0.0))


@dataclass(frozen=True)
class UpdateOutcome:
    """What one update did.

    Attributes:
        accepted: the measurement changed the state.
        reason: "ok", "gated", "no corners", "too old", "initialised", "not initialised",
            "restarted" (a measurement after a gap longer than ``max_gap_s`` started a new track).
        used_corners: corners that entered the update.
        rejected_corners: visible corners rejected by the single-corner gate.
        nis: normalised innovation squared of what was applied (or tested), NaN if none.
        dof: its degrees of freedom.
        late: the measurement was older than the newest one and re-filtered into place.
        corners_used: for corner updates, which of k1..k4 passed the single-corner gate.
        noise_scale: for corner updates, the factor on the given pixel sigma that the gate and
            the update used: 1, or more for a corner set that no ground pose fits to its sigma
            and that passed only at the noise its own fit shows
            (:func:`estimators.measurement.gate_corners`).
        turned_by_motion: after this update the track was turned half a turn round (the UGV
            had moved against its track speeds: :mod:`estimators.base`).
    """

    accepted: bool
    reason: str
    used_corners: int = 0
    rejected_corners: int = 0
    nis: float = math.nan
    dof: int = 0
    late: bool = False
    corners_used: tuple[bool, ...] | None = None
    noise_scale: float = 1.0
    turned_by_motion: bool = False
