"""``ugv-recovery eval --data COCO_JSON [--model M] [--json]``: the paper's table row of a model.

Runs the configuration's ONNX detector (its input sizes, providers and second looks; --model
and --threads over it) on every image of a COCO keypoint file and prints params (M), GFLOPs
(multiply-adds counted from the ONNX graph at that input size), Precision, Recall, IoU,
Dist (px) and FPS on this machine (detector calls: all their stages), plus the
COCO OKS keypoint AP as a second opinion. Then the transfer protocol's rows
(recovery.offline.keypoint_eval.breakdown): the metrics per domain of a domain-randomised render
(appearance, ground, mount), recall per quad size band and per camera distance, the found
UGVs' corner error per size band (px, and as a share of the quad's size, so that near and far
UGVs compare), and how many UGVs have all four corners within 8 px of their label (the
real-frame bar). The last line is
one JSON object with the keys
params_m, gflops, precision, recall, iou, dist_px, fps (and more).

--roi-jitter PX evaluates ROI mode with the region taken from the ground truth shifted by up to
PX pixels (what a tracker's prediction would give). --tune searches the assembly thresholds on
cached network outputs of this set and reports the best ones (use a validation split).
--zoom JSON sets the second looks (the config's ``[detector]`` zoom keys, e.g.
'{"zoom_small_px": 30, "zoom_factor": 2}'; default: the config's, on as shipped): the two-pass
zoom of small UGVs (45 px, x 1.25, 3 passes; '{"zoom_small_px": 0}' turns it off) and the zoom
out for big ones (x 0.5, 60 px; '{"zoom_out_scale": 0}' turns it off); their passes, the UGVs
they added and per-stage times are printed with the timings.
--matches JSONL writes every image's UGVs found and missed and its false detections, one JSON
line per image (recovery.offline.keypoint_eval.paired): two models' files on the same set give a
paired comparison (McNemar's exact test on the UGVs one finds and the other misses), much
tighter than comparing the two recalls.
--plate-swap DONOR_JSON pastes the top plate of each donor image onto each UGV of --data
(recovery.offline.keypoint_eval.plate_swap; one-UGV images, at most --plate-swap-limit of each)
and reports the real-frame checks with and without the swap: run it with renders as --data and
the real frames as donors, and the other way round, to see whether the plate or the rest of the
image is what the detector fails on.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path

log = logging.getLogger(__name__)


def add_parser(sub: argparse._SubParsersAction, name: str,
               help_text: str) -> argparse.ArgumentParser:
    p = sub.add_parser(name, help=help_text, description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", type=Path, required=True, metavar="COCO_JSON")
    p.add_argument("--images", type=Path, default=None, metavar="ROOT",
                   help="folder searched first for the images' file_name (then the JSON's "
                        "folder, its images/ and a CVAT export's root; docs/data.md)")
    p.add_argument("--model", type=str, default=None,
                   help="ONNX model: a path, or a shipped one: 'full' / 'star' / 'star-dr' / "
                        "'star-dr-wide' / 'star-authors' (default: the config's detector.model, "
                        "as detect and the system use)")
    p.add_argument("--config", type=Path, default=None,
                   help="configuration TOML for the default model (default: shipped)")
    p.add_argument("--threads", type=int, default=2, help="onnxruntime threads (default 2)")
    p.add_argument("--limit", type=int, default=None, help="N images only")
    p.add_argument("--skip", type=int, default=0, help="skip the first N images")
    p.add_argument("--roi-jitter", type=float, default=None, metavar="PX",
                   help="ROI mode, region = ground truth shifted by up to PX px")
    p.add_argument("--oks-sigma", type=float, default=0.05, help="OKS sigma per corner")
    p.add_argument("--assembler", type=str, default=None, metavar="JSON",
                   help='assembly thresholds as JSON over the model\'s own (its metadata), '
                        'e.g. \'{"peak_threshold": 0.2}\'')
    p.add_argument("--zoom", type=str, default=None, metavar="JSON",
                   help='second looks (two-pass zoom, zoom out), the [detector] zoom keys as '
                        'JSON, e.g. \'{"zoom_small_px": 30}\' or \'{"zoom_out_scale": 0}\' '
                        '(default: the config\'s)')
    p.add_argument("--tune", action="store_true", help="tune the assembly thresholds on this set")
    p.add_argument("--json", action="store_true", help="last line: one JSON object")
    p.add_argument("--matches", type=Path, default=None, metavar="JSONL",
                   help="write each image's UGVs found / missed and false detections here "
                        "(JSON Lines), for a paired comparison of two models on the same set")
    p.add_argument("--plate-swap", type=Path, default=None, metavar="DONOR_JSON",
                   help="also score --data with the top plates of this set's UGVs pasted on")
    p.add_argument("--plate-swap-limit", type=int, default=40, metavar="N",
                   help="images of each set the plate swap uses (default 40)")
    p.set_defaults(func=run)
    return p


def _print_breakdown(rows: dict, pct) -> None:
    """The transfer protocol's rows (recovery.offline.keypoint_eval.breakdown) as Markdown
    tables."""
    for axis, values in rows["by_domain"].items():
        print(f"| {axis} | images | UGVs | P % | R % | IoU % | Dist px |")
        print("|---|---|---|---|---|---|---|")
        for value, m in values.items():
            dist = "n/a" if m["dist_px"] is None else f"{m['dist_px']:.2f}"
            print(f"| {value} | {m['n_images']} | {m['n_gt']} | {pct(m['precision'])} | "
                  f"{pct(m['recall'])} | {pct(m['iou'])} | {dist} |")
    for title, key in (("quad size (sqrt area px)", "by_size"), ("distance", "by_distance"),
                       ("framing", "by_framing")):
        if rows.get(key):
            print(f"recall by {title}: " + ", ".join(
                f"{name} {pct(r['recall']).strip()} % ({r['tp']}/{r['n_gt']})"
                for name, r in rows[key].items()))
    if rows.get("by_size"):
        print("corner error of the found UGVs by quad size (px; % of the quad's size): "
              + ", ".join(f"{name} {r['dist_px']:.2f} px ({100 * r['dist_rel']:.1f} %)"
                          if r["dist_px"] is not None else f"{name} n/a"
                          for name, r in rows["by_size"].items()))
    cc = rows["corner_check"]
    print(f"UGVs with all corners within {cc['tol_px']:.0f} px: {cc['found']}/{cc['n_gt']}; "
          f"detections matching no UGV: {cc['false_ugvs']} ({cc['false_on_background']} on "
          f"no labelled UGV, the rest a UGV mislocalised or with a corner missing)")
    pc = rows["peak_check"]
    if pc["frames"]:
        print(f"heatmap maxima within {pc['tol_px']:.0f} px of the label (single-UGV frames): "
              f"{pc['within_tol']}/{pc['corners']} corners")
    for view, ic in rows["identity_check"].items():
        if isinstance(ic, dict):
            print(f"corner identity ({view}, {ic['channels']} channels): on the right corner "
                  f"{pct(ic['right']).strip()} %, on the opposite one "
                  f"{pct(ic['opposite']).strip()} %")


def _data_info(path: str | Path) -> dict:
    """The COCO file's ``info`` (seed, renderer_version of a render): which set a figure is of."""
    with open(path, encoding="utf-8") as f:
        info = json.load(f).get("info")
    return info if isinstance(info, dict) else {}


