"""``ugv-recovery data check COCO [--images ROOT] [--json]``: what a COCO keypoint file loses;
``ugv-recovery data merge A.json B.json ... --out MERGED.json [--concat]``: several as one.

Reads the file as ``train`` and ``eval`` do (keypoints matched by name, images looked up under
--images ROOT, the JSON's folder, its images/ and a CVAT export's root; docs/data.md), decodes
every image, and lists everything the strict reader refuses or skips, by reason: missing or
unreadable image files, image sizes that differ from the entry, keypoints outside the image,
v flags out of range, wrong keypoint counts, keypoint names that do not map to k1..k4,
duplicate ids, annotations of unknown images, crowd annotations, malformed entries. A count
per reason and the first few examples of each.

Exit status: 0 when everything is usable, 1 when something would be dropped, 2 when the file
cannot be read at all (missing, not JSON, no 4-keypoint category). --json prints one JSON
object on stdout (every issue listed) and the human report on stderr.

``merge`` reads each file as ``check`` does (strictly: a file it would drop anything of is an
error, exit 2; run ``check`` on it) and writes one file in our canonical form, images in turn
from each file (``--concat``: one file after the other), ids renumbered, image paths absolute,
the ``ugv_gt`` records kept (``recovery.coco_merge``). For a validation or tuning set that
mixes renderers: ``eval --limit N`` then draws on every file.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def add_parser(sub: argparse._SubParsersAction, name: str,
               help_text: str) -> argparse.ArgumentParser:
    p = sub.add_parser(name, help=help_text, description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    actions = p.add_subparsers(dest="data_command", metavar="ACTION")
    chk = actions.add_parser("check", help="report what a COCO keypoint file would drop, and why",
                             description=__doc__,
                             formatter_class=argparse.RawDescriptionHelpFormatter)
    chk.add_argument("coco", type=Path, metavar="COCO", help="COCO keypoint JSON file")
    chk.add_argument("--images", type=Path, default=None, metavar="ROOT",
                     help="folder searched first for the images' file_name")
    chk.add_argument("--examples", type=int, default=3, metavar="N",
                     help="examples shown per reason (default 3)")
    chk.add_argument("--no-decode", action="store_true",
                     help="only check that image files exist (faster; no unreadable_image / "
                          "size_mismatch)")
    chk.add_argument("--json", action="store_true",
                     help="one JSON object on stdout (the report on stderr)")
    chk.set_defaults(func=run_check)
    mrg = actions.add_parser("merge", help="several COCO keypoint files as one",
                             description=__doc__,
                             formatter_class=argparse.RawDescriptionHelpFormatter)
    mrg.add_argument("coco", type=Path, nargs="+", metavar="COCO", help="COCO keypoint files")
    mrg.add_argument("--out", type=Path, required=True, help="merged COCO file to write")
    mrg.add_argument("--concat", action="store_true",
                     help="one file after the other (default: their images in turn)")
    mrg.set_defaults(func=run_merge)
    p.set_defaults(func=lambda args: (p.print_help(), 2)[1])
    return p


def format_report(rep, examples: int = 3) -> str:
    """The human report of a :class:`recovery.coco.CocoReport`."""
    from recovery.coco import REASONS

    d = rep.to_dict(examples=examples)
    cat = d["category"]
    lines = [f"{d['file']}: {d['images']} images ({d['usable_images']} usable), "
             f"{d['annotations']} UGV annotations ({d['usable_annotations']} usable)"]
    mapping = ("unmapped" if cat["order"] is None
               else ", ".join(f"k{i + 1} = {n!r}" for i, n in enumerate(cat["order"])))
    lines.append(f"category {cat['id']} ({cat['name']!r}), keypoints {cat['keypoints']}: "
                 f"{mapping}")
    if d["other_category_annotations"]:
        lines.append(f"{d['other_category_annotations']} annotations of other categories "
                     "(not UGVs, ignored)")
    lines.append("images looked up in: " + ", ".join(d["search_roots"]))
    if rep.ok:
        lines.append("OK: everything is usable")
        return "\n".join(lines)
    lines.append(f"would drop {d['dropped_images']} images and {d['dropped_annotations']} UGV "
                 "annotations:")
    for reason, n in d["counts"].items():
        lines.append(f"  {reason}: {n} ({REASONS[reason]})")
        for msg in d["examples"][reason]:
            lines.append(f"    {msg}")
        if n > len(d["examples"][reason]):
            lines.append(f"    ... {n - len(d['examples'][reason])} more")
    return "\n".join(lines)


def run_check(args: argparse.Namespace) -> int:
    from recovery.coco import CocoError, check_coco_keypoints

    try:
        rep = check_coco_keypoints(args.coco, images_root=args.images,
                                   read_images=not args.no_decode)
    except CocoError as exc:
        print(f"ugv-recovery data check: {exc}", file=sys.stderr)
        if args.json:
            print(json.dumps({"file": str(args.coco), "ok": False, "error": str(exc)}))
        return 2
    text = format_report(rep, examples=max(args.examples, 0))
    if args.json:
        print(text, file=sys.stderr)
        print(json.dumps(rep.to_dict(examples=max(args.examples, 0))))
    else:
        print(text)
    return 0 if rep.ok else 1


def run_merge(args: argparse.Namespace) -> int:
    from recovery.coco import CocoError, write_coco
    from recovery.coco_merge import merge_coco

    out = args.out.resolve()
    if any(out == Path(c).resolve() for c in args.coco):
        print(f"ugv-recovery data merge: --out {args.out} is one of the inputs", file=sys.stderr)
        return 2
    if out.is_dir():
        print(f"ugv-recovery data merge: --out {args.out} is a folder", file=sys.stderr)
        return 2
    try:
        doc = merge_coco(list(args.coco), interleave=not args.concat)
    except (CocoError, OSError) as exc:
        print(f"ugv-recovery data merge: {exc}", file=sys.stderr)
        return 2
    out.parent.mkdir(parents=True, exist_ok=True)
    write_coco(out, doc)
    print(f"{out}: {len(doc['images'])} images, {len(doc['annotations'])} UGV annotations from "
          f"{len(args.coco)} files ({doc['info']['order']})")
    return 0
