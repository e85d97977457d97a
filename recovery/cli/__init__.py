"""The ``ugv-recovery`` command line: one module per subcommand in this package.

Each subcommand module defines ``add_parser(subparsers) -> argparse.ArgumentParser`` and sets
``func`` (``args -> int`` exit status) as a default. Modules import their heavy dependencies inside
``func`` so that ``ugv-recovery --help`` stays fast. A subcommand whose module is not built yet is
listed with the issue that brings it.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys

#: subcommand -> (module, one-line help, issue that brings it)
SUBCOMMANDS: dict[str, tuple[str, str, str]] = {
    "demo": ("recovery.cli.demo", "closed-loop recovery demo on the simulated world", "issue 9"),
    "detect": ("recovery.cli.detect", "detect the UGV's corners in images", "issue 4"),
    "eval": ("recovery.cli.evaluate", "the paper's metrics of a model on a COCO set", "issue 4"),
    "render": ("recovery.cli.render", "render a synthetic COCO keypoint dataset", "issue 3"),
    "train": ("recovery.cli.train", "train UGV-KPNet (needs the train extra)", "issue 5"),
    "export": ("recovery.cli.export", "export a checkpoint to ONNX (needs the train extra)",
               "issue 5"),
    "replay": ("recovery.cli.replay", "re-run trackers on an MCAP recording", "issue 9"),
    "tune": ("recovery.cli.tune", "tune tracker noise on recordings with Optuna", "issue 9"),
    "sweep": ("recovery.cli.sweep", "Monte-Carlo closed-loop sweep", "issue 9"),
    "hil": ("recovery.cli.hil", "run the simulated UGV ECU on a CAN bus", "issue 8"),
    "bench": ("recovery.cli.bench", "benchmarks that print their figures", "issue 2"),
    "config": ("recovery.cli.config", "print or check a configuration file", "issue 2"),
    "camera": ("recovery.cli.camera", "camera intake: import an OpenCV / ROS calibration",
               "issue 15"),
    "data": ("recovery.cli.data", "check a COCO keypoint file: what would be dropped", "issue 15"),
    "finetune": ("recovery.cli.finetune", "fine-tune UGV-KPNet on a few real labelled frames "
                 "(needs the train extra)", "issue 13"),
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
    for name, (module_name, help_text, issue) in SUBCOMMANDS.items():
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            if exc.name != module_name:
                raise
            p = sub.add_parser(name, help=f"{help_text} [not built yet: {issue}]")
            p.set_defaults(func=_not_built(name, issue))
            continue
        module.add_parser(sub, name, help_text)
    return parser


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("ugv-recovery")
    except PackageNotFoundError:
        return "unknown (not installed)"


def _not_built(name: str, issue: str):
    def run(args: argparse.Namespace) -> int:
        print(f"ugv-recovery {name}: not built yet ({issue} brings it)", file=sys.stderr)
        return 2
    return run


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
