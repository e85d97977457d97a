"""``ugv-recovery bench pipeline``: per-stage and end-to-end latency of ``RecoverySystem.step``.

Runs closed-loop scenarios with rendered camera frames and the shipped ONNX detector (the demo's
loop, calibrated from the configured mount so that tracking and ROI mode can start at once; the
renderer itself is not timed) and reports the median and p95 of ``step`` and the
median of each stage: ``detect`` (with ``detect_preprocess``, ``detect_network``,
``detect_assembly``), ``tracker`` and ``control`` (supervisor + MPC), in milliseconds.
"""

from __future__ import annotations

import argparse

import numpy as np


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--seeds", type=int, nargs="+", default=[0],
                        help="scenario seeds (default: 0)")
    parser.add_argument("--max-time", type=float, default=20.0,
                        help="simulated seconds per run after calibration (default 20)")
    parser.add_argument("--tracker", choices=("ekf", "smoother"), default="ekf")
    parser.add_argument("--threads", type=int, default=2, help="onnxruntime threads (default 2)")
    parser.add_argument("--config", default=None)


def run(args: argparse.Namespace) -> dict:
    from hil.scenario import Scenario, ScenarioParams
    from recovery.config import load_config
    from recovery.keypoints.detector import KeypointDetector

    config = load_config(args.config)
    detector = KeypointDetector.from_config(config.detector, threads=args.threads)
    stages: dict[str, list[float]] = {}
    for seed in args.seeds:
        params = ScenarioParams(seed=seed, tracker=args.tracker, max_time_s=args.max_time,
                                calibration="mount", mount_error=False)
        result = Scenario(config, params, detector=detector).run()
        for frame in result.frames:
            for key, value in frame.latency_ms.items():
                stages.setdefault(key, []).append(value)
    if not stages.get("step"):
        raise RuntimeError("no step was timed: the scenarios ran no frame")
    step = np.asarray(stages["step"])
    figures = {"step_ms_median": round(float(np.median(step)), 2),
               "step_ms_p95": round(float(np.percentile(step, 95)), 2), "frames": len(step)}
    for key, values in sorted(stages.items()):
        if key != "step":
            figures[f"{key}_ms_median"] = round(float(np.median(values)), 3)
    print(f"{'stage':22s} {'median ms':>10s}")
    for key, value in figures.items():
        if key.endswith("_ms_median"):
            print(f"{key[:-10]:22s} {value:10.2f}")
    print(f"step p95 {figures['step_ms_p95']:.2f} ms over {figures['frames']} frames")
    return figures
