"""``torchrun --nproc_per_node N -m recovery.kpnet.train_ddp [train options]``.

The same as ``ugv-recovery train --ddp [train options]`` in every torchrun process: DDP over N
processes (NCCL on CUDA, gloo on the CPU; see :mod:`recovery.kpnet.distributed`). Only rank 0
logs at INFO level, validates and writes checkpoints and logs; the other ranks log warnings and
errors only (unless a logging option is given: -v, -q, --log-level LEVEL).
"""

from __future__ import annotations

import os
import sys

_FLAGS = ("-v", "--verbose", "-q", "--quiet")


def cli_args(argv: list[str], rank: str = "0") -> list[str]:
    """``ugv-recovery`` arguments for one process: the logging options first, then ``train``,
    the train options and ``--ddp``."""
    front, rest = [], []
    it = iter(argv)
    for a in it:
        if a in _FLAGS or a.startswith("--log-level="):
            front.append(a)
        elif a == "--log-level":
            front += [a, next(it, "info")]
        else:
            rest.append(a)
    if rank != "0" and not front:
        front = ["--quiet"]
    if "--ddp" not in rest:
        rest.append("--ddp")
    return [*front, "train", *rest]


def main(argv: list[str] | None = None) -> int:
    from recovery.cli import main as cli_main

    argv = list(sys.argv[1:] if argv is None else argv)
    return cli_main(cli_args(argv, os.environ.get("RANK", "0")))


if __name__ == "__main__":
    sys.exit(main())