def _describe(info: dict) -> str:
    keys = ("description", "seed", "renderer_version")
    known = [f"{k} {info[k]}" for k in keys if k in info]
    return ", ".join(known) if known else "no info (not a render of ours)"


def run(args: argparse.Namespace) -> int:
    from recovery.coco import CocoError, load_coco_keypoints, to_coco_dict
    from recovery.json_safe import json_safe
    from recovery.keypoints.assembly import QuadAssembler
    from recovery.keypoints.detector import KeypointDetector
    from recovery.keypoints.model import MODELS_DIR, SHIPPED, ModelError
    from recovery.keypoints.zoom import zoom_keywords
    from recovery.offline.keypoint_eval.breakdown import breakdown, iou_ceiling
    from recovery.offline.keypoint_eval.evaluation import evaluate, tune_assembler

    try:
        dataset = load_coco_keypoints(args.data, images_root=args.images)
    except (CocoError, FileNotFoundError) as exc:
        print(f"ugv-recovery eval: {exc}\n(`ugv-recovery data check FILE` lists every problem)",
              file=sys.stderr)
        return 2
    if args.matches is not None and (args.matches.is_dir() or not args.matches.parent.is_dir()):
        why = (f"{args.matches} is a folder" if args.matches.is_dir()
               else f"no folder {args.matches.parent} to write {args.matches.name} into")
        print(f"ugv-recovery eval: --matches: {why}", file=sys.stderr)
        return 2
    gt_json = to_coco_dict(dataset)   # k1..k4 order and category 1, as the results are
    asm_params = json.loads(args.assembler) if args.assembler else {}
    try:
        from recovery.config import ConfigError, load_config

        try:
            cfg = load_config(args.config).detector
        except ConfigError as exc:
            print(f"ugv-recovery eval: {exc}", file=sys.stderr)
            return 2
        try:
            zoom = zoom_keywords(cfg, json.loads(args.zoom) if args.zoom else None)
        except ValueError as exc:   # a JSONDecodeError too
            print(f"ugv-recovery eval: --zoom: {exc}", file=sys.stderr)
            return 2
        # the configuration's detector (input sizes, providers, second looks), as the system
        # runs it; --model and --threads over it
        det = KeypointDetector.from_config(cfg, model_path=args.model, threads=args.threads,
                                           **zoom)
    except (ModelError, ValueError) as exc:   # a model that cannot run those sizes, too
        print(f"ugv-recovery eval: {exc}", file=sys.stderr)
        return 2
    # the model's own thresholds (its 'assembler' metadata), then the ones given here
    asm_params = {**json.loads(det.info.metadata.get("assembler") or "{}"), **asm_params}
    det.assembler = QuadAssembler(stride=det.info.stride, **asm_params)
    res = evaluate(det, dataset, roi_jitter_px=args.roi_jitter, keep_maps=args.tune,
                   limit=args.limit, skip=args.skip, gt_json=gt_json, oks_sigma=args.oks_sigma)
    stats = {"params_m": None, "gflops": None}
    try:
        from recovery.offline.keypoint_eval.graph_stats import graph_stats

        g = graph_stats(det.info.path, *det.input_size)
        stats = {"params_m": g["params_m"], "gflops": g["gflops"]}
    except ImportError:
        log.warning("the onnx package is missing: params and GFLOPs not counted")
    m = res.metrics
    row = {
        "model": str(det.info.path), "variant": det.info.variant, "data": str(args.data),
        "input_size": list(det.input_size),
        "mode": "full" if args.roi_jitter is None else f"roi (jitter {args.roi_jitter} px)",
        **stats, "precision": m.precision, "recall": m.recall, "iou": m.iou,
        "dist_px": m.dist_px, "fps": res.fps, "threads": args.threads,
        "n_images": m.n_images, "n_gt": m.n_gt, "tp": m.tp, "fp": m.fp, "fn": m.fn,
        "dist_per_corner": [None if v != v else v for v in m.dist_per_corner],
        "oks_ap": res.oks.get("AP"), "oks_ap50": res.oks.get("AP50"),
        "oks_ap75": res.oks.get("AP75"), "oks_ar": res.oks.get("AR"),
        "roi_used": res.roi_used, "timings_ms": res.timings_ms,
        "assembler": det.assembler.params(),
        "zoom": {"small_px": det.zoom.small_px, "factor": det.zoom.factor,
                 "max_passes": det.zoom.max_passes, **det.zoom_stats},
        "zoom_out": {"scale": det.zoom.out_scale, "min_px": det.zoom.out_min_px,
                     **det.zoom_out_stats},
        "data_info": _data_info(args.data),
    }

    def pct(v):
        return "   n/a" if v is None or v != v else f"{100 * v:6.2f}"

    shipped = next((k for k, f in SHIPPED.items()
                    if det.info.path.resolve() == (MODELS_DIR / f).resolve()), None)
    print(f"model {row['model']} ({f'shipped {shipped!r}, ' if shipped else ''}architecture "
          f"{row['variant']}), {m.n_images} images, {m.n_gt} UGVs, mode {row['mode']}, "
          f"{args.threads} threads")
    print(f"data {args.data}: {_describe(row['data_info'])}")
    print("| params M | GFLOPs | P % | R % | IoU % | Dist px | FPS | OKS AP |")
    print("|---|---|---|---|---|---|---|---|")
    pm = "n/a" if stats["params_m"] is None else f"{stats['params_m']:.2f}"
    gf = "n/a" if stats["gflops"] is None else f"{stats['gflops']:.2f}"
    print(f"| {pm} | {gf} | {pct(m.precision)} | {pct(m.recall)} | {pct(m.iou)} | "
          f"{m.dist_px:.2f} | {res.fps:.2f} | {pct(res.oks.get('AP'))} |")
    print(f"TP {m.tp}  FP {m.fp}  FN {m.fn}; per-stage mean ms: "
          + ", ".join(f"{k} {v:.1f}" for k, v in res.timings_ms.items()))
    if det.zoom.enabled:
        zs, n_img = det.zoom_stats, max(m.n_images, 1)
        print(f"zoom (< {det.zoom.small_px:g} px, x{det.zoom.factor:g}, <= "
              f"{det.zoom.max_passes} passes): {zs['candidates'] / n_img:.2f} candidates and "
              f"{zs['passes'] / n_img:.2f} passes per frame, {zs['fused']} fused, "
              f"{zs['replaced']} replaced, "
              f"{zs['merged']} merged, {zs['capped']} left by the cap")
    if det.zoom.out_enabled:
        zo = det.zoom_out_stats
        print(f"zoom out (x{det.zoom.out_scale:g}, >= {det.zoom.out_min_px:g} px): "
              f"{zo['added']} UGVs added, {zo['replaced']} partial detections replaced")
    if args.matches is not None:
        from recovery.offline.keypoint_eval.paired import write_outcomes

        n = write_outcomes(args.matches, res.records)
        print(f"outcomes of {n} images (UGVs found / missed, false detections): {args.matches}")
    rows = breakdown(res.records)
    row.update(rows)
    _print_breakdown(rows, pct)
    if m.dist_px == m.dist_px:   # some UGV found: how far its corner error lets recall go
        ceiling = iou_ceiling(res.records, m.dist_px)
        row["iou_ceiling"] = ceiling
        print(f"IoU ceiling (a bound, not a measurement: the recall if every UGV were found "
              f"with random corner errors of this set's Dist, {m.dist_px:.2f} px, IoU > "
              f"{ceiling['iou_threshold']}): recall " + ", ".join(
                  f"{k} {pct(v).strip()} %" for k, v in ceiling["recall"].items()))
    if args.tune:
        best, best_m, trials = tune_assembler(res.cache, det.info.stride, start=asm_params)
        print(f"tuned assembly ({len(trials)} trials): {best}")
        print(f"  P {pct(best_m.precision)}  R {pct(best_m.recall)}  IoU {pct(best_m.iou)}  "
              f"Dist {best_m.dist_px:.2f} px")
        row["tuned"] = {"params": best, "precision": best_m.precision, "recall": best_m.recall,
                        "iou": best_m.iou, "dist_px": best_m.dist_px, "trials": len(trials)}
    if args.plate_swap is not None:
        try:
            row["plate_swap"] = _plate_swap(det, dataset, args)
        except (CocoError, FileNotFoundError, ValueError) as exc:
            print(f"ugv-recovery eval: --plate-swap: {exc}", file=sys.stderr)
            return 2
    if args.json:
        sys.stdout.flush()
        print(json.dumps(json_safe(row)))
    return 0


def _plate_swap(det, dataset, args: argparse.Namespace) -> dict:
    """Run and print the plate swap of ``--plate-swap`` (its rows for the JSON line)."""
    from recovery.coco import load_coco_keypoints
    from recovery.offline.keypoint_eval.plate_swap import plate_swap, single_ugv_images

    if args.plate_swap_limit < 1:
        raise ValueError(f"--plate-swap-limit must be >= 1, got {args.plate_swap_limit}")
    donors = single_ugv_images(load_coco_keypoints(args.plate_swap), args.plate_swap_limit)
    targets = single_ugv_images(dataset, args.plate_swap_limit)
    out = plate_swap(det, targets, donors)
    print(f"plate swap: the top plates of {len(donors)} images of {args.plate_swap} on "
          f"{len(targets)} one-UGV images of {args.data}")
    for name, r in (("as they are", out["as_is"]), ("with the donors' plates", out["swapped"])):
        print(f"  {name}: {r['pairs']} images, found {r['found']} "
              f"({100 * r['found_share']:.1f} %), heatmap maxima within 8 px "
              f"{r['peaks']}/{r['corners']} ({100 * r['peak_share']:.1f} %)")
    return {"donors": str(args.plate_swap), **out}
