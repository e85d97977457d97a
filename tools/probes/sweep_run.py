"""Probe: one run of a rendered-perception sweep, to look at a failure on its own (the 40-run
sweep of ``ugv-recovery sweep --perception rendered --n 40 --seed SEED``, run INDEX, with the
configuration CONFIG: e.g. ``runs/cfg/<name>.toml`` that ``tools/protocol.py sweep`` writes);
prints the run's record (``hil.sweep.run_one``) as one JSON line; with ``--trace`` instead one
line per camera frame (time s, state, true pose and tracked pose: x m, y m, yaw deg; the
measurement, the tracker's slip factors a_v a_w, the track command in m/s) and then the run's
outcome (docked, reason, time_s, detection_rate). Not part of the library::

    python tools/probes/sweep_run.py INDEX SEED [CONFIG] [--trace]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))   # the library, from a checkout

import numpy as np  # noqa: E402

from hil.scenario import FrameLog, ScenarioParams  # noqa: E402
from hil.sweep import SweepSpec, run_one, sample_params  # noqa: E402

KEYS = ("index", "seed", "docked", "reason", "time_s", "detection_rate", "lateral_err_cm",
        "yaw_err_deg", "start", "kind")


def _pose(p: tuple[float, float, float] | None) -> str:
    """(x m, y m, yaw rad) as "x y yaw_deg", or "-"."""
    return "-" if p is None else f"{p[0]:+.2f} {p[1]:+.2f} {math.degrees(p[2]):+4.0f}"


def trace(params: ScenarioParams, config: str | None) -> None:
    """Run the scenario, printing one line per camera frame and then its outcome (see the
    module docstring)."""
    from hil.scenario import Scenario
    from hil.sweep import _worker_config

    def on_frame(frame: FrameLog, image: np.ndarray | None, step: Any) -> None:
        est = step.estimate
        slip = "-" if est is None else f"{est.slip[0]:+.2f} {est.slip[1]:+.2f}"
        print(f"{frame.t:6.2f} {frame.state:9s} true {_pose(frame.true_pose)}  track "
              f"{_pose(frame.estimate)}  {frame.measurement:16s} slip {slip}  cmd "
              f"{frame.command[0]:+.2f} {frame.command[1]:+.2f}")

    result = Scenario(_worker_config(config), params, on_frame=on_frame).run()
    print(json.dumps({"docked": result.docked, "reason": result.reason,
                      "time_s": round(result.time_s, 2),
                      "detection_rate": round(result.detection_rate, 3)}))


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("index", type=int)
    p.add_argument("seed", type=int)
    p.add_argument("config", nargs="?", default=None)
    p.add_argument("--trace", action="store_true",
                   help="one line per camera frame, then the outcome (instead of the record)")
    args = p.parse_args(argv)
    spec = SweepSpec(n=40, seed=args.seed, perception="rendered")
    if not 0 <= args.index < spec.n:
        raise SystemExit(f"INDEX must be 0..{spec.n - 1}, got {args.index}")
    params = sample_params(spec, args.index)
    if args.trace:
        trace(params, args.config)
        return
    record = run_one(args.index, params, args.config)
    print(json.dumps({k: record[k] for k in KEYS if k in record}))


if __name__ == "__main__":
    main()
