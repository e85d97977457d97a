"""What one step of the loop decided: :class:`StepResult` (``recovery.system`` exports it)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from guidance.controller import TrackCommand
from recovery.supervisor import State


@dataclass(frozen=True)
class StepResult:
    """Everything one step decided (times in s, poses in F^W, latencies in ms).

    ``reference_path``: (N, 2) x, y of the controller's plan, or None; ``predicted``: the
    controller's predicted trajectory while the state lets the vehicle move, else None;
    ``roi``: the crop (x0, y0, x1, y1) of the image, pixels, that the detector searched (ROI
    mode around the tracker's prediction), or None when it searched the whole image (or there
    was no image: ``RecoverySystem.step_detection``).
    """

    t: float
    state: State
    detection: Any
    measurement: str
    estimate: Any
    command: TrackCommand
    reference_path: np.ndarray | None
    predicted: np.ndarray | None
    latency_ms: dict[str, float] = field(default_factory=dict)
    roi: tuple[int, int, int, int] | None = None


def step_result(controller: Any, t: float, state: State, detection: Any, measurement: str,
                estimate: Any, command: TrackCommand, latency: dict[str, float],
                roi: tuple[int, int, int, int] | None = None) -> StepResult:
    """The step's result with the controller's reference path and prediction."""
    path = controller.reference_path
    ref = None if path is None else np.column_stack([path.x, path.y])
    predicted = controller.predicted_trajectory() if state.moving else None
    return StepResult(t, state, detection, measurement, estimate, command, ref, predicted,
                      latency, roi)
