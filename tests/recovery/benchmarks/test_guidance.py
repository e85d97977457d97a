"""The ``bench guidance`` target (recovery.benchmarks.guidance): a small smoke run; the figures
at the issue's size run under ``-m slow``."""

from __future__ import annotations

import argparse
import json
import math

import pytest

from recovery.benchmarks import guidance as bench


def _args(**over) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    parser.add_argument("--json", action="store_true")
    bench.add_arguments(parser)
    args = parser.parse_args([])
    for k, v in over.items():
        setattr(args, k, v)
    return args


def test_bench_smoke(capsys) -> None:
    figures = bench.run(_args(n=2, horizon=15, deadline_ms=0))  # no wall-clock deadline
    json.dumps(figures)
    for name in ("mpc", "baseline"):
        for key in ("success_rate", "solve_ms_median", "solve_ms_p99", "time_to_dock_s_median",
                    "rail_violations"):
            assert key in figures[name]
    assert figures["mpc"]["solves"] > 10
    assert "success_rate" in capsys.readouterr().out


def test_starts_are_seeded_and_outside_corridor() -> None:
    from guidance.frame import FrameGeometry

    frame = FrameGeometry()
    a, b = bench.start_poses(30, 7, frame), bench.start_poses(30, 7, frame)
    assert a == b
    for x, y, yaw in a:
        r = math.hypot(x, y)
        assert 1.0 <= r <= 8.0 and abs(x) <= 4.0
        assert not frame.rail_violation(x, y, yaw)


@pytest.mark.slow
def test_bench_targets() -> None:
    figures = bench.run(_args(n=60))
    mpc, base = figures["mpc"], figures["baseline"]
    assert mpc["success_rate"] >= 0.98
    assert mpc["success_rate"] >= base["success_rate"]
    assert mpc["rail_violations"] <= base["rail_violations"]
    assert mpc["rail_violations"] == 0
