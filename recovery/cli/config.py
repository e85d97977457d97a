"""``ugv-recovery config [--check FILE]``: print the shipped defaults, or validate a file."""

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

    if args.check is None:
        sys.stdout.write(default_config_path().read_text(encoding="utf-8"))
        return 0
    try:
        load_config(args.check)
    except ConfigError as exc:
        print(f"invalid configuration: {exc}", file=sys.stderr)
        return 1
    print(f"{args.check}: valid")
    return 0
