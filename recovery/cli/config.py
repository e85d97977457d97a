"""``ugv-recovery config [--check FILE]``: print the shipped defaults, or validate a file.

``--check`` loads the file as the system would (every key, type and physical limit) and opens
the detector model it names (the file exists, its SHA-256 matches, the execution providers are
available and the graph keeps the model contract), so a wrong path or provider is found before
the vehicle runs, not at the first frame."""

from __future__ import annotations

import argparse
import sys


def add_parser(sub: argparse._SubParsersAction, name: str,
               help_text: str) -> argparse.ArgumentParser:
    parser = sub.add_parser(name, help=help_text, description=__doc__)
    parser.add_argument("--check", metavar="FILE",
                        help="validate FILE instead of printing defaults")
    parser.set_defaults(func=run)
    return parser


def run(args: argparse.Namespace) -> int:
    from recovery.config import ConfigError, default_config_path, load_config
    from recovery.keypoints.model import ModelError, open_session

    if args.check is None:
        sys.stdout.write(default_config_path().read_text(encoding="utf-8"))
        return 0
    try:
        config = load_config(args.check)
    except ConfigError as exc:
        print(f"invalid configuration: {exc}", file=sys.stderr)
        return 1
    det = config.detector
    try:
        _, info = open_session(det.model, threads=1, providers=det.providers,
                               sha256=det.sha256 or None)
    except ModelError as exc:
        print(f"invalid configuration: detector.model: {exc}", file=sys.stderr)
        return 1
    print(f"{args.check}: valid (detector.model: {info.path}, {info.variant}, "
          f"providers {', '.join(info.providers)})")
    return 0
