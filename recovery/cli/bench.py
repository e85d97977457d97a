"""``ugv-recovery bench TARGET [--json]``: benchmarks that print their figures.

Each target is a module with ``add_arguments(parser)`` and ``run(args) -> dict``: the ones on the
library alone in ``recovery.benchmarks``, the ones that need the simulated world (ECU, renderer,
scenario) in ``hil.benchmarks``. The module prints its human-readable table and returns the
figures, which ``--json`` prints as one JSON object on the last line. A target's module is
imported only when that target is chosen (``ugv-recovery bench --help`` imports none).
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys

#: target -> (module, help)
TARGETS: dict[str, tuple[str, str]] = {
    "pnp": ("recovery.benchmarks.pnp", "PnP accuracy and speed: EPnP, LM, ground-constrained"),
    "render": ("hil.benchmarks.render", "synthetic camera frames per second"),
    "detector": ("recovery.benchmarks.detector", "ONNX detector latency, full frame and ROI"),
    "tracker": ("recovery.benchmarks.tracker", "EKF and smoother accuracy and speed"),
    "guidance": ("recovery.benchmarks.guidance", "closed-loop MPC vs baseline docking"),
    "can": ("hil.benchmarks.can", "CAN link latency, throughput, watchdog"),
    "pipeline": ("hil.benchmarks.pipeline", "per-stage latency of RecoverySystem.step"),
    "faults": ("hil.benchmarks.faults", "seeded fault campaign: CAN link + simulated ECU"),
}


class _TargetParser(argparse.ArgumentParser):
    """A target's parser that imports the target's module (and adds its arguments) only when the
    command line chooses that target."""

    module_name: str | None = None

    def parse_known_args(self, args=None, namespace=None):  # type: ignore[override]
        if self.module_name is not None:
            module = importlib.import_module(self.module_name)
            self.module_name = None
            self.add_argument("--json", action="store_true",
                              help="print the figures as one JSON object on the last line")
            module.add_arguments(self)
            self.set_defaults(func=_runner(module))
        return super().parse_known_args(args, namespace)


def add_parser(sub: argparse._SubParsersAction, name: str,
               help_text: str) -> argparse.ArgumentParser:
    parser = sub.add_parser(name, help=help_text, description=__doc__,
                            formatter_class=argparse.RawDescriptionHelpFormatter)
    targets = parser.add_subparsers(dest="target", metavar="TARGET", required=True,
                                    parser_class=_TargetParser)
    for target, (module_name, target_help) in TARGETS.items():
        p = targets.add_parser(target, help=target_help, description=target_help)
        p.module_name = module_name
    return parser


def _runner(module):
    def run(args: argparse.Namespace) -> int:
        figures = module.run(args)
        if args.json:
            sys.stdout.flush()
            print(json.dumps(figures, sort_keys=True))
        return 0
    return run
