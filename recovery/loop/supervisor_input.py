"""The supervisor's inputs at one control tick, from the estimate, the controller and the camera.

Named thresholds (units in the names):

- the UGV is *at staging* (APPROACH -> ENTER) when its centre is within
  ``STAGING_X_TOL_M`` of the frame's axis (``|x|``, F^W), its heading within
  ``STAGING_YAW_TOL_RAD`` of the docked heading, and it is in the corridor's span along Y;
- an *entry fault* is a footprint corner across a rail while in the corridor during ENTER;
- *docked* is the controller's latched verdict (its tolerances are ``[supervisor]
  docked_lateral_tol`` / ``docked_yaw_tol_deg``, :func:`recovery.components.controller_kwargs`).

The position std the supervisor holds on: during ENTER and DOCKED the estimate's whole, honest
std, calibration included (where centimetres matter and where the calibration's part is small:
it vanishes at the docked pose that defines F^W); elsewhere the tracker's own std, the measure
of a track going stale (the calibration's part is a fixed offset, tens of cm metres away, that
shrinks as the UGV comes in, and no reason to stop out there).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from recovery.supervisor import State, SupervisorInput

#: |x| (m) of the UGV's centre from the frame axis under which it counts as at staging
STAGING_X_TOL_M = 0.10
#: heading error (rad) from the docked heading under which it counts as at staging (10 deg)
STAGING_YAW_TOL_RAD = math.radians(10.0)


@dataclass(frozen=True)
class DockSignals:
    """What the estimate says about docking (see the module docstring); std in m."""

    position_std: float | None = None
    at_staging: bool = False
    docked: bool = False
    entry_fault: bool = False


def dock_signals(estimate: Any, track_std: float | None, state: State, frame: Any,
                 controller_docked: bool) -> DockSignals:
    """The signals for ``estimate`` (F^W, calibration included; None: no track) in ``state``;
    ``track_std``: the tracker's own position std (m); ``frame``: guidance's FrameGeometry."""
    if estimate is None:
        return DockSignals()
    entering = state in (State.ENTER, State.DOCKED)
    position_std = float(estimate.position_std) if entering else track_std
    x, y, yaw = estimate.x, estimate.y, estimate.yaw
    _, _, yaw_err = frame.dock_errors(x, y, yaw)
    at_staging = bool(abs(x) < STAGING_X_TOL_M and abs(yaw_err) < STAGING_YAW_TOL_RAD
                      and frame.in_corridor_span(y))
    entry_fault = bool(state is State.ENTER and frame.in_corridor_span(y)
                       and frame.rail_violation(x, y, yaw))
    return DockSignals(position_std, at_staging, bool(controller_docked), entry_fault)


def supervisor_input(t: float, *, calibrated: bool, detected: bool, recent: int,
                     link_ok: bool, ugv_fault: bool, clock_fault: str | None, guidance_ok: bool,
                     estimate: Any, tracked: Any, state: State, controller: Any
                     ) -> SupervisorInput:
    """The tick's :class:`~recovery.supervisor.SupervisorInput` (t in s), with
    :func:`dock_signals` of ``estimate`` (F^W, calibration included) in ``state``; ``tracked``:
    the tracker's own estimate (its position std), ``controller``: its frame and docked flag;
    ``recent``: camera frames with an accepted detection among the supervisor's
    ``acquire_window`` (the frame intake's count)."""
    track_std = None if tracked is None else float(tracked.position_std)
    signals = dock_signals(estimate, track_std, state, controller.frame, controller.docked)
    return SupervisorInput(
        t=t, calibrated=calibrated, detected=detected, position_std=signals.position_std,
        link_ok=link_ok, ugv_fault=ugv_fault, at_staging=signals.at_staging,
        docked=signals.docked, entry_fault=signals.entry_fault, guidance_ok=guidance_ok,
        recent_detections=recent, clock_fault=clock_fault)


def docked_input(inp: SupervisorInput) -> SupervisorInput:
    """The same tick once the controller reports the UGV docked (a second update)."""
    return dataclasses.replace(inp, calibrated=True, docked=True, at_staging=False,
                               entry_fault=False, guidance_ok=True)
