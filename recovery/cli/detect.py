"""``ugv-recovery detect IMAGE... [--model M] [--overlay OUT_DIR] [--json]``.

Detects the UGV's corners in each image with the ONNX detector, prints corners, scores and the
pose (ground-plane 3-DoF solve from the seen corners, and 6-DoF LM when all 4 are present), and
optionally writes overlays in the style of the paper's figures. With --json the last line is one
JSON object {"images": [...]}.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path

log = logging.getLogger(__name__)


def add_parser(sub: argparse._SubParsersAction, name: str,
               help_text: str) -> argparse.ArgumentParser:
    p = sub.add_parser(name, help=help_text, description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("images", nargs="+", type=Path, metavar="IMAGE")
    p.add_argument("--model", type=str, default=None,
                   help="ONNX model: a path, or 'full' / 'star' (shipped) (default: the "
                        "config's detector.model)")
    p.add_argument("--config", type=Path, default=None,
                   help="configuration TOML (default: shipped)")
    p.add_argument("--threads", type=int, default=None,
                   help="onnxruntime threads (default: config)")
    p.add_argument("--roi", type=float, nargs=4, metavar=("X0", "Y0", "X1", "Y1"), default=None,
                   help="predicted region: run on a crop around it (falls back to full frame)")
    p.add_argument("--overlay", type=Path, default=None, metavar="OUT_DIR",
                   help="write <name>_overlay.png per image here")
    p.add_argument("--no-pose", action="store_true", help="skip the PnP")
    p.add_argument("--json", action="store_true", help="last line: one JSON object")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    import cv2
    import numpy as np

    from recovery.config import load_config
    from recovery.geometry import Scene
    from recovery.keypoints.detector import KeypointDetector
    from recovery.keypoints.model import ModelError
    from recovery.keypoints.overlay import draw_detection, draw_pose, draw_text
    from recovery.keypoints.posing import measure_pose, pose_summary

    config = load_config(args.config)
    scene = Scene.from_config(config)
    kwargs = {} if args.threads is None else {"threads": args.threads}
    cfg = config.detector
    try:
        det = KeypointDetector(model_path=args.model or (cfg.model or None),
                               threads=kwargs.get("threads", cfg.threads),
                               roi_input_size=(cfg.roi_input_height, cfg.roi_input_width),
                               providers=cfg.providers or None,
                               sha256=None if args.model else (cfg.sha256 or None))
    except ModelError as exc:
        print(f"ugv-recovery detect: {exc}", file=sys.stderr)
        return 2
    if args.overlay:
        args.overlay.mkdir(parents=True, exist_ok=True)
    records = []
    status = 0
    for path in args.images:
        image = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if image is None:
            print(f"{path}: cannot read image", file=sys.stderr)
            records.append({"image": str(path), "error": "cannot read image"})
            status = 1
            continue
        res = det.detect(image, roi=None if args.roi is None else np.array(args.roi))
        total = sum(res.timings_ms.values())
        print(f"{path}: {len(res.ugvs)} UGV(s), {total:.1f} ms "
              f"({', '.join(f'{k} {v:.1f}' for k, v in res.timings_ms.items())})")
        rec = {"image": str(path), "image_size": list(res.image_size), "roi": res.roi,
               "timings_ms": res.timings_ms, "ugvs": []}
        vis_img = image
        for n, u in enumerate(res.ugvs):
            ud = u.to_dict()
            corners = ", ".join("--" if c is None else f"({c[0]:.1f}, {c[1]:.1f})"
                                + ("*" if inf else "")
                                for c, inf in zip(ud["corners"], ud["inferred"], strict=True))
            print(f"  #{n} score {u.score:.3f}  corners {corners}  scores "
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
                        print(f"     pose {line}")
                        text.append(line)
                for k, msg in poses["errors"].items():
                    print(f"     pose {k}: no solution ({msg})")
                best_pose = poses["ground"] if poses["ground"] is not None and poses["ground"].ok \
                    else poses["lm"]
                if args.overlay and best_pose is not None and best_pose.ok:
                    vis_img = draw_pose(vis_img, best_pose.T_world_ugv, scene)
            if args.overlay:
                vis_img = draw_detection(vis_img, u)
            rec["ugvs"].append(ud)
        if args.overlay:
            out = args.overlay / f"{path.stem}_overlay.png"
            cv2.imwrite(str(out), draw_text(vis_img, text if res.ugvs else ["no UGV"]))
            rec["overlay"] = str(out)
        records.append(rec)
    if args.json:
        sys.stdout.flush()
        print(json.dumps({"images": records}))
    return status
