"""``ugv-recovery replay REC.mcap [--tracker ekf|smoother] [--redetect [--model M]] [--json]``:
re-run trackers (and the detector) offline.

Feeds the recorded detections and measured track speeds of a run (``demo --out DIR`` writes
DIR/run.mcap) through the tracker(s) with the calibration the live system used, and reports
position and yaw RMSE against the recorded ground truth, NEES of the pose and NIS of the corner
updates (1 per degree of freedom when consistent, with 95 % chi-square intervals), outlier counts
(gated measurements, rejected corners) and the largest difference from the live estimates (0.0:
replay reproduces the live run). ``--set noise.corner_sigma_px=1.5`` replays with other values.
Exit status 2 on a bad recording (any malformed record, a CRC mismatch, a missing or wrong field:
the message names the record's byte offset) or argument. A recording whose writer was killed (no
footer) replays up to its last complete chunk, with a note on stderr.

``--redetect`` re-runs the detector (the configured model, or ``--model`` a shipped one: star-dr,
star-dr-wide, star, full, star-authors; or a PATH) on the recorded camera images (/camera/image,
foxglove.CompressedImage; a rendered run), in the region the live system searched, and feeds the
trackers from those detections instead of the recorded ones; it prints how many frames were
re-detected and how far the new corners lie from the recorded ones (median, 95th percentile, max
px). Reads recording versions 1 and 2; a newer version is refused naming it.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from recovery.keypoints.model import SHIPPED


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
    p.add_argument("--redetect", action="store_true",
                   help="re-run the detector on the recorded camera images and track from its "
                        "detections")
    p.add_argument("--model", default=None,
                   help="with --redetect: detector model (a shipped one: "
                        f"{', '.join(SHIPPED)}; or an ONNX path; default: the configured one)")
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
    from recovery.config import ConfigError, load_config
    from recovery.offline.replay import (
        RecordingError,
        camera_mismatch,
        load_recording,
        make_detector,
        override_config,
        replay,
    )

    if args.model is not None and not args.redetect:
        print("ugv-recovery replay: --model needs --redetect", file=sys.stderr)
        return 2
    detector, model = None, None
    try:
        config = load_config(args.config)
        overrides = parse_overrides(args.overrides)
        override_config(config, overrides)
        recording = load_recording(args.recording, images=args.redetect)
        if args.redetect:
            if recording.images == 0:
                raise RecordingError(f"{args.recording}: no /camera/image frames (a "
                                     f"synthetic-perception run?): nothing to re-detect")
            detector, model = make_detector(config, args.model)
    except (ConfigError, RecordingError, ValueError, FileNotFoundError) as exc:
        print(f"ugv-recovery replay: {exc}", file=sys.stderr)
        return 2
    why = camera_mismatch(recording, config)
    if why is not None:
        print(f"ugv-recovery replay: note: the recorded camera is not the configured one: {why}",
              file=sys.stderr)
    kinds = ("ekf", "smoother") if args.tracker == "both" else (args.tracker,)
    results, redetected = {}, {}
    for kind in kinds:
        try:
            r = replay(recording, config, kind, overrides, redetect=detector, model=model)
        except RecordingError as exc:
            print(f"ugv-recovery replay: {exc}", file=sys.stderr)
            return 2
        results[kind] = r.metrics().as_dict()
        if r.redetect is not None:
            redetected[kind] = r.redetect.as_dict()
    cal = "recorded" if recording.calibration is not None else "recomputed"
    if recording.truncated_at is not None:
        print(f"ugv-recovery replay: {args.recording} has no footer (the writer did not "
              f"finish): replaying up to byte {recording.truncated_at}, {recording.lost_bytes} "
              f"bytes after it are not read", file=sys.stderr)
    print(f"{args.recording}: {len(recording.frames)} frames, calibration {cal}, recording "
          f"version {recording.version}")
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
    for kind, d in redetected.items():
        def px(v):
            return "-" if v is None else f"{v:.3f}"
        print(f"re-detected ({kind}, model {d['model']}): {d['frames']} frames; vs the recorded "
              f"detections over {d['compared']} frames, {d['corners']} corners: median "
              f"{px(d['median_px'])} px, p95 {px(d['p95_px'])} px, max {px(d['max_px'])} px; "
              f"UGV only in the recorded {d['only_recorded']}, only in the new {d['only_new']}")
    if args.json:
        sys.stdout.flush()
        print(json.dumps({"recording": str(args.recording), "frames": len(recording.frames),
                          "calibration": cal, "overrides": overrides, "trackers": results,
                          "truncated_at": recording.truncated_at, "version": recording.version,
                          **({"redetect": redetected} if args.redetect else {})},
                         sort_keys=True))
    return 0
