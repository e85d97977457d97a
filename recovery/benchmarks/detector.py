"""``ugv-recovery bench detector``: latency of the ONNX detector, full frame and ROI mode.

For each model (default: the configuration's ``detector.model``) on ``--threads`` onnxruntime
threads, built from the configuration (input sizes, providers, second looks): preprocess,
network and assembly times (median and p95, ms), the total, and FPS, in three modes:
``full``, one pass of the network over the full-frame input (360 x 640), the second looks off;
``looks``, the full frame as the system runs it when it has no region: with the configuration's
second looks (the two-pass zoom of small UGVs and the zoom out for near ones), whose stage
times (``zoom_*``, ``zoom_out_*``) are counted in its total; and ``roi``, a 192 x 320 crop
around a predicted region, fallback disabled so that the ROI path itself is timed. The paper
says the assembly costs two orders of magnitude less than the CNN: ``assembly_over_network``
checks it (full mode).

Frames: with --data, images of a COCO keypoint set (the region is the ground-truth quad shifted by
up to --roi-jitter px) and the accuracy of both modes (the paper's metrics) on those frames;
otherwise a seeded synthetic frame (textured ground, a dark box at the projection of a UGV pose).
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

import numpy as np

from recovery.json_safe import json_safe

log = logging.getLogger(__name__)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--model", type=str, action="append", default=None,
                        help="ONNX model, a path or a shipped name (repeatable; default: the "
                             "config's detector.model)")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--providers", type=str, nargs="+", default=None, metavar="PROVIDER",
                        help="onnxruntime execution providers in priority order (default: the "
                             "config's detector.providers)")
    parser.add_argument("--config", type=Path, default=None,
                        help="configuration TOML: the default model, providers, input sizes "
                             "and second looks (default: shipped)")
    parser.add_argument("--frames", type=int, default=30, help="timed calls per mode")
    parser.add_argument("--warmup", type=int, default=3)
    parser.add_argument("--data", type=Path, default=None, metavar="COCO_JSON",
                        help="real frames (and an accuracy check of both modes)")
    parser.add_argument("--roi-jitter", type=float, default=8.0, metavar="PX")
    parser.add_argument("--seed", type=int, default=0)


def synthetic_frame(seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """A 640 x 360 BGR frame with a UGV-sized dark box, and the box's projected top quad (px)."""
    import cv2

    from recovery.config import load_config
    from recovery.geometry import Scene

    scene = Scene.from_config(load_config())
    rng = np.random.default_rng(seed)
    w, h = scene.camera.width, scene.camera.height
    noise = rng.normal(0, 1, (h // 8 + 1, w // 8 + 1)).astype(np.float32)
    ground = cv2.resize(noise, (w, h), interpolation=cv2.INTER_CUBIC)
    img = np.clip(110 + 25 * ground[..., None] + rng.normal(0, 4, (h, w, 3)), 0, 255).astype(
        np.uint8)
    quad, _ = scene.project_corners(scene.ugv_pose(0.1, 1.2, 0.3))
    cv2.fillConvexPoly(img, np.round(quad).astype(np.int32), (40, 45, 50), cv2.LINE_AA)
    return img, quad


def _stats(values: list[float]) -> dict[str, float]:
    v = np.asarray(values, dtype=float)
    return {"median": float(np.median(v)), "p95": float(np.percentile(v, 95))}


def _time_mode(det, frames, rois, n: int, warmup: int) -> dict:
    """Stage times of ``n`` calls after ``warmup`` (ms: median, p95), every stage the calls
    report (the second looks' too) summed into ``total_ms``."""
    rec: dict[str, list[float]] = {}
    totals: list[float] = []
    for i in range(warmup + n):
        img, roi = frames[i % len(frames)], rois[i % len(rois)] if rois else None
        res = det.detect(img, roi=roi, fallback=False)
        if i < warmup:
            continue
        for k, v in res.timings_ms.items():
            rec.setdefault(k, []).append(v)
        totals.append(sum(res.timings_ms.values()))
    out = {f"{k}_ms": _stats(v) for k, v in rec.items()}
    out["total_ms"] = _stats(totals)
    out["fps"] = 1000.0 / out["total_ms"]["median"]
    out["assembly_over_network"] = out["assembly_ms"]["median"] / out["network_ms"]["median"]
    return out


#: The configuration's second-look keywords that turn both looks off.
NO_SECOND_LOOKS = {"zoom_small_px": 0.0, "zoom_out_scale": 0.0}


def run(args: argparse.Namespace) -> dict:
    from recovery.config import load_config
    from recovery.keypoints.detector import KeypointDetector
    from recovery.keypoints.model import ModelError, resolve_model

    config = load_config(getattr(args, "config", None)).detector
    providers = getattr(args, "providers", None)
    if providers is None:
        providers = list(config.providers) or None
    try:
        models = [resolve_model(m) for m in args.model] if args.model else [
            resolve_model(config.model or None)]
    except ModelError as exc:
        raise SystemExit(f"bench detector: {exc}") from exc
    rng = np.random.default_rng(args.seed)
    dataset = None
    if args.data:
        import cv2

        from recovery.coco import load_coco_keypoints
        from recovery.offline.keypoint_eval.evaluation import ground_truth, jittered_roi

        dataset = load_coco_keypoints(args.data)
        frames, rois = [], []
        for im in dataset.images[:max(args.frames, 1)]:
            gt = ground_truth(im)
            roi = jittered_roi(gt, args.roi_jitter, rng)
            if roi is None:
                continue
            frames.append(cv2.imread(str(im.path), cv2.IMREAD_COLOR))
            rois.append(roi)
        if not frames:
            raise SystemExit(f"bench detector: no positive image in {args.data}")
        source = f"{len(frames)} frames of {args.data}"
    else:
        img, quad = synthetic_frame(args.seed)
        frames, rois = [img], [quad + rng.uniform(-args.roi_jitter, args.roi_jitter, 2)]
        source = "synthetic frame (seeded)"
    figures: dict = {"threads": args.threads, "frames": source, "models": {}}
    for path in models:
        # the configured model keeps the configuration's checksum; a --model is checked only
        # against SHA256SUMS when it is a shipped one
        model_path = str(path) if args.model else None
        try:
            looks = KeypointDetector.from_config(config, model_path=model_path,
                                                 threads=args.threads, providers=providers)
            det = KeypointDetector.from_config(config, model_path=model_path,
                                               threads=args.threads, providers=providers,
                                               **NO_SECOND_LOOKS)
        except (ModelError, ValueError) as exc:
            raise SystemExit(f"bench detector: {exc}") from exc
        h, w = det.input_size
        rh, rw = det.roi_input_size
        full = _time_mode(det, frames, None, args.frames, args.warmup)
        with_looks = _time_mode(looks, frames, None, args.frames, args.warmup)
        roi = _time_mode(det, frames, rois, args.frames, args.warmup)
        entry = {"variant": det.info.variant, "providers": list(det.info.providers),
                 "input": f"{h}x{w}", "roi_input": f"{rh}x{rw}",
                 "second_looks": {"zoom_small_px": looks.zoom.small_px,
                                  "zoom_out_scale": looks.zoom.out_scale},
                 "full": full, "looks": with_looks, "roi": roi,
                 "roi_speedup": full["total_ms"]["median"] / roi["total_ms"]["median"],
                 "looks_over_full": with_looks["total_ms"]["median"]
                 / full["total_ms"]["median"]}
        if dataset is not None:
            from recovery.offline.keypoint_eval.evaluation import evaluate

            n = min(len(dataset.images), max(args.frames, 1))
            runs = {"full": evaluate(det, dataset, limit=n, progress=False),
                    "looks": evaluate(looks, dataset, limit=n, progress=False),
                    "roi": evaluate(det, dataset, roi_jitter_px=args.roi_jitter, seed=args.seed,
                                    limit=n, progress=False)}
            entry["accuracy"] = {"images": n} | {
                mode: {"precision": r.metrics.precision, "recall": r.metrics.recall,
                       "iou": r.metrics.iou, "dist_px": r.metrics.dist_px}
                for mode, r in runs.items()}
            entry["accuracy"]["roi"]["roi_used"] = runs["roi"].roi_used
        figures["models"][path.name] = entry
    _print_table(figures)
    return json_safe(figures)


def _print_table(f: dict) -> None:
    print(f"detector latency, {f['threads']} threads, {f['frames']}")
    print(f"{'model':24s} {'mode':5s} {'input':8s} {'prep ms':>8s} {'net ms':>8s} {'net p95':>8s} "
          f"{'asm ms':>7s} {'looks ms':>8s} {'total':>8s} {'p95':>8s} {'FPS':>6s} "
          f"{'asm/net':>8s}")
    for name, e in f["models"].items():
        for mode in ("full", "looks", "roi"):
            m = e[mode]
            size = e["roi_input"] if mode == "roi" else e["input"]
            second = sum(v["median"] for k, v in m.items() if k.startswith("zoom_"))
            print(f"{name:24s} {mode:5s} {size:8s} {m['preprocess_ms']['median']:8.2f} "
                  f"{m['network_ms']['median']:8.1f} {m['network_ms']['p95']:8.1f} "
                  f"{m['assembly_ms']['median']:7.2f} {second:8.1f} "
                  f"{m['total_ms']['median']:8.1f} {m['total_ms']['p95']:8.1f} {m['fps']:6.2f} "
                  f"{m['assembly_over_network']:8.4f}")
        looks = e["second_looks"]
        print(f"{'':24s} ROI speed-up x{e['roi_speedup']:.2f}; second looks (zoom below "
              f"{looks['zoom_small_px']:g} px, zoom out x{looks['zoom_out_scale']:g}; 0 = off) "
              f"x{e['looks_over_full']:.2f} the full frame's time; onnxruntime providers: "
              f"{', '.join(e.get('providers', []))}")
        if "accuracy" in e:
            for mode in ("full", "looks", "roi"):
                a = e["accuracy"][mode]
                print(f"{'':24s} accuracy {mode}: P {a['precision']}, R {a['recall']}, "
                      f"IoU {a['iou']}, Dist {a['dist_px']} px")
