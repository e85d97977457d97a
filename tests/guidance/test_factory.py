"""The plain-parameter controller factory (guidance.factory)."""

from __future__ import annotations

import math

import pytest

from guidance.factory import make_controller


def test_make_controller_kinds() -> None:
    for kind in ("mpc", "baseline"):
        ctrl = make_controller(kind, horizon_steps=10, entry="forward", staging_distance=1.5,
                               deadline_s=None)  # no wall-clock deadline in tests
        cmd = ctrl.step(0.0, (1.0, 4.0, 0.0, 0.0, 0.0))
        assert math.isfinite(cmd.v_left) and math.isfinite(cmd.v_right)
        assert ctrl.reference_path is not None
        assert ctrl.reference_path.y[ctrl.reference_path.staging_index] == pytest.approx(1.5)
    with pytest.raises(ValueError, match="kind"):
        make_controller("pid")
    with pytest.raises(ValueError, match="entry"):
        make_controller("baseline", entry="sideways")
