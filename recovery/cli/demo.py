"""``ugv-recovery demo``: the full closed loop on the simulated world, nothing mocked.

Rendered camera frames -> shipped ONNX detector -> tracker -> supervisor + guidance ->
CommandLink on a python-can virtual bus -> simulated UGV ECU -> the world. Prints a line per
state change and a final summary; writes to --out: summary.json, topdown.png, camera.mp4 (paper
style overlays), can.log (candump format), run.mcap (images, detections, estimates, commands,
ground truth, decoded CAN, supervisor state, and Foxglove's typed transforms, camera
calibration, image annotations, estimate and reference path: Foxglove opens it; docs/data.md).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path


def add_parser(sub: argparse._SubParsersAction, name: str,
               help_text: str) -> argparse.ArgumentParser:
    p = sub.add_parser(name, help=help_text, description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seed", type=int, default=0, help="start pose, scene, noise (default 0)")
    p.add_argument("--tracker", choices=("ekf", "smoother"), default="ekf")
    p.add_argument("--controller", choices=("mpc", "baseline"), default="mpc")
    p.add_argument("--perception", choices=("rendered", "synthetic"), default="rendered",
                   help="rendered frames + ONNX detector (default), or noisy true corners")
    p.add_argument("--out", type=Path, default=Path("demo_out"), help="output folder")
    p.add_argument("--no-video", action="store_true", help="skip camera.mp4")
    p.add_argument("--config", type=Path, default=None, help="configuration TOML")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    import cv2

    from hil.plots import plot_top_down
    from hil.scenario import Scenario, ScenarioParams
    from recovery.config import ConfigError, load_config
    from recovery.offline.overlay import draw_detection, draw_pose, draw_text
    from recovery.offline.recording import RecordingWriter

    try:
        config = load_config(args.config)
    except ConfigError as exc:
        print(f"ugv-recovery demo: {exc}", file=sys.stderr)
        return 2
    out: Path = args.out
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        print(f"ugv-recovery demo: cannot create --out {out}: {exc.strerror}", file=sys.stderr)
        return 2
    params = ScenarioParams(seed=args.seed, tracker=args.tracker, controller=args.controller,
                            perception=args.perception)
    video = None
    printed = 0

    def on_frame(frame, image, step):
        nonlocal video, printed
        transitions = scenario.system.supervisor.transitions
        for tr in transitions[printed:]:
            print(f"{tr.t:6.2f} s  {tr.source.value:>9s} -> {tr.target.value:<9s} {tr.reason}",
                  flush=True)
        printed = len(transitions)
        if args.no_video or image is None:
            return
        if video is None:
            h, w = image.shape[:2]
            video = cv2.VideoWriter(str(out / "camera.mp4"), cv2.VideoWriter_fourcc(*"mp4v"),
                                    params.camera_rate_hz, (w, h))
        view = image
        if step.detection is not None:
            view = draw_detection(view, step.detection)
        system_scene = scenario.system.scene
        if step.estimate is not None:
            view = draw_pose(view, system_scene.ugv_pose(step.estimate.x, step.estimate.y,
                                                         step.estimate.yaw), system_scene)
        lines = [f"t {frame.t:5.1f} s  {frame.state}",
                 f"cmd L {frame.command[0]:+.2f} R {frame.command[1]:+.2f} m/s"]
        if step.estimate is not None:
            lines.append(f"est x {step.estimate.x:+.2f} y {step.estimate.y:+.2f} m "
                         f"yaw {math.degrees(step.estimate.yaw):+.0f} deg")
        video.write(draw_text(view, lines))

    with RecordingWriter(out / "run.mcap") as recording:
        scenario = Scenario(config, params, recording=recording, can_log=out / "can.log",
                            on_frame=on_frame)
        result = scenario.run()
    if video is not None:
        video.release()
    summary = result.summary()
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    from recovery.components import frame_geometry
    plot_top_down(result, frame_geometry(config), out / "topdown.png")
    status = "DOCKED" if summary["docked"] else f"NOT DOCKED ({summary['reason']})"
    print(f"{status}: lateral {summary['lateral_err_cm']:+.2f} cm, yaw "
          f"{summary['yaw_err_deg']:+.2f} deg, {summary['time_s']:.1f} s, detection rate "
          f"{100 * summary['detection_rate']:.0f} %, step {summary['step_ms_median']} ms median")
    print("latency per stage (ms, median): " + ", ".join(
        f"{k} {v:.2f}" for k, v in summary["stage_ms_median"].items()))
    print(f"wrote {out}/: summary.json topdown.png "
          f"{'' if args.no_video else 'camera.mp4 '}can.log run.mcap")
    if not summary["docked"] and args.perception == "rendered":
        print("the shipped network is not yet accurate enough for the rendered loop (README, "
              "'Closed loop'); `--perception synthetic` runs the rest of the loop")
    return 0 if summary["docked"] else 1
