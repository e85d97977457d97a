"""Angles: the one wrap of the estimators and of the recovery system (guidance keeps its own, so
that it imports neither)."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray


def wrap_angle(angle: float | ArrayLike) -> float | NDArray[np.float64]:
    """Wrap angles (rad) to (-pi, pi]: a float for a scalar, an array for an array.

    The scalar path avoids numpy (the trackers' factors call it per corner and iteration).
    """
    if isinstance(angle, (float, int)):
        return -((-float(angle) + math.pi) % (2.0 * math.pi)) + math.pi
    a = np.asarray(angle, dtype=float)
    wrapped = -np.remainder(-a + np.pi, 2 * np.pi) + np.pi
    return float(wrapped) if wrapped.ndim == 0 else wrapped
