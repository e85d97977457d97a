"""``ugv-recovery finetune --data COCO --init CKPT --out DIR [--leave-one-out]
[--assembler-from MODEL]``: fine-tune a sim-pretrained UGV-KPNet on a few real labelled frames
(needs the train extra); see :mod:`recovery.kpnet.finetune` for the recipe. The fine-tuned ONNX
(and, with --leave-one-out, the pretrained one it is compared with) carries the assembly
thresholds of --assembler or of --assembler-from's model (e.g. ``--init
recovery/data/checkpoints/ugv_kpnet_star_dr.pt --assembler-from star-dr``: the thresholds tuned
for those weights), else the library's defaults."""

from __future__ import annotations

import argparse
import importlib.util
import json
import sys


def add_parser(sub: argparse._SubParsersAction, name: str,
               help_text: str) -> argparse.ArgumentParser:
    from recovery.kpnet.finetune import FINETUNE_RECIPE

    p = sub.add_parser(name, help=help_text, description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", required=True, help="COCO keypoint JSON of the real frames")
    p.add_argument("--init", required=True, help="sim-pretrained checkpoint (.pt)")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--images", default=None, help="folder searched first for the images")
    p.add_argument("--leave-one-out", action="store_true",
                   help="score by leave-one-out over the frames instead of one fine-tune")
    p.add_argument("--epochs", type=int, default=FINETUNE_RECIPE["epochs"])
    p.add_argument("--lr", type=float, default=FINETUNE_RECIPE["lr"])
    how = p.add_mutually_exclusive_group()
    how.add_argument("--assembler", metavar="JSON", default=None,
                     help="assembly thresholds the fine-tuned ONNX carries, e.g. "
                          "'{\"peak_threshold\": 0.2}' (default: the library's)")
    how.add_argument("--assembler-from", metavar="MODEL", default=None,
                     help="take the assembly thresholds of this ONNX model (a path, or a shipped "
                          "one such as star-dr: the thresholds tuned for the weights --init holds)")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true", help="last line: one JSON object")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    if importlib.util.find_spec("torch") is None:
        print("ugv-recovery finetune: needs torch (pip install -e '.[train]')", file=sys.stderr)
        return 2
    from recovery.coco import CocoError
    from recovery.keypoints.model import ModelError
    from recovery.kpnet.finetune import finetune, leave_one_out

    kw = {"epochs": args.epochs, "lr": args.lr}
    try:
        if args.assembler_from:
            from recovery.kpnet.finetune import model_assembler_params
            kw["assembler"] = model_assembler_params(args.assembler_from)
        elif args.assembler:
            try:
                kw["assembler"] = json.loads(args.assembler)
            except json.JSONDecodeError as exc:
                raise ValueError(f"--assembler is not JSON ({exc}): {args.assembler!r}") from None
        if args.leave_one_out:
            result = leave_one_out(args.data, args.init, args.out, images=args.images,
                                   threads=args.threads, seed=args.seed, **kw)
            for f in result["folds"]:
                print(f"{f['image']}: pretrained {f['pretrained']}, finetuned {f['finetuned']}")
            print(f"summary: {result['summary']}")
        else:
            path = finetune(args.data, args.init, args.out, images=args.images,
                            threads=args.threads, seed=args.seed, **kw)
            result = {"onnx": str(path)}
            print(f"fine-tuned model: {path}")
    except (CocoError, ModelError, ValueError, FileNotFoundError) as exc:
        print(f"ugv-recovery finetune: {exc}", file=sys.stderr)
        return 2
    if args.json:
        sys.stdout.flush()
        from recovery.json_safe import json_safe
        print(json.dumps(json_safe(result), default=str))
    return 0
