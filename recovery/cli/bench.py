"""``ugv-recovery bench TARGET [--json]``: benchmarks that print their figures.

Each target is a module ``recovery.benchmarks.<target>`` with ``add_arguments(parser)`` and
``run(args) -> dict``; the module prints its human-readable table and returns the figures, which
``--json`` prints as one JSON object on the last line.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys

#: target -> (module, help, issue that brings it)
TARGETS: dict[str, tuple[str, str, str]] = {
    "pnp": ("recovery.benchmarks.pnp", "PnP accuracy and speed: EPnP, LM, ground-constrained",
            "issue 2"),
    "render": ("recovery.benchmarks.render", "synthetic camera frames per second", "issue 3"),
    "detector": ("recovery.benchmarks.detector", "ONNX detector latency, full frame and ROI",
                 "issue 4"),
    "tracker": ("recovery.benchmarks.tracker", "EKF and smoother accuracy and speed", "issue 6"),
    "guidance": ("recovery.benchmarks.guidance", "closed-loop MPC vs baseline docking", "issue 7"),
    "can": ("recovery.benchmarks.can", "CAN link latency, throughput, watchdog", "issue 8"),
    "pipeline": ("recovery.benchmarks.pipeline", "per-stage latency of RecoverySystem.step",
                 "issue 9"),
    "faults": ("recovery.benchmarks.faults", "seeded fault campaign: CAN link + simulated ECU",
               "issue 14"),
}


def add_parser(sub: argparse._SubParsersAction, name: str,
               help_text: str) -> argparse.ArgumentParser:
    parser = sub.add_parser(name, help=help_text, description=__doc__,
                            formatter_class=argparse.RawDescriptionHelpFormatter)
    targets = parser.add_subparsers(dest="target", metavar="TARGET", required=True)
    for target, (module_name, target_help, issue) in TARGETS.items():
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            if exc.name != module_name:
                raise
            p = targets.add_parser(target, help=f"{target_help} [not built yet: {issue}]")
            p.set_defaults(func=_not_built(target, issue))
            continue
        p = targets.add_parser(target, help=target_help)
        p.add_argument("--json", action="store_true",
                       help="print the figures as one JSON object on the last line")
        module.add_arguments(p)
        p.set_defaults(func=_runner(module))
    return parser


def _runner(module):
    def run(args: argparse.Namespace) -> int:
        figures = module.run(args)
        if args.json:
            sys.stdout.flush()
            print(json.dumps(figures, sort_keys=True))
        return 0
    return run


def _not_built(target: str, issue: str):
    def run(args: argparse.Namespace) -> int:
        print(f"ugv-recovery bench {target}: not built yet ({issue} brings it)", file=sys.stderr)
        return 2
    return run
