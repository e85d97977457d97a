"""``ugv-recovery render --n N --out DIR [--seed S] [--split train:0.75,val:0.25] [--force]
[--preview sheet.png]``: render a synthetic COCO keypoint dataset of the crawler UGV.

Writes DIR/images/<split>/<image_id:06d>.jpg and DIR/<split>.json (COCO keypoints, see
docs/data.md).
Re-running with the same arguments resumes an interrupted run. ``--preview`` saves a contact
sheet of 16 random frames with the ground truth drawn (from the written dataset, or freshly
rendered when no --out is given, with the same --seed, --mix, --domains, --only and --hold-out).
"""

from __future__ import annotations

import argparse
import sys


def add_parser(sub: argparse._SubParsersAction, name: str,
               help_text: str) -> argparse.ArgumentParser:
    parser = sub.add_parser(name, help=help_text, description=__doc__,
                            formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--n", type=int, help="number of frames")
    parser.add_argument("--out", help="output directory")
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    parser.add_argument("--split", default="train:0.75,val:0.25",
                        help="split names and shares (default train:0.75,val:0.25)")
    parser.add_argument("--force", action="store_true",
                        help="write into a non-empty --out (replaces a previous render)")
    parser.add_argument("--preview", metavar="SHEET", help="save a 16-frame contact sheet here")
    parser.add_argument("--workers", type=int, default=2, help="render processes (default 2)")
    parser.add_argument("--format", choices=("jpg", "png"), default="jpg", help="image format")
    parser.add_argument("--jpeg-quality", type=int, default=95, help="JPEG quality (default 95)")
    parser.add_argument("--no-camera-jitter", action="store_true",
                        help="use the configured camera pose exactly (default: +-1.5 deg, 3 cm)")
    parser.add_argument("--mix", metavar="KIND:SHARE,...",
                        help="frame-kind shares (kinds random, edge, negative, multi, dock; "
                             "drives fill the rest; default random:0.3,edge:0.09,negative:0.08,"
                             "multi:0.03)")
    parser.add_argument("--domains", action="store_true",
                        help="domain randomisation: every frame draws a UGV appearance family, a "
                             "ground kind and a camera mount family (hand-held, low, high "
                             "cameras with random lens and barrel distortion, or the carrier's)")
    parser.add_argument("--hold-out", metavar="AXIS:VALUE,...",
                        help="with --domains: values left out (e.g. appearance:bright,"
                             "appearance:camo,ground:mud,mount:low, the transfer protocol's "
                             "hold-out)")
    parser.add_argument("--only", metavar="AXIS:VALUE,...",
                        help="with --domains: draw only these values (a held-out domain's set)")
    parser.add_argument("--config", help="configuration TOML (default: shipped defaults)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.set_defaults(func=run)
    return parser


def run(args: argparse.Namespace) -> int:
    from hil.dataset import (
        DatasetError,
        parse_mix,
        parse_splits,
        preview_from_dataset,
        preview_rendered,
        write_dataset,
    )
    from hil.render.domains import DomainError, DomainFilter, parse_domain_list

    try:
        domains = None
        if args.domains:
            domains = DomainFilter(
                only=parse_domain_list(args.only or "", "--only"),
                hold_out=parse_domain_list(args.hold_out or "", "--hold-out"))
        elif args.only or args.hold_out:
            raise DatasetError("--only and --hold-out need --domains")
        if args.out is None:
            if args.preview is None:
                raise DatasetError("--out DIR is required (or --preview SHEET alone)")
            path = preview_rendered(args.preview, seed=args.seed, config_path=args.config,
                                    mix=None if args.mix is None else parse_mix(args.mix),
                                    domains=domains, camera_jitter=not args.no_camera_jitter)
            print(f"contact sheet: {path}")
            return 0
        if args.n is None:
            raise DatasetError("--n N is required with --out")
        paths = write_dataset(args.out, args.n, seed=args.seed, splits=parse_splits(args.split),
                              force=args.force, workers=args.workers, config_path=args.config,
                              image_format=args.format, jpeg_quality=args.jpeg_quality,
                              camera_jitter=not args.no_camera_jitter,
                              progress=not args.no_progress,
                              mix=None if args.mix is None else parse_mix(args.mix),
                              domains=domains)
        for split, p in paths.items():
            print(f"{split}: {p}")
        if args.preview:
            print(f"contact sheet: {preview_from_dataset(args.out, args.preview, seed=args.seed)}")
    except (DatasetError, DomainError) as exc:
        print(f"ugv-recovery render: {exc}", file=sys.stderr)
        return 2
    return 0
