"""``ugv-recovery replay REC.mcap [--tracker ekf|smoother] [--json]``: re-run trackers offline.

Feeds the recorded detections and measured track speeds of a run (``demo --out DIR`` writes
DIR/run.mcap) through the tracker(s) with the calibration the live system used, and reports
position and yaw RMSE against the recorded ground truth, NEES of the pose and NIS of the corner
updates (1 per degree of freedom when consistent, with 95 % chi-square intervals), outlier counts
(gated measurements, rejected corners) and the largest difference from the live estimates (0.0:
replay reproduces the live run). ``--set noise.corner_sigma_px=1.5`` replays with other values.
Exit status 2 on a bad recording (any malformed record, a CRC mismatch, a missing or wrong field:
the message names the record's byte offset) or argument. A recording whose writer was killed (no
footer) replays up to its last complete chunk, with a note on stderr.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def add_parser(sub: argparse._SubParsersAction, name: str,
               help_text: str) -> argparse.ArgumentParser:
    p = sub.add_parser(name, help=help_text, description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("recording", type=Path, help="MCAP recording of a run (e.g. demo_out/run.mcap)")
    p.add_argument("--tracker", choices=("ekf", "smoother", "both"), default="both",
                   help="tracker(s) to re-run (default both)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a noise/tracker value, e.g. noise.accel_sigma=0.3 (repeatable)")
    p.add_argument("--config", type=Path, default=None, help="configuration TOML")
    p.add_argument("--json", action="store_true", help="one JSON object on the last line")
    p.set_defaults(func=run)
    return p


def parse_overrides(items: list[str]) -> dict[str, float]:
    """["noise.accel_sigma=0.3", ...] -> {"noise.accel_sigma": 0.3}; ValueError on bad items."""
    out: dict[str, float] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep:
            raise ValueError(f"--set {item!r}: expected KEY=VALUE")
        try:
            out[key.strip()] = float(value)
        except ValueError:
            raise ValueError(f"--set {item!r}: {value!r} is not a number") from None
    return out


def run(args: argparse.Namespace) -> int:
    from hil.replay import RecordingError, load_recording, override_config, replay
    from recovery.config import ConfigError, load_config

    try:
        config = load_config(args.config)
        overrides = parse_overrides(args.overrides)
        override_config(config, overrides)
        recording = load_recording(args.recording)
    except (ConfigError, RecordingError, ValueError) as exc:
        print(f"ugv-recovery replay: {exc}", file=sys.stderr)
        return 2
    kinds = ("ekf", "smoother") if args.tracker == "both" else (args.tracker,)
    results = {}
    for kind in kinds:
        results[kind] = replay(recording, config, kind, overrides).metrics().as_dict()
    cal = "recorded" if recording.calibration is not None else "recomputed"
    if recording.truncated_at is not None:
        print(f"ugv-recovery replay: {args.recording} has no footer (the writer did not "
              f"finish): replaying up to byte {recording.truncated_at}, {recording.lost_bytes} "
              f"bytes after it are not read", file=sys.stderr)
    print(f"{args.recording}: {len(recording.frames)} frames, calibration {cal}")
    print(f"{'tracker':9s} {'frames':>6s} {'pos cm':>7s} {'yaw deg':>7s} {'NEES':>7s} "
          f"{'NIS/dof':>7s} {'gated':>5s} {'rej.c':>5s} {'no det':>6s} {'vs live':>9s}")
    for kind, m in results.items():
        def f(v, scale=1.0, fmt="7.2f"):
            return f"{'-':>{fmt.split('.')[0]}s}" if v is None else format(v * scale, fmt)
        diff = m["live_max_abs_diff"]
        print(f"{kind:9s} {m['frames']:6d} {f(m['position_rmse_m'], 100)} "
              f"{f(m['yaw_rmse_deg'])} {f(m['nees_mean'])} {f(m['nis_per_dof'])} "
              f"{m['gated']:5d} {m['rejected_corners']:5d} {m['no_detection']:6d} "
              f"{'-' if diff is None else format(diff, '9.2e')}")
    print("NEES of (x, y, yaw): 3 if consistent; NIS per dof: 1 if consistent; 'vs live' is the "
          "largest difference from the recorded estimates")
    if args.json:
        sys.stdout.flush()
        print(json.dumps({"recording": str(args.recording), "frames": len(recording.frames),
                          "calibration": cal, "overrides": overrides, "trackers": results,
                          "truncated_at": recording.truncated_at}, sort_keys=True))
    return 0
