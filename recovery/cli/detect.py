"""``ugv-recovery detect IMAGE... | --video FILE | --camera DEV | --bag BAG [--topic T]``.

Detects the UGV's corners in each frame with the ONNX detector (the configuration's
``detector.model`` unless --model, with the configuration's second looks: the two-pass zoom of
small UGVs and the zoom out for near ones, as the system runs them), prints corners, scores
and the pose (ground-plane 3-DoF solve from the seen corners, and 6-DoF LM when all 4 are
present), and optionally writes overlays in the style of the paper's figures.

--json: stdout carries only JSON (the human-readable lines go to stderr). For image files the last
line is one JSON object {"model": {...}, "images": [...]}; for a video, a camera or a bag there is
one JSON object per frame, one per line, as each frame is done (JSON Lines: "frame", "t",
"name", "image_size", "ugvs", ...).
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path

log = logging.getLogger(__name__)

#: a ground-plane pose fitting the corners worse than this many corner sigmas
#: (``noise.corner_sigma_px``) while the 6-DoF pose fits them gets a note: the image's camera is
#: probably not on the configured mount (the trackers start from fits up to 4 sigma RMS)
CAMERA_MISFIT_SIGMAS = 3.0


def add_parser(sub: argparse._SubParsersAction, name: str,
               help_text: str) -> argparse.ArgumentParser:
    p = sub.add_parser(name, help=help_text, description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("images", nargs="*", type=Path, metavar="IMAGE")
    src = p.add_argument_group("frame sources (instead of IMAGE files)")
    src.add_argument("--video", type=Path, default=None, metavar="FILE",
                     help="a video file (MP4, AVI, MKV, ... through OpenCV)")
    src.add_argument("--camera", type=str, default=None, metavar="DEV",
                     help="a camera: device index (0), device path or stream URL")
    src.add_argument("--bag", type=Path, default=None, metavar="BAG",
                     help="a ROS 2 bag (folder) or ROS 1 .bag; needs the bags extra")
    src.add_argument("--topic", type=str, default=None,
                     help="image topic in --bag (default: its only image topic)")
    src.add_argument("--max-frames", type=int, default=None, metavar="N",
                     help="stop after N frames (a camera runs until Ctrl-C otherwise)")
    p.add_argument("--model", type=str, default=None,
                   help="ONNX model: a path, or a shipped one: 'full' / 'star' / 'star-dr' / "
                        "'star-dr-wide' / 'star-authors' (default: the config's detector.model)")
    p.add_argument("--config", type=Path, default=None,
                   help="configuration TOML (default: shipped)")
    p.add_argument("--threads", type=int, default=None,
                   help="onnxruntime threads (default: config)")
    p.add_argument("--roi", type=float, nargs=4, metavar=("X0", "Y0", "X1", "Y1"), default=None,
                   help="predicted region: run on a crop around it (falls back to full frame)")
    p.add_argument("--overlay", type=Path, default=None, metavar="OUT_DIR",
                   help="write <name>_overlay.png per image here")
    p.add_argument("--no-pose", action="store_true", help="skip the PnP")
    p.add_argument("--json", action="store_true",
                   help="JSON on stdout only (see above); human text to stderr")
    p.set_defaults(func=run)
    return p


def _camera_note(pose: dict, misfit_px: float) -> str | None:
    """Why the poses may not be where they say (a str), or None: the ground-plane pose (the
    configured camera and mount) misses the corners by more than ``misfit_px`` while the 6-DoF
    pose (the camera's intrinsics only) fits them within it; ``pose``: {"ground", "lm"}
    summaries (``reproj_px``) or None."""
    ground, lm = pose.get("ground"), pose.get("lm")
    if not (ground and lm and ground["reproj_px"] > misfit_px >= lm["reproj_px"]):
        return None
    return (f"the ground-plane pose misses the corners by {ground['reproj_px']:.1f} px, the 6-DoF "
            f"pose by {lm['reproj_px']:.1f}: this image's camera is probably not where [mount] "
            f"puts it; the poses are in that mount's world (--config with this camera's "
            f"calibration)")


def _frame_record(det, image, roi, scene, args, overlay_name: str | None,
                  misfit_px: float) -> dict:
    """Detect in one image; its JSON record, with its human-readable lines under "_lines"
    (a UGV's "pose_note" where :func:`_camera_note` has one)."""
    import cv2
    import numpy as np

    from recovery.keypoints.posing import measure_pose, pose_summary
    from recovery.offline.overlay import draw_detection, draw_pose, draw_text

    res = det.detect(image, roi=roi)
    total = sum(res.timings_ms.values())
    rec = {"image_size": list(res.image_size), "roi": res.roi, "timings_ms": res.timings_ms,
           "ugvs": []}
    lines = [f"{len(res.ugvs)} UGV(s), {total:.1f} ms "
             f"({', '.join(f'{k} {v:.1f}' for k, v in res.timings_ms.items())})"]
    vis_img = image
    text: list[str] = []
    for n, u in enumerate(res.ugvs):
        ud = u.to_dict()
        corners = ", ".join("--" if c is None else f"({c[0]:.1f}, {c[1]:.1f})"
                            + ("*" if inf else "")
                            for c, inf in zip(ud["corners"], ud["inferred"], strict=True))
        lines.append(f"  #{n} score {u.score:.3f}  corners {corners}  scores "
                     f"{' '.join(f'{s:.2f}' for s in u.scores)}")
        text = [f"#{n} score {u.score:.2f}"]
        if not args.no_pose:
            try:
                poses = measure_pose(u, res.image_size, scene)
            except ValueError as exc:
                poses = {"ground": None, "lm": None, "errors": {"camera": str(exc)}}
            ud["pose"] = {k: pose_summary(poses[k]) for k in ("ground", "lm")}
            ud["pose_errors"] = poses["errors"]
            for k in ("ground", "lm"):
                s = ud["pose"][k]
                if s:
                    line = (f"{k}: x {s['x']:+.3f} m  y {s['y']:+.3f} m  yaw "
                            f"{np.degrees(s['yaw']):+.1f} deg  reproj {s['reproj_px']:.2f} px")
                    lines.append(f"     pose {line}")
                    text.append(line)
            for k, msg in poses["errors"].items():
                lines.append(f"     pose {k}: no solution ({msg})")
            note = _camera_note(ud["pose"], misfit_px)
            if note:
                ud["pose_note"] = note
                lines.append(f"     note: {note}")
            best_pose = poses["ground"] if poses["ground"] is not None and poses["ground"].ok \
                else poses["lm"]
            if overlay_name and best_pose is not None and best_pose.ok:
                vis_img = draw_pose(vis_img, best_pose.T_world_ugv, scene)
        if overlay_name:
            vis_img = draw_detection(vis_img, u)
        rec["ugvs"].append(ud)
    if overlay_name:
        path = args.overlay / overlay_name
        cv2.imwrite(str(path), draw_text(vis_img, text if res.ugvs else ["no UGV"]))
        rec["overlay"] = str(path)
    rec["_lines"] = lines
    return rec


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from recovery.config import ConfigError, load_config
    from recovery.geometry import Scene
    from recovery.keypoints.detector import KeypointDetector
    from recovery.keypoints.model import ModelError
    from recovery.sources import SourceError, open_source

    out = sys.stderr if args.json else sys.stdout
    streams = [n for n in ("video", "camera", "bag") if getattr(args, n) is not None]
    if bool(args.images) + len(streams) != 1:
        print("ugv-recovery detect: give IMAGE files or one of --video, --camera, --bag",
              file=sys.stderr)
        return 2
    try:
        config = load_config(args.config)
    except ConfigError as exc:
        print(f"ugv-recovery detect: {exc}", file=sys.stderr)
        return 2
    scene = Scene.from_config(config)
    cfg = config.detector
    try:
        det = KeypointDetector.from_config(cfg, model_path=args.model, threads=args.threads)
    except (ModelError, ValueError) as exc:   # a model that cannot run those sizes, too
        print(f"ugv-recovery detect: {exc}", file=sys.stderr)
        return 2
    model = {"path": str(det.info.path), "variant": det.info.variant,
             "providers": list(det.info.providers), "sha256": det.info.sha256}
    if args.overlay:
        args.overlay.mkdir(parents=True, exist_ok=True)
    roi = None if args.roi is None else np.array(args.roi)
    misfit_px = CAMERA_MISFIT_SIGMAS * config.noise.corner_sigma_px

    if args.images:  # image files: one summary object at the end (as before)
        records, status = [], 0
        with open_source(images=args.images, skip_unreadable=True) as frames:
            for frame in frames:
                if frame.image is None:
                    print(f"{frame.name}: cannot read image", file=sys.stderr)
                    records.append({"image": frame.name, "error": "cannot read image"})
                    status = 1
                    continue
                rec = _frame_record(det, frame.image, roi, scene, args,
                                    f"{Path(frame.name).stem}_overlay.png" if args.overlay
                                    else None, misfit_px)
                lines = rec.pop("_lines")
                print(f"{frame.name}: {lines[0]}", file=out)
                for line in lines[1:]:
                    print(line, file=out)
                records.append({"image": frame.name, **rec})
        if args.json:
            out.flush()
            print(json.dumps({"model": model, "images": records}))
        return status

    try:
        source = open_source(video=args.video, camera=args.camera, bag=args.bag,
                             topic=args.topic)
    except SourceError as exc:
        print(f"ugv-recovery detect: {exc}", file=sys.stderr)
        return 2
    print(f"{source.description}, model {det.info.path.name} on "
          f"{', '.join(det.info.providers)}", file=out)
    n = 0
    try:
        with source:
            for frame in source:
                if args.max_frames is not None and n >= args.max_frames:
                    break
                rec = _frame_record(det, frame.image, roi, scene, args,
                                    f"frame_{frame.index:06d}_overlay.png" if args.overlay
                                    else None, misfit_px)
                lines = rec.pop("_lines")
                print(f"{frame.name} t {frame.t:.3f} s: {lines[0]}", file=out)
                for line in lines[1:]:
                    print(line, file=out)
                if args.json:
                    print(json.dumps({"frame": frame.index, "t": frame.t, "name": frame.name,
                                      **rec}), flush=True)
                n += 1
    except SourceError as exc:
        print(f"ugv-recovery detect: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        pass
    print(f"{n} frame(s)", file=out)
    return 0 if n else 1
