"""The ``ugv-recovery`` command line: one module per subcommand in this package.

Each subcommand module defines ``add_parser(subparsers) -> argparse.ArgumentParser`` and sets
``func`` (``args -> int`` exit status) as a default. Modules import their heavy dependencies inside
``func`` so that ``ugv-recovery --help`` stays fast.
"""

from __future__ import annotations

import argparse
import importlib
import logging

#: subcommand -> (module, one-line help)
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("recovery.cli.demo", "closed-loop recovery demo on the simulated world"),
    "detect": ("recovery.cli.detect", "detect the UGV's corners in images"),
    "eval": ("recovery.cli.evaluate", "the paper's metrics of a model on a COCO set"),
    "render": ("recovery.cli.render", "render a synthetic COCO keypoint dataset"),
    "train": ("recovery.cli.train", "train UGV-KPNet (needs the train extra)"),
    "export": ("recovery.cli.export", "export a checkpoint to ONNX (needs the train extra)"),
    "replay": ("recovery.cli.replay", "re-run trackers on an MCAP recording"),
    "tune": ("recovery.cli.tune", "tune tracker noise on recordings with Optuna"),
    "sweep": ("recovery.cli.sweep", "Monte-Carlo closed-loop sweep"),
    "hil": ("recovery.cli.hil", "run the simulated UGV ECU on a CAN bus"),
    "bench": ("recovery.cli.bench", "benchmarks that print their figures"),
    "config": ("recovery.cli.config", "print or check a configuration file"),
    "camera": ("recovery.cli.camera", "camera intake: import an OpenCV / ROS calibration"),
    "data": ("recovery.cli.data", "check a COCO keypoint file: what would be dropped"),
    "finetune": ("recovery.cli.finetune", "fine-tune UGV-KPNet on a few real labelled frames "
                 "(needs the train extra)"),
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="ugv-recovery",
        description="Autonomous recovery of a crawler UGV onto its carrier, one monocular camera.")
    parser.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    parser.add_argument("-q", "--quiet", action="store_true", help="warnings and errors only")
    parser.add_argument("--log-level", choices=("debug", "info", "warning", "error"),
                        default=None, help="logging level (overrides -v / -q)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module_name, help_text) in SUBCOMMANDS.items():
        importlib.import_module(module_name).add_parser(sub, name, help_text)
    return parser


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("ugv-recovery")
    except PackageNotFoundError:
        return "unknown (not installed)"


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.log_level:
        level = getattr(logging, args.log_level.upper())
    else:
        level = logging.DEBUG if args.verbose else logging.WARNING if args.quiet else logging.INFO
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    return int(args.func(args) or 0)
