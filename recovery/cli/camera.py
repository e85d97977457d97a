"""``ugv-recovery camera import FILE [--width W --height H] [--out FILE] [--json]``.

Reads a camera calibration (an OpenCV calibration YAML/XML written by cv2.FileStorage, or a ROS
CameraInfo YAML with distortion_model plumb_bob, rational_polynomial or equidistant), scales the
intrinsics from the calibrated size to the working size (default: the configuration's
camera.width x camera.height, 640 x 360 shipped) and prints a ``[camera]`` TOML block to paste
into the configuration (or writes it with --out). The block is checked against the rest of the
configuration before it is printed.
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
    actions = p.add_subparsers(dest="camera_command", metavar="ACTION")
    imp = actions.add_parser("import", help="a [camera] TOML block from a calibration file",
                             description=__doc__,
                             formatter_class=argparse.RawDescriptionHelpFormatter)
    imp.add_argument("file", type=Path, metavar="FILE")
    imp.add_argument("--width", type=int, default=None,
                     help="working image width, px (default: the config's camera.width)")
    imp.add_argument("--height", type=int, default=None,
                     help="working image height, px (default: the config's camera.height)")
    imp.add_argument("--model", choices=("pinhole", "fisheye"), default=None,
                     help="camera model, when the file does not say (an OpenCV fisheye "
                          "calibration)")
    imp.add_argument("--config", type=Path, default=None,
                     help="configuration the block is checked against (default: shipped)")
    imp.add_argument("--out", type=Path, default=None, help="write the block to this file")
    imp.add_argument("--json", action="store_true",
                     help="print one JSON object (the camera section) instead of TOML")
    imp.set_defaults(func=run_import)
    p.set_defaults(func=lambda args: (p.print_help(), 2)[1])
    return p


def run_import(args: argparse.Namespace) -> int:
    import tomllib

    from recovery.camera_import import CameraImportError, camera_toml, read_camera_file
    from recovery.config import ConfigError, config_from_dict, default_config_path

    cfg_path = args.config or default_config_path()
    try:
        base = tomllib.loads(Path(cfg_path).read_text(encoding="utf-8"))
    except (OSError, tomllib.TOMLDecodeError) as exc:
        print(f"ugv-recovery camera import: cannot read config {cfg_path}: {exc}",
              file=sys.stderr)
        return 2
    cam = base.get("camera", {})
    width = args.width or cam.get("width")
    height = args.height or cam.get("height")
    try:
        native = read_camera_file(args.file, model=args.model)
        if not (width and height):
            width, height = native.width, native.height
        working = native.scaled(int(width), int(height))
        block = camera_toml(native, working)
        section = tomllib.loads(block)["camera"]
        config_from_dict({**base, "camera": section}, source=str(args.file))
    except CameraImportError as exc:
        print(f"ugv-recovery camera import: {exc}", file=sys.stderr)
        return 2
    except ConfigError as exc:
        print(f"ugv-recovery camera import: the imported camera is not a valid configuration: "
              f"{exc}", file=sys.stderr)
        return 2
    if args.out:
        args.out.write_text(block, encoding="utf-8")
        print(f"wrote {args.out}", file=sys.stderr)
    if args.json:
        print(json.dumps({"camera": section, "source": native.source,
                          "calibrated_size": [native.width, native.height]}))
    elif not args.out:
        sys.stdout.write(block)
    return 0
