"""``ugv-recovery export CKPT --out model.onnx``: checkpoint -> ONNX (needs torch and onnx).

Opset >= 17, outputs "heatmaps" and "pafs" of the last refinement stage, dynamic batch / height /
width (``--static-hw`` fixes H and W), checked with onnx.checker and compared with PyTorch
(max abs difference <= 1e-4, else exit 1).
"""

from __future__ import annotations

import argparse
import json
import sys


def add_parser(sub: argparse._SubParsersAction, name: str,
               help_text: str) -> argparse.ArgumentParser:
    p = sub.add_parser(name, help=help_text, description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("checkpoint", help="training checkpoint (OUT/last.pt or OUT/best.pt)")
    p.add_argument("--out", required=True, help="ONNX file to write")
    p.add_argument("--opset", type=int, default=17)
    p.add_argument("--static-hw", action="store_true", help="fixed input height and width")
    p.add_argument("--assembler", metavar="JSON", default=None,
                   help="assembly thresholds tuned for this model (eval --tune on a validation "
                        "split), stored in the file; the detector uses them by default")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    try:
        import onnx  # noqa: F401
        import torch  # noqa: F401
    except ModuleNotFoundError as exc:
        print(f"ugv-recovery export needs the train extra ({exc.name} missing)", file=sys.stderr)
        return 2
    from recovery.kpnet.export import ExportError, export_checkpoint

    try:
        assembler = json.loads(args.assembler) if args.assembler else None
        diffs = export_checkpoint(args.checkpoint, args.out, opset=args.opset,
                                  dynamic=not args.static_hw, assembler=assembler)
    except (ExportError, ValueError, TypeError, FileNotFoundError) as exc:
        print(f"export failed: {exc}", file=sys.stderr)
        return 1
    print(json.dumps({"out": args.out, **diffs}, sort_keys=True))
    return 0
