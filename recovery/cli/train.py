"""``ugv-recovery train``: train UGV-KPNet / UGV-KPNet* on COCO keypoint files (needs torch).

Default recipe (fast on CPUs): AdamW lr 2e-3, cosine, bf16 autocast, channels_last, 160 x 256
crops around the UGV. ``--optimizer sgd`` gives the paper's: SGD lr 0.5, momentum 0.9, weight
decay 1e-4, lr halved when the validation loss plateaus for 5 epochs (batch 24, 400 epochs on
whole frames in the paper: add ``--batch 24 --epochs 400 --crop none``).

Devices: ``--device auto`` (CUDA when torch sees a GPU, else the CPU); ``--precision auto``
picks bf16 autocast on a CPU with AMX and fp32 on one without (bf16 is 1.7x slower there), bf16
on a GPU that has it, else fp16 with loss scaling; the choice and why are logged and kept in the
checkpoint and the exported ONNX (train_config). Several processes (DistributedDataParallel;
``--batch`` is the global batch, split over the processes)::

    torchrun --nproc_per_node 2 -m recovery.kpnet.train_ddp --data ... --out ...

Resume: ``ugv-recovery train --resume OUT/last.pt [--data ...] [--time-limit-min M] ...``
continues the run (model, optimizer, epoch, elapsed time) with the checkpoint's recipe; the
options given replace the checkpoint's (other data or validation files, more epochs, a new
total time limit, another lr); --device, --precision, --threads and --workers are this
machine's; --out defaults to the checkpoint's folder.

Fine-tune: ``ugv-recovery train --init CKPT --data ... --out DIR [...]`` starts a new run from
CKPT's weights with CKPT's recipe (architecture, input and crop sizes, targets, background
sampling, augmentation; the options given replace them and are logged) and a fresh optimizer,
schedule, budget and seed from the command line.
"""

from __future__ import annotations

import argparse
import json
import sys

from recovery.kpnet.augment import PHOTOMETRIC_MODES


def _hw(text: str) -> tuple[int, int] | None:
    if text.lower() == "none":
        return None
    try:
        h, w = (int(v) for v in text.lower().split("x"))
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"expected HxW (e.g. 360x640), got {text!r}") from exc
    if h <= 0 or w <= 0 or h % 8 or w % 8:
        raise argparse.ArgumentTypeError(f"H and W must be positive multiples of 8, got {text!r}")
    return h, w


def add_parser(sub: argparse._SubParsersAction, name: str,
               help_text: str) -> argparse.ArgumentParser:
    p = sub.add_parser(name, help=help_text, description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", nargs="+",
                   help="training COCO keypoint JSON file(s); several are concatenated "
                        "(required, except with --resume: then the checkpoint's by default)")
    p.add_argument("--val", nargs="+",
                   help="validation COCO keypoint JSON(s) (whole frames); several are "
                        "interleaved frame by frame, so --val-limit draws on each")
    p.add_argument("--images", metavar="ROOT",
                   help="folder searched first for the images' file_name (then the JSON's "
                        "folder, its images/ and a CVAT export's root; docs/data.md)")
    p.add_argument("--model", choices=("full", "star"), default="full")
    p.add_argument("--out", help="output folder (checkpoints, log.csv, log.json); required, "
                                 "except with --resume (default: the checkpoint's folder)")
    p.add_argument("--epochs", type=int, default=30)
    p.add_argument("--epoch-size", type=int, help="samples per epoch (default: the whole set)")
    p.add_argument("--batch", type=int, default=16)
    p.add_argument("--input", type=_hw, default=(360, 640), help="network input HxW (360x640)")
    p.add_argument("--crop", type=_hw, default=(160, 256),
                   help="training crop HxW around the UGV, or 'none' for whole frames")
    p.add_argument("--optimizer", choices=("adamw", "sgd"), default="adamw")
    p.add_argument("--lr", type=float, help="base lr (adamw 2e-3, sgd 0.5)")
    p.add_argument("--weight-decay", type=float, help="adamw 1e-2, sgd 1e-4 (authors: 4e-4)")
    p.add_argument("--no-bf16", action="store_true", help="train in fp32 (= --precision fp32)")
    p.add_argument("--precision", choices=("auto", "bf16", "fp16", "fp32"), default="auto",
                   help="autocast dtype; auto: bf16 on a CPU with AMX, fp32 without; on CUDA "
                        "bf16 where supported, else fp16 (GradScaler)")
    p.add_argument("--device", default="auto",
                   help="cpu, cuda, cuda:N or auto (cuda when available)")
    p.add_argument("--ddp", action="store_true",
                   help="one process of a torchrun job (DistributedDataParallel; reads RANK, "
                        "WORLD_SIZE, LOCAL_RANK; nccl on CUDA, gloo on the CPU)")
    p.add_argument("--no-channels-last", action="store_true")
    p.add_argument("--target", choices=("circle", "gaussian"), default="circle",
                   help="heatmap target: circle masks (paper) or Gaussians (authors' code)")
    p.add_argument("--radius", type=float, default=8.0, help="circle radius, input px")
    p.add_argument("--sigma", type=float, default=6.0, help="Gaussian sigma, input px")
    p.add_argument("--paf-width", type=float, default=6.0,
                   help="PAF band width, input px (paper 6; authors' code ~16)")
    p.add_argument("--bg-start", type=float, default=0.05)
    p.add_argument("--bg-step", type=float, default=0.02)
    p.add_argument("--no-isb", action="store_true", help="vanilla ShuffleNetV2 blocks")
    p.add_argument("--no-mc", action="store_true", help="no multi-level connection")
    p.add_argument("--no-ra", action="store_true", help="plain blocks instead of residual adapters")
    p.add_argument("--stages", type=int, help="prediction stages (default 2)")
    p.add_argument("--width", type=float, default=1.0,
                   help="multiply every channel width (stem, branches, prediction stages) by "
                        "this, rounded to even (default 1: the paper's; e.g. 1.5 for a wider "
                        "star with more capacity)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--workers", type=int, default=0, help="data-loader worker processes")
    p.add_argument("--val-limit", type=int, default=100, help="validation frames per epoch")
    p.add_argument("--time-limit-min", type=float, help="stop cleanly (and save) after this")
    p.add_argument("--schedule", choices=("steps", "time"), default="steps",
                   help="cosine over the planned steps, or over --time-limit-min (wall clock)")
    p.add_argument("--no-augment", action="store_true")
    p.add_argument("--photometric", choices=PHOTOMETRIC_MODES, default="camera",
                   help="photometric augmentation: brightness and contrast only, or also "
                        "white balance, hue, saturation, blur/sharpen, noise and JPEG "
                        "(default; a resume keeps the checkpoint's unless given)")
    p.add_argument("--plate-mix", type=float, default=0.25, metavar="SHARE",
                   help="share of training frames whose UGV wears the top plate of another "
                        "frame's UGV (default 0.25; 0 = off)")
    p.add_argument("--hue-spin", type=float, default=0.0, metavar="SHARE",
                   help="share of training crops whose hue turns by any angle, so that no "
                        "body or tape colour is a cue (camera mode; default 0 = off: not yet "
                        "shown to help, MODELS.md)")
    p.add_argument("--squash", type=float, default=0.0, metavar="SHARE",
                   help="share of training crops squashed vertically (x 0.6-0.95) about the UGV: "
                        "flatter, lower-looking views (default 0 = off: not yet shown to help, "
                        "MODELS.md)")
    p.add_argument("--shrink", type=float, default=0.0, metavar="SHARE",
                   help="share of training crops whose UGV, when above 70 px (sqrt of its "
                        "quad's area), is shrunk x 0.4-0.7: near UGVs at the size the detector's "
                        "zoom out shows them (default 0 = off; MODELS.md \"Zoom out\")")
    p.add_argument("--enlarge", type=float, default=0.0, metavar="SHARE",
                   help="share of training crops whose UGV, when below 45 px (sqrt of its "
                        "quad's area), is enlarged x 1.5-2.5 (bilinear): small UGVs as the "
                        "detector's two-pass zoom shows them (default 0 = off; MODELS.md "
                        "\"Session 17\")")
    p.add_argument("--resume", help="checkpoint to resume (e.g. OUT/last.pt)")
    p.add_argument("--init", metavar="CKPT",
                   help="fine-tune: start from this checkpoint's weights and recipe "
                        "(architecture, sizes, targets, augmentation; options given replace "
                        "them, the architecture's must match) with a fresh optimizer and "
                        "schedule")
    p.add_argument("--fresh-heads", action="store_true",
                   help="with --init: keep the backbone, re-initialise the prediction stages "
                        "(a fine-tune to another --target kind)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)
    _record_given(p)
    return p


def _record_given(p: argparse.ArgumentParser) -> None:
    """Make ``p`` note in ``args._given`` which options the command line gave (a resume keeps
    the checkpoint's value of the others): a second parse with every default suppressed."""
    parse = p.parse_known_args

    def parse_known_args(args=None, namespace=None):
        ns, rest = parse(args, namespace)
        saved = [(a, a.default) for a in p._actions]
        try:
            for a, _ in saved:
                a.default = argparse.SUPPRESS
            given, _ = parse(args, None)
        finally:
            for a, d in saved:
                a.default = d
        dests = {a.dest for a in p._actions}
        ns._given = {k for k in vars(given) if k in dests}
        return ns, rest

    p.parse_known_args = parse_known_args  # type: ignore[method-assign]


#: option dest -> TrainConfig field, where they differ
_FIELD_OF = {"no_bf16": "bf16", "no_channels_last": "channels_last", "input": "input_hw",
             "target": "target_kind", "no_isb": "isb", "no_mc": "mc", "no_ra": "ra",
             "no_augment": "augment"}


def _given_fields(args: argparse.Namespace) -> set[str]:
    """TrainConfig fields set on the command line (``args._given`` from the parser; a
    namespace made otherwise counts every option as given, i.e. replaces the whole recipe)."""
    from dataclasses import fields

    from recovery.kpnet.train import TrainConfig

    known = {f.name for f in fields(TrainConfig)}
    given = getattr(args, "_given", None)
    if given is None:
        given = set(vars(args))
    return {_FIELD_OF.get(d, d) for d in given} & known


def run(args: argparse.Namespace) -> int:
    try:
        import torch  # noqa: F401
    except ModuleNotFoundError:
        print("ugv-recovery train needs torch: pip install 'ugv-recovery[train]'", file=sys.stderr)
        return 2
    from recovery.kpnet.train import TrainConfig, Trainer

    try:
        cfg = TrainConfig(
            data=args.data, val=args.val, out=args.out, model=args.model, isb=not args.no_isb,
            mc=not args.no_mc, ra=not args.no_ra, stages=args.stages, width=args.width,
            epochs=args.epochs,
            epoch_size=args.epoch_size, batch=args.batch, input_hw=args.input, crop=args.crop,
            optimizer=args.optimizer, lr=args.lr, weight_decay=args.weight_decay,
            bf16=not args.no_bf16, channels_last=not args.no_channels_last, target_kind=args.target,
            radius=args.radius, sigma=args.sigma, paf_width=args.paf_width, bg_start=args.bg_start,
            bg_step=args.bg_step, seed=args.seed, threads=args.threads, workers=args.workers,
            val_limit=args.val_limit, time_limit_min=args.time_limit_min, schedule=args.schedule,
            augment=not args.no_augment, photometric=args.photometric, plate_mix=args.plate_mix,
            hue_spin=args.hue_spin, squash=args.squash, shrink=args.shrink, enlarge=args.enlarge,
            init=args.init, fresh_heads=args.fresh_heads, images=args.images,
            precision=args.precision, device=args.device, ddp=args.ddp)
    except ValueError as exc:   # a bad recipe value: name it, no traceback
        print(f"ugv-recovery train: {exc}", file=sys.stderr)
        return 2
    arg_err = _check_args(args)
    if arg_err:
        print(f"ugv-recovery train: {arg_err}", file=sys.stderr)
        return 2
    from recovery.kpnet.train import config_for_init, config_for_resume

    try:
        if args.resume:
            cfg = config_for_resume(args.resume, cfg, _given_fields(args))
        elif args.init:
            cfg = config_for_init(args.init, cfg, _given_fields(args))
    except (ValueError, FileNotFoundError) as exc:
        print(f"ugv-recovery train: {exc}", file=sys.stderr)
        return 2
    from recovery.coco import CocoError

    try:
        trainer = Trainer(cfg, resume=args.resume)
    except CocoError as exc:
        print(f"ugv-recovery train: {exc}\n(`ugv-recovery data check FILE` lists every problem)",
              file=sys.stderr)
        return 2
    try:
        last = trainer.run(progress=not args.no_progress)
    finally:
        if args.ddp:
            from recovery.kpnet.distributed import shutdown

            shutdown()
    if trainer.sync.is_main:
        print(json.dumps(last, sort_keys=True))
    return 0


def _check_args(args: argparse.Namespace) -> str | None:
    """Why the command line cannot run (None when it can): missing --data/--out, an --out that
    is a file, or --ddp outside torchrun, or torchrun's several processes without --ddp."""
    import os

    if not args.resume and (not args.data or not args.out):
        return "--data and --out are required (except with --resume)"
    if args.resume and args.init:
        return "give either --resume (continue a run) or --init (start from its weights)"
    if args.out and os.path.exists(args.out) and not os.path.isdir(args.out):
        return f"--out {args.out} is a file, not a folder (checkpoints and logs go there)"
    world = os.environ.get("WORLD_SIZE")
    if args.ddp and world is None:
        return ("--ddp runs under torchrun (RANK, WORLD_SIZE, LOCAL_RANK not set): "
                "torchrun --nproc_per_node N -m recovery.kpnet.train_ddp ...")
    if not args.ddp and world not in (None, "1"):
        return (f"running as one of {world} torchrun processes without --ddp: each would train "
                f"alone and write the same files; add --ddp")
    return None
